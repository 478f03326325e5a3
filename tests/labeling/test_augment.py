"""Augmentation: flip negates yaw-rate, crops are 200x200, parameters are recorded."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formats.jpeg import decode_gray, encode_jpeg, jpeg_dimensions
from labeling.build.augment import (
    AugmentParams,
    augment_image,
    augment_yaw_rate,
    centre_crop,
    draw_params,
)
from labeling.build.config import AugmentConfig

FRAME = (np.arange(244 * 324).reshape(244, 324) % 251).astype(np.uint8)


@settings(max_examples=300, deadline=None)
@given(yaw=st.floats(-1.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_flip_negates_yaw_rate(yaw: float, seed: int) -> None:
    params = draw_params(AugmentConfig(), 324, 244, rng=np.random.default_rng(seed))
    out = augment_yaw_rate(yaw, params)
    assert out == (-yaw if params.flip else yaw)
    flipped = AugmentParams(0, 0, 200, True, 1.0, 0.0, 0.0)
    assert augment_yaw_rate(augment_yaw_rate(yaw, flipped), flipped) == yaw


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_every_copy_is_a_200x200_crop(seed: int) -> None:
    params = draw_params(AugmentConfig(), 324, 244, rng=np.random.default_rng(seed))
    out = augment_image(FRAME, params)
    assert out.shape == (200, 200) and out.dtype == np.uint8
    assert 0 <= params.crop_x <= 124 and 0 <= params.crop_y <= 44


def test_flip_mirrors_the_crop_and_plain_params_are_identity() -> None:
    plain = AugmentParams(30, 10, 200, False, 1.0, 0.0, 0.0)
    crop = FRAME[10:210, 30:230]
    assert np.array_equal(augment_image(FRAME, plain), crop)
    mirrored = AugmentParams(30, 10, 200, True, 1.0, 0.0, 0.0)
    assert np.array_equal(augment_image(FRAME, mirrored), crop[:, ::-1])


def test_brightness_vignetting_blur_change_the_image_as_named() -> None:
    flat = np.full((244, 324), 100, dtype=np.uint8)
    brighter = augment_image(flat, AugmentParams(0, 0, 200, False, 1.2, 0.0, 0.0))
    assert np.all(brighter == 120)
    vignetted = augment_image(flat, AugmentParams(0, 0, 200, False, 1.0, 0.5, 0.0))
    assert vignetted[100, 100] == 100 and vignetted[0, 0] == 50
    blurred = augment_image(FRAME, AugmentParams(0, 0, 200, False, 1.0, 0.0, 1.5))
    assert (
        np.abs(np.diff(blurred.astype(int), axis=1)).mean()
        < np.abs(np.diff(FRAME[:200, :200].astype(int), axis=1)).mean()
    )


def test_params_json_is_canonical_and_complete() -> None:
    params = draw_params(AugmentConfig(), 324, 244, rng=np.random.default_rng(0))
    doc = json.loads(params.to_json())
    assert AugmentParams(**doc) == params
    assert list(doc) == sorted(doc)


def test_centre_crop_matches_torchvision_offsets() -> None:
    assert np.array_equal(centre_crop(FRAME), FRAME[22:222, 62:262])


def test_jpeg_dimensions_read_from_the_header() -> None:
    jpeg = encode_jpeg(FRAME, 90)
    assert jpeg_dimensions(jpeg) == (324, 244)
    assert decode_gray(jpeg).shape == (244, 324)
    assert jpeg_dimensions(encode_jpeg(FRAME[:200, :200], 90)) == (200, 200)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_params_json_is_what_json_dumps_writes(seed: int) -> None:
    params = draw_params(AugmentConfig(), 324, 244, rng=np.random.default_rng(seed))
    values = {name: getattr(params, name) for name in AugmentParams.__slots__}
    assert params.to_json() == json.dumps(values, sort_keys=True, separators=(",", ":"))
    odd = AugmentParams(1, 2, 200, True, 1e-05, 0.0, 12345678.0)  # repr's exponent forms
    odd_values = {name: getattr(odd, name) for name in AugmentParams.__slots__}
    assert odd.to_json() == json.dumps(odd_values, sort_keys=True, separators=(",", ":"))


def _reference_augment(image: np.ndarray, params: AugmentParams) -> np.ndarray:
    """The operations as the docstring states them, in float64 then rounded."""
    s = params.crop_size_px
    out = image[params.crop_y : params.crop_y + s, params.crop_x : params.crop_x + s]
    if params.flip:
        out = out[:, ::-1]
    work = out.astype(np.float64) * params.brightness
    c = (s - 1) / 2.0
    y, x = np.mgrid[0:s, 0:s]
    work *= 1.0 - params.vignetting * ((x - c) ** 2 + (y - c) ** 2) / (2 * c * c)
    return np.clip(np.rint(work), 0, 255).astype(np.uint8)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_augment_without_blur_is_the_stated_arithmetic_within_one_level(seed: int) -> None:
    config = AugmentConfig(blur_probability=0.0)
    params = draw_params(config, 324, 244, rng=np.random.default_rng(seed))
    got = augment_image(FRAME, params).astype(np.int16)
    assert np.abs(got - _reference_augment(FRAME, params)).max() <= 1  # float32 vs float64

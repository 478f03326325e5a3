"""Pure. Augmented training copies: crop -> flip (negates yaw_rate) -> brightness -> vignetting
(gain ``1 - v (r / r_corner)^2``) -> Gaussian blur; each copy records its parameters."""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, fields

import cv2
import numpy as np
from numpy.typing import NDArray

from labeling.build.config import AugmentConfig


@dataclass(frozen=True, slots=True)
class AugmentParams:
    crop_x: int  # left column of the crop in the source frame, px
    crop_y: int  # top row, px
    crop_size_px: int
    flip: bool  # horizontal mirror (yaw-rate negated)
    brightness: float  # multiplicative gain
    vignetting: float  # corner darkening, 0 = none
    blur_sigma_px: float  # Gaussian sigma, 0 = none

    def to_json(self) -> str:
        """Canonical JSON (sorted keys), the ``augmentation`` column."""
        floats = (self.blur_sigma_px, self.brightness, self.vignetting)
        ints = (self.crop_size_px, self.crop_x, self.crop_y)
        if (
            all(type(v) is float and math.isfinite(v) for v in floats)
            and all(type(v) is int for v in ints)
            and type(self.flip) is bool
        ):  # what json.dumps writes, formatted directly (float repr, sorted keys): 5x faster
            return (
                f'{{"blur_sigma_px":{self.blur_sigma_px!r},"brightness":{self.brightness!r},'
                f'"crop_size_px":{self.crop_size_px},"crop_x":{self.crop_x},'
                f'"crop_y":{self.crop_y},"flip":{"true" if self.flip else "false"},'
                f'"vignetting":{self.vignetting!r}}}'
            )
        values = {name: getattr(self, name) for name in _PARAM_FIELDS}  # asdict deep-copies
        return json.dumps(values, sort_keys=True, separators=(",", ":"))


_PARAM_FIELDS = tuple(f.name for f in fields(AugmentParams))


def draw_params(
    config: AugmentConfig, width: int, height: int, *, rng: np.random.Generator
) -> AugmentParams:
    """One copy's parameters; floats rounded to 4 decimals so the JSON is the exact value."""
    size = min(config.crop_size_px, width, height)
    crop_x = int(rng.integers(0, width - size + 1))
    crop_y = int(rng.integers(0, height - size + 1))
    flip = bool(rng.random() < config.flip_probability)
    brightness = round(float(rng.uniform(config.brightness_min, config.brightness_max)), 4)
    vignetting = round(float(rng.uniform(0.0, config.vignetting_max)), 4)
    blur = 0.0
    if rng.random() < config.blur_probability:
        blur = round(float(rng.uniform(0.3, config.blur_sigma_max_px)), 4)
    return AugmentParams(crop_x, crop_y, size, flip, brightness, vignetting, blur)


def augment_yaw_rate(yaw_rate: float, params: AugmentParams) -> float:
    """The copy's label: negated when flipped (``+ 0.0`` keeps 0 as +0.0)."""
    return (-yaw_rate + 0.0) if params.flip else yaw_rate


def augment_image(image: NDArray[np.uint8], params: AugmentParams) -> NDArray[np.uint8]:
    """Apply ``params`` to a grayscale (H, W) uint8 image; returns (size, size) uint8."""
    s = params.crop_size_px
    out = image[params.crop_y : params.crop_y + s, params.crop_x : params.crop_x + s]
    if out.shape != (s, s):
        raise ValueError(f"crop {params!r} does not fit an image of shape {image.shape!r}")
    if params.flip:
        out = np.asarray(cv2.flip(out, 1), dtype=np.uint8)  # contiguous: a faster conversion
    # float32 throughout: u8 -> float32 is exact, then one IEEE multiply per gain, in place
    work = np.multiply(out, np.float32(params.brightness), dtype=np.float32)
    if params.vignetting > 0:
        gain = np.multiply(_radius2(s), np.float32(params.vignetting))  # 1 - v (r/r_corner)^2
        np.subtract(np.float32(1.0), gain, out=gain)
        np.multiply(work, gain, out=work)
    if params.blur_sigma_px > 0:
        work = np.asarray(cv2.GaussianBlur(work, (0, 0), params.blur_sigma_px), dtype=np.float32)
    # work >= 0 (gains > 0, vignetting <= 1): |x| rounded half-even and saturated is exactly
    # np.clip(np.rint(work), 0, 255), in one pass instead of three
    return np.asarray(cv2.convertScaleAbs(work), dtype=np.uint8)


@functools.lru_cache(maxsize=4)
def _radius2(size: int) -> NDArray[np.float32]:
    """(r / r_corner)^2 over a size x size square (cached: the crop size rarely changes)."""
    c = (size - 1) / 2.0
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    r2: NDArray[np.float32] = ((x - c) ** 2 + (y - c) ** 2) / np.float32(2 * c * c if c else 1.0)
    r2.setflags(write=False)
    return r2


def centre_crop(image: NDArray[np.uint8], size: int = 200) -> NDArray[np.uint8]:
    """torchvision ``CenterCrop(size)``: what PULP-Dronet's training code applies."""
    height, width = image.shape[:2]
    y0 = round((height - size) / 2.0)
    x0 = round((width - size) / 2.0)
    return image[y0 : y0 + size, x0 : x0 + size]

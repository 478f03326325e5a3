"""Pure. The AI-deck's Himax HM01B0: 324×244 8-bit grayscale ray cast one column at a time (80°
horizontal field of view, f = 193 px, centre row level with the ToF), with AE lag, noise,
vignetting and yaw motion blur."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from firmware_stubs.world.world import SurfaceKind, Surfaces, World, cast_rays
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH

HFOV_RAD = np.radians(80.0)
FOCAL_PX = (IMAGE_WIDTH / 2) / np.tan(HFOV_RAD / 2)
CX = (IMAGE_WIDTH - 1) / 2
CY = (IMAGE_HEIGHT - 1) / 2
LAYERS = 2
AE_TARGET = 0.40  # mean of the linear image the auto exposure aims for
AE_RATE = 0.35  # fraction of the log error corrected per frame (the lag)
BASE_EXPOSURE_NS = 8_000_000  # gain 1.0 = 8 ms at analog gain 1
MAX_EXPOSURE_NS = 30_000_000
MIN_EXPOSURE_NS = 500_000
MAX_ANALOG_GAIN = 2.0

# The scene is ray cast on a half-resolution grid (162×122, one ray per 2 columns) and
# upsampled bilinearly: 4× less work, and the HM01B0's optics are softer than that anyway.
# Sensor effects (noise, vignetting, blur) are applied at full resolution.
RENDER_DOWNSCALE = 2
_RX = np.arange(IMAGE_WIDTH // RENDER_DOWNSCALE) * RENDER_DOWNSCALE + (RENDER_DOWNSCALE - 1) / 2
_RY = np.arange(IMAGE_HEIGHT // RENDER_DOWNSCALE) * RENDER_DOWNSCALE + (RENDER_DOWNSCALE - 1) / 2
COL_ANGLE = np.arctan((CX - _RX) / FOCAL_PX)  # + = left of the axis
COS_COL = np.cos(COL_ANGLE).astype(np.float32)
ROW_TAN = ((CY - _RY) / FOCAL_PX).astype(np.float32)[:, None]  # + = up
_YY, _XX = np.mgrid[0:IMAGE_HEIGHT, 0:IMAGE_WIDTH].astype(np.float32)
VIGNETTE = (
    1.0 - 0.42 * (((_XX - CX) / CX) ** 2 + ((_YY - CY) / CX) ** 2) / (1 + (CY / CX) ** 2)
).astype(np.float32)

LUT_SIZE = 4096
# the sensor's low-dynamic-range response (gamma 1/1.8), linear [0, 1] -> uint8
RESPONSE_LUT = np.clip(np.linspace(0.0, 1.0, LUT_SIZE) ** (1 / 1.8) * 255.0 + 0.5, 0, 255).astype(
    np.uint8
)


@dataclass(frozen=True, slots=True)
class Pose:
    """Where the camera is: floor position, height and heading (rad, CCW from +x)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    yaw_rate_rps: float
    upside_down: bool = False  # lying on its back: the same view turned by 180°


@dataclass(frozen=True, slots=True)
class Capture:
    """One exposed frame and the exposure it used."""

    image: np.ndarray  # (244, 324) uint8
    exposure_ns: int  # exposure duration
    analog_gain: float
    mean_linear: float  # what the auto exposure measured


def _fmod(x: np.ndarray, period: float) -> np.ndarray:
    """``x mod period`` in [0, period) (numpy's float ``%`` is ~20x slower than this)."""
    p = np.float32(period)
    out: np.ndarray = x - np.floor(x * (np.float32(1.0) / p)) * p
    return out


def _noise2(a: np.ndarray, b: np.ndarray, seed: int) -> np.ndarray:
    """Cheap deterministic pseudo-random values in [0, 1) from (float) lattice coordinates."""
    v = np.sin(a * np.float32(12.9898) + b * np.float32(78.233) + np.float32(seed % 1000))
    return _fmod(v * np.float32(43758.547), 1.0)


def _surface_texture(
    h: np.ndarray, u_col: np.ndarray, kind_col: np.ndarray, seed_col: np.ndarray, outdoor: bool
) -> np.ndarray:
    """Reflectance factor of every pixel of one layer: per-column patterns × height bands."""
    seed_f = (seed_col % 9973).astype(np.float32)
    # walls: doors every 4.5 m, wall panels, baseboard, hand rail (indoors); windows (outdoors)
    if outdoor:
        win_col = _fmod(u_col + seed_f % 7, 3.0) < np.float32(1.3)
        in_rows = ((h > 1.1) & (h < 2.5)) | ((h > 3.6) & (h < 5.0))
        wall = np.where(win_col[None, :] & in_rows, np.float32(0.35), np.float32(0.95))
    else:
        door_col = _fmod(u_col + (seed_f % 11) * np.float32(0.7), 4.5) < np.float32(0.95)
        panel_col = np.float32(0.93) + np.float32(0.07) * np.sin(u_col * 3.7 + seed_f)
        wall = np.where(door_col[None, :] & (h < 2.05), np.float32(0.55), panel_col[None, :])
        wall = np.where(h < 0.12, np.float32(0.45), wall)
        wall = np.where(np.abs(h - 0.95) < 0.03, np.float32(0.7), wall)
    is_wall = (kind_col == SurfaceKind.WALL)[None, :]
    is_obj = (kind_col == SurfaceKind.OBJECT)[None, :]
    has_obj, has_person = bool(is_obj.any()), bool((~is_wall & ~is_obj).any())
    if not has_obj and not has_person:
        return wall
    # objects: cardboard / dark panels with light tape bands and edges
    edge_col = (u_col < 0.04) | (np.abs(_fmod(u_col, 1.0) - 0.5) > 0.47)
    grain_col = np.float32(0.9) + np.float32(0.1) * _noise2(np.floor(u_col * 10), seed_f, 11)
    tape = np.abs(_fmod(h + (seed_f % 5 * np.float32(0.1))[None, :], 0.6) - 0.3) < 0.03
    obj = np.where(tape | edge_col[None, :], np.float32(1.35), grain_col[None, :])
    # people: trousers, shirt, a lighter face
    shirt_col = np.float32(0.9) + (seed_col % 5).astype(np.float32) * np.float32(0.15)
    person = np.where(h < 0.85, np.float32(0.8), shirt_col[None, :])
    person = np.where(h > 1.52, np.float32(2.5), person)
    out: np.ndarray = np.where(is_wall, wall, np.where(is_obj, obj, person))
    return out


def _person_cutout(
    h: np.ndarray, u_m: np.ndarray, surfaces: Surfaces, idx: np.ndarray, person_col: np.ndarray
) -> np.ndarray:
    """Pixels of a person's box that are not the person: between the legs, beside the head."""
    seg = surfaces.segments[idx]
    across = np.abs(u_m / np.maximum(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]), 1e-6)
                    - 0.5).astype(np.float32)  # fmt: skip
    legs = (h < 0.8) & (across < 0.07)[None, :]
    head = (h > 1.5) & (across > 0.2)[None, :]
    neck = (h > 1.42) & (across > 0.38)[None, :]
    out: np.ndarray = person_col[None, :] & (legs | head | neck)
    return out


class Camera:
    """Renders frames from poses; keeps the auto-exposure state between frames."""

    def __init__(self, world: World, seed: int) -> None:
        self.world = world
        self._seed = seed
        rng = np.random.default_rng((seed, 0xCA))
        self._column_fpn = rng.normal(0.0, 0.006, IMAGE_WIDTH).astype(np.float32)
        self._noise_bank = rng.standard_normal(IMAGE_WIDTH * IMAGE_HEIGHT * 3, dtype=np.float32)
        self._log_gain = 0.0

    def render_radiance(self, pose: Pose, t_ns: int) -> np.ndarray:
        """Scene radiance seen from ``pose`` (linear, ~0..1 in normal light), (244, 324)."""
        world = self.world
        surfaces = world.surfaces_at(t_ns)
        angles = pose.yaw_rad + COL_ANGLE
        hits = cast_rays((pose.x_m, pose.y_m), angles, surfaces, k=LAYERS)
        cos_yaw = np.cos(angles).astype(np.float32)
        sin_yaw = np.sin(angles).astype(np.float32)
        z = np.float32(pose.z_m)
        # background: floor below the horizon, ceiling or sky above it
        down = ROW_TAN < 0
        with np.errstate(divide="ignore"):
            floor_depth = np.where(down, z / np.maximum(-ROW_TAN, 1e-4), 0.0).astype(np.float32)
            ceil_depth = np.where(
                ~down, (world.ceiling_m - z) / np.maximum(ROW_TAN, 1e-4), 0.0
            ).astype(np.float32)
        depth = np.where(down, floor_depth, ceil_depth)
        range_m = depth / COS_COL[None, :]
        wx = pose.x_m + range_m * cos_yaw[None, :]
        wy = pose.y_m + range_m * sin_yaw[None, :]
        if world.outdoor:
            grain = _noise2(np.floor(wx * 6), np.floor(wy * 6), world.seed)
            floor = world.floor_albedo * (0.85 + 0.3 * grain)
            sky = 1.6 + 0.4 * ROW_TAN
            img = np.where(down, floor, sky).astype(np.float32)
        else:
            tiles = ((np.floor(wx / 0.6) + np.floor(wy / 0.6)) % 2).astype(np.float32)
            grout = (np.abs(_fmod(wx, 0.6) - 0.3) > 0.285) | (np.abs(_fmod(wy, 0.6) - 0.3) > 0.285)
            floor = world.floor_albedo * (0.9 + 0.15 * tiles) * np.where(grout, 0.7, 1.0)
            lamp = (np.abs(_fmod(wx, 2.4) - 1.2) < 0.3) & (np.abs(_fmod(wy, 2.4) - 1.2) < 0.6)
            ceiling = np.where(lamp, 3.0, 0.7)
            img = np.where(down, floor, ceiling).astype(np.float32)
            img = (img / (1.0 + 0.05 * np.minimum(depth, 40.0))).astype(np.float32)
        img = img * world.light_at(wx).astype(np.float32)
        # surfaces, far to near; nothing behind a wall taller than the view is visible
        full_height = world.ceiling_m if not world.outdoor else 5.9
        heights = surfaces.height_m[np.maximum(hits.surface, 0)]
        tall_wall = (hits.surface >= 0) & np.greater_equal(heights, full_height)
        hidden = np.greater(np.cumsum(tall_wall, axis=1) - tall_wall, 0)
        for layer in range(LAYERS - 1, -1, -1):
            surf = hits.surface[:, layer]
            valid = (surf >= 0) & ~hidden[:, layer]
            if not valid.any():
                continue
            idx = np.maximum(surf, 0)
            dist = hits.distance_m[:, layer].astype(np.float32)
            d_col = dist * COS_COL
            h = z + ROW_TAN * d_col[None, :]  # height of each pixel's point on the surface
            top = surfaces.height_m[idx].astype(np.float32)
            mask = valid[None, :] & (h >= 0) & (h <= top[None, :])
            person_col = valid & (surfaces.kind[idx] == SurfaceKind.PEDESTRIAN)
            if person_col.any():
                mask &= ~_person_cutout(h, hits.u_m[:, layer], surfaces, idx, person_col)
            if not mask.any():
                continue
            tex = _surface_texture(
                h,
                hits.u_m[:, layer].astype(np.float32),
                surfaces.kind[idx],
                surfaces.texture_seed[idx],
                world.outdoor,
            )
            albedo = surfaces.albedo[idx].astype(np.float32)
            hx = pose.x_m + dist * cos_yaw
            light = world.light_at(hx).astype(np.float32)
            shade = light * albedo
            if not world.outdoor:
                shade = shade / (1.0 + 0.05 * d_col)
            img = np.where(mask, tex * shade[None, :], img)
        full: np.ndarray = cv2.resize(
            img, (IMAGE_WIDTH, IMAGE_HEIGHT), interpolation=cv2.INTER_LINEAR
        )
        return full

    def next_exposure_ns(self) -> int:
        """The exposure the next capture will use (set by the auto exposure so far)."""
        gain = float(np.exp(self._log_gain))
        return int(np.clip(gain * BASE_EXPOSURE_NS, MIN_EXPOSURE_NS, MAX_EXPOSURE_NS))

    def capture(self, pose: Pose, t_ns: int, frame_seq: int) -> Capture:
        """Expose, add the sensor's artefacts, update the auto exposure, quantise to 8 bits.

        ``pose`` and ``t_ns`` are those of mid-exposure.
        """
        radiance = self.render_radiance(pose, t_ns)
        gain = float(np.exp(self._log_gain))
        exposure_ns = self.next_exposure_ns()
        analog = float(np.clip(gain * BASE_EXPOSURE_NS / exposure_ns, 1.0, MAX_ANALOG_GAIN))
        total_gain = np.float32(exposure_ns / BASE_EXPOSURE_NS * analog)
        signal = radiance * (VIGNETTE * total_gain)
        blur_px = abs(pose.yaw_rate_rps) * exposure_ns * 1e-9 * FOCAL_PX
        if blur_px >= 1.5:
            signal = _box_blur_rows(signal, round(blur_px))
        rng = np.random.default_rng((self._seed, frame_seq))
        # shot + read noise: sigma = (0.004 + 0.02·sqrt(signal))·analog gain, drawn from a
        # seeded bank of normals at a per-frame offset (drawing 79k normals per frame is slow)
        sigma = np.sqrt(np.clip(signal, 0.0, 1.0))
        sigma *= np.float32(0.02 * analog)
        sigma += np.float32(0.004 * analog)
        offset = int(rng.integers(0, self._noise_bank.size - signal.size))
        sigma *= self._noise_bank[offset : offset + signal.size].reshape(signal.shape)
        row = rng.standard_normal((signal.shape[0], 1), dtype=np.float32) * (0.004 * analog)
        sigma += signal
        sigma += row + self._column_fpn[None, :]
        linear = np.clip(sigma, 0.0, 1.0, out=sigma)
        mean = float(linear.mean())
        # auto exposure: correct part of the log error, for the *next* frame (the lag)
        self._log_gain += AE_RATE * (np.log(AE_TARGET) - np.log(max(mean, 1e-3)))
        self._log_gain = float(np.clip(self._log_gain, np.log(1 / 16), np.log(7.5)))
        image = RESPONSE_LUT[(linear * (LUT_SIZE - 1)).astype(np.int32)]
        if pose.upside_down:
            image = np.ascontiguousarray(image[::-1, ::-1])
        return Capture(image, exposure_ns, analog, mean)


def _box_blur_rows(img: np.ndarray, n: int) -> np.ndarray:
    """Horizontal box blur of width ``n`` px (yaw-rate motion blur), edge-padded."""
    pad = n // 2
    padded = np.pad(img, ((0, 0), (pad + 1, n - pad)), mode="edge")
    c = np.cumsum(padded, axis=1, dtype=np.float32)
    out: np.ndarray = (c[:, n:] - c[:, :-n])[:, : img.shape[1]] / np.float32(n)
    return out

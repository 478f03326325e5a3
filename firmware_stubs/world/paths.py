"""Pure. Polylines in the floor plane (metres): arc lengths, normals, resampling, corridor walls."""

from __future__ import annotations

import numpy as np

from firmware_stubs.world.world import (
    FloatArray,
    SurfaceKind,
    Surfaces,
)


def arc_lengths(points: FloatArray) -> FloatArray:
    """Cumulative length at each vertex of a polyline (first is 0)."""
    steps = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


def vertex_normals(points: FloatArray) -> FloatArray:
    """Left normals at each vertex, mitred so that offset corridors keep their width."""
    d = np.diff(points, axis=0)
    d /= np.hypot(*d.T)[:, None]
    seg_n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    normals = np.empty_like(points)
    normals[0], normals[-1] = seg_n[0], seg_n[-1]
    mid = seg_n[:-1] + seg_n[1:]
    mid /= np.hypot(*mid.T)[:, None]
    cos_half = np.maximum((mid * seg_n[1:]).sum(axis=1), 0.3)
    normals[1:-1] = mid / cos_half[:, None]
    return normals


def resample(points: FloatArray, step_m: float) -> FloatArray:
    """The polyline sampled every ``step_m`` along its length (both ends kept)."""
    s = arc_lengths(points)
    grid = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step_m)) + 1))
    return np.stack([np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])], axis=1)


def simplify(points: FloatArray, max_turn_rad: float = 0.03) -> FloatArray:
    """Drop vertices where the polyline turns less than ``max_turn_rad`` (fewer wall segments)."""
    keep = [0]
    for i in range(1, len(points) - 1):
        a = points[i] - points[keep[-1]]
        b = points[i + 1] - points[i]
        turn = abs(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b))
        if turn > max_turn_rad:
            keep.append(i)
    keep.append(len(points) - 1)
    return points[keep]


def point_at(points: FloatArray, s_m: float) -> tuple[FloatArray, FloatArray]:
    """Position and unit left normal at arc length ``s_m``."""
    s = arc_lengths(points)
    i = int(np.clip(np.searchsorted(s, s_m) - 1, 0, len(points) - 2))
    frac = (s_m - s[i]) / max(s[i + 1] - s[i], 1e-9)
    p = points[i] + frac * (points[i + 1] - points[i])
    d = points[i + 1] - points[i]
    d = d / np.hypot(*d)
    return p, np.array([-d[1], d[0]])


def _wall_surfaces(polyline: FloatArray, *, height_m: float, albedo: float, seed: int) -> Surfaces:
    segs = np.concatenate([polyline[:-1], polyline[1:]], axis=1)
    n = segs.shape[0]
    return Surfaces(
        segs,
        np.full(n, height_m),
        np.full(n, int(SurfaceKind.WALL), dtype=np.int64),
        np.full(n, albedo),
        np.arange(seed, seed + n, dtype=np.int64),
    )


def corridor_walls(
    centreline: FloatArray, width_m: float, *, height_m: float, albedo: float, seed: int
) -> Surfaces:
    """Left and right walls offset from the centreline, closed by end walls."""
    normals = vertex_normals(centreline)
    left = centreline + normals * (width_m / 2)
    right = centreline - normals * (width_m / 2)
    ends = np.array([[*left[0], *right[0]], [*left[-1], *right[-1]]])
    end_walls = Surfaces(
        ends,
        np.full(2, height_m),
        np.full(2, int(SurfaceKind.WALL), dtype=np.int64),
        np.full(2, albedo * 0.9),
        np.array([seed + 500, seed + 501], dtype=np.int64),
    )
    return Surfaces.concat(
        [
            _wall_surfaces(left, height_m=height_m, albedo=albedo, seed=seed),
            _wall_surfaces(right[::-1], height_m=height_m, albedo=albedo * 0.95, seed=seed + 200),
            end_walls,
        ]
    )


def u_centreline(straight_m: float, turn_radius_m: float) -> FloatArray:
    """S1 along +x, a 180° left turn (S2), S3 back along -x."""
    arc = np.linspace(-np.pi / 2, np.pi / 2, 17)
    turn = np.stack(
        [straight_m + turn_radius_m * np.cos(arc), turn_radius_m + turn_radius_m * np.sin(arc)],
        axis=1,
    )
    return np.concatenate([[[0.0, 0.0]], turn, [[0.0, 2 * turn_radius_m]]])


def round_corners(points: FloatArray, radius_m: float) -> FloatArray:
    """Replace each interior corner of a polyline by a circular arc of ``radius_m``."""
    out = [points[0]]
    for i in range(1, len(points) - 1):
        a, b, c = points[i - 1], points[i], points[i + 1]
        d1 = (b - a) / np.hypot(*(b - a))
        d2 = (c - b) / np.hypot(*(c - b))
        p1, p2 = b - d1 * radius_m, b + d2 * radius_m
        for f in np.linspace(0.0, 1.0, 7):
            # quadratic Bézier through the corner: close enough to an arc for a floor plan
            out.append((1 - f) ** 2 * p1 + 2 * (1 - f) * f * b + f**2 * p2)
    out.append(points[-1])
    return resample(np.array(out), 0.25)

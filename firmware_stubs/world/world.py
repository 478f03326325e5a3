"""Pure. The simulated world: vertical rectangles on the floor (footprint segment in m, height),
pedestrians moving with time (:meth:`World.surfaces_at`), and ray casting against them."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

NO_HIT_M = 1.0e3  # rays that leave the floor plan report this distance


class SurfaceKind(IntEnum):
    """What a surface is; the camera textures each kind differently."""

    WALL = 0
    OBJECT = 1  # a box or a 1 m wide panel standing on the floor
    PEDESTRIAN = 2


@dataclass(frozen=True, slots=True)
class Surfaces:
    """Vertical rectangles as parallel arrays (one row per surface)."""

    segments: FloatArray  # (n, 4) x1, y1, x2, y2 in m
    height_m: FloatArray  # (n,)
    kind: IntArray  # (n,) SurfaceKind
    albedo: FloatArray  # (n,) 0..1 reflectance
    texture_seed: IntArray  # (n,) picks the procedural texture variant

    def __len__(self) -> int:
        return int(self.segments.shape[0])

    @staticmethod
    def empty() -> Surfaces:
        return Surfaces(
            np.zeros((0, 4)),
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
        )

    @staticmethod
    def concat(parts: list[Surfaces]) -> Surfaces:
        parts = [p for p in parts if len(p)] or [Surfaces.empty()]
        return Surfaces(
            np.concatenate([p.segments for p in parts]),
            np.concatenate([p.height_m for p in parts]),
            np.concatenate([p.kind for p in parts]),
            np.concatenate([p.albedo for p in parts]),
            np.concatenate([p.texture_seed for p in parts]),
        )


def box_surfaces(
    centre_xy: tuple[float, float],
    size_m: tuple[float, float],
    heading_rad: float,
    *,
    height_m: float,
    kind: SurfaceKind,
    albedo: float,
    texture_seed: int,
) -> Surfaces:
    """The four sides of a box with footprint ``size_m = (length, depth)`` rotated by heading."""
    cx, cy = centre_xy
    half_l, half_d = size_m[0] / 2, size_m[1] / 2
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    corners = [(-half_l, -half_d), (half_l, -half_d), (half_l, half_d), (-half_l, half_d)]
    pts = [(cx + c * a - s * b, cy + s * a + c * b) for a, b in corners]
    segs = np.array([[*pts[i], *pts[(i + 1) % 4]] for i in range(4)])
    return Surfaces(
        segs,
        np.full(4, height_m),
        np.full(4, int(kind), dtype=np.int64),
        np.full(4, albedo),
        np.full(4, texture_seed, dtype=np.int64),
    )


@dataclass(frozen=True, slots=True)
class Pedestrian:
    """A person walking back and forth between two points at constant speed."""

    start_xy: tuple[float, float]
    end_xy: tuple[float, float]
    speed_mps: float
    phase_s: float  # where on its back-and-forth cycle the person is at t = 0
    albedo: float
    texture_seed: int

    def position_at(self, t_ns: int) -> tuple[float, float, float]:
        """(x, y, heading) at simulated time ``t_ns``: a triangle wave along the walk."""
        ax, ay = self.start_xy
        bx, by = self.end_xy
        length = float(np.hypot(bx - ax, by - ay))
        if length == 0.0 or self.speed_mps == 0.0:
            return ax, ay, 0.0
        travelled = (t_ns * 1e-9 + self.phase_s) * self.speed_mps
        period = 2.0 * length
        pos = travelled % period
        forward = pos <= length
        frac = pos / length if forward else (period - pos) / length
        heading = float(np.arctan2(by - ay, bx - ax)) + (0.0 if forward else np.pi)
        return ax + frac * (bx - ax), ay + frac * (by - ay), heading


PEDESTRIAN_SIZE_M = (0.45, 0.3)  # shoulder width x chest depth
PEDESTRIAN_HEIGHT_M = 1.75


@dataclass(frozen=True, slots=True)
class World:
    """Static surfaces, moving pedestrians and the light of one floor plan."""

    static: Surfaces
    pedestrians: tuple[Pedestrian, ...]
    outdoor: bool
    ceiling_m: float  # indoor ceiling height; outdoors the sky starts above the facades
    light_level: float  # 1.0 = normal office light; dark ~0.08, bright ~4
    light_zones: tuple[tuple[float, float, float], ...]  # (x_from, x_to, factor): "mixed" light
    floor_albedo: float
    seed: int  # texture seed of floor and ceiling

    def surfaces_at(self, t_ns: int) -> Surfaces:
        """Every surface at time ``t_ns`` (pedestrians placed where they walk at that time)."""
        people = []
        for i, person in enumerate(self.pedestrians):
            x, y, heading = person.position_at(t_ns)
            # The footprint's long side faces the walking direction's normal.
            people.append(
                box_surfaces(
                    (x, y),
                    (PEDESTRIAN_SIZE_M[1], PEDESTRIAN_SIZE_M[0]),
                    heading,
                    height_m=PEDESTRIAN_HEIGHT_M,
                    kind=SurfaceKind.PEDESTRIAN,
                    albedo=person.albedo,
                    texture_seed=person.texture_seed + 97 * i,
                )
            )
        return Surfaces.concat([self.static, *people])

    def light_at(self, x_m: float | FloatArray) -> FloatArray:
        """Illumination factor at world x (mixed light: sunlit and shaded zones)."""
        x = np.asarray(x_m, dtype=np.float64)
        factor = np.full(x.shape, self.light_level)
        for x_from, x_to, zone_factor in self.light_zones:
            inside = (x >= x_from) & (x < x_to)
            factor = np.where(inside, factor * zone_factor, factor)
        return factor


@dataclass(frozen=True, slots=True)
class RayHits:
    """The ``k`` nearest hits of each ray, nearest first (distance NO_HIT_M where none)."""

    distance_m: FloatArray  # (rays, k)
    surface: IntArray  # (rays, k) index into the Surfaces, -1 where none
    u_m: FloatArray  # (rays, k) texture coordinate along the segment


def cast_rays(
    origin_xy: tuple[float, float],
    angles_rad: FloatArray,
    surfaces: Surfaces,
    *,
    k: int = 1,
) -> RayHits:
    """Intersect rays from one origin with every surface footprint (vectorised, rays x surfaces).

    Solves ``o + t·d = p + u·e`` for each ray/segment pair; keeps ``t > 0, 0 <= u <= 1`` and
    returns the ``k`` smallest ``t`` per ray, sorted. The back sides of boxes are culled.
    """
    n_rays = angles_rad.shape[0]
    if len(surfaces) == 0:
        return RayHits(
            np.full((n_rays, k), NO_HIT_M),
            np.full((n_rays, k), -1, dtype=np.int64),
            np.zeros((n_rays, k)),
        )
    ox, oy = origin_xy
    dx = np.cos(angles_rad)[:, None]
    dy = np.sin(angles_rad)[:, None]
    seg = surfaces.segments
    px, py = seg[:, 0][None, :], seg[:, 1][None, :]
    ex, ey = (seg[:, 2] - seg[:, 0])[None, :], (seg[:, 3] - seg[:, 1])[None, :]
    denom = dx * ey - dy * ex
    qx, qy = px - ox, py - oy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / denom
        u = (qx * dy - qy * dx) / denom
    valid = (np.abs(denom) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
    # boxes are wound counter-clockwise: a ray sees a side's front iff d·n < 0, i.e. denom < 0;
    # their back sides can never be seen, so they do not use up one of the k hits. Walls are
    # two-sided.
    valid &= (surfaces.kind == SurfaceKind.WALL)[None, :] | (denom < 0)
    dist = np.where(valid, t, NO_HIT_M)
    k_eff = min(k, dist.shape[1])
    if k_eff < dist.shape[1]:
        part = np.argpartition(dist, k_eff - 1, axis=1)[:, :k_eff]
    else:
        part = np.broadcast_to(np.arange(dist.shape[1]), dist.shape).copy()
    part_dist = np.take_along_axis(dist, part, axis=1)
    order = np.argsort(part_dist, axis=1, kind="stable")
    idx = np.take_along_axis(part, order, axis=1)
    best = np.take_along_axis(dist, idx, axis=1)
    seg_len = np.hypot(ex, ey)
    u_m = np.take_along_axis(np.where(valid, u, 0.0) * seg_len, idx, axis=1)
    surf = np.where(best < NO_HIT_M, idx, -1).astype(np.int64)
    if k_eff < k:  # fewer surfaces than requested hits: pad with misses
        pad = k - k_eff
        best = np.pad(best, ((0, 0), (0, pad)), constant_values=NO_HIT_M)
        surf = np.pad(surf, ((0, 0), (0, pad)), constant_values=-1)
        u_m = np.pad(u_m, ((0, 0), (0, pad)))
    return RayHits(best, surf, u_m)


def range_ahead_m(world: World, x_m: float, y_m: float, yaw_rad: float, t_ns: int) -> float:
    """True horizontal distance to the first surface along the heading (the ToF's ray)."""
    return first_hit(world, x_m, y_m, yaw_rad, t_ns)[0]


def first_hit(
    world: World, x_m: float, y_m: float, yaw_rad: float, t_ns: int
) -> tuple[float, SurfaceKind | None]:
    """(distance, kind) of the first surface along the heading; (NO_HIT_M, None) if none."""
    surfaces = world.surfaces_at(t_ns)
    hits = cast_rays((x_m, y_m), np.array([yaw_rad]), surfaces, k=1)
    index = int(hits.surface[0, 0])
    if index < 0:
        return NO_HIT_M, None
    return float(hits.distance_m[0, 0]), SurfaceKind(int(surfaces.kind[index]))


def clearance_m(surfaces: Surfaces, x_m: float, y_m: float) -> float:
    """Distance from a point to the nearest surface footprint (collision check)."""
    if len(surfaces) == 0:
        return NO_HIT_M
    seg = surfaces.segments
    p = np.array([x_m, y_m])
    a, b = seg[:, :2], seg[:, 2:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    s = np.clip(((p - a) * ab).sum(axis=1) / denom, 0.0, 1.0)
    closest = a + s[:, None] * ab
    return float(np.min(np.hypot(*(closest - p).T)))

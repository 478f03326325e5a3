"""Pure. The named scenarios: ``(rng) -> FloorPlan`` builders (world, centreline, planned obstacles,
acquisition characteristics) covering the dataset's metadata axes; ``u-turn`` is the paper's."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_stubs.errors import EmulatorError
from firmware_stubs.world.paths import (
    arc_lengths,
    corridor_walls,
    point_at,
    resample,
    round_corners,
    simplify,
    u_centreline,
)
from firmware_stubs.world.world import (
    FloatArray,
    Pedestrian,
    SurfaceKind,
    Surfaces,
    World,
    box_surfaces,
)
from schemas.acquisition import Behaviour, Characteristics, Light, Obstacles, PathKind, Scenario

LIGHT_LEVELS = {Light.DARK: 0.025, Light.NORMAL: 1.0, Light.BRIGHT: 4.0, Light.MIXED: 1.0}


@dataclass(frozen=True, slots=True)
class PlannedObstacle:
    """A static obstacle as the pilot plans around it (arc length and lateral offset, m)."""

    s_m: float  # arc length of its centre along the centreline
    lateral_m: float  # + left of the centreline
    half_width_m: float  # lateral half extent
    stop_here: bool  # stand_still: the pilot stops in front of it for a while


@dataclass(frozen=True, slots=True)
class FloorPlan:
    """One scenario instance: what the pilot flies and what the sensors observe."""

    name: str
    world: World
    centreline: FloatArray  # (n, 2) m, the corridor's middle, start to end
    width_m: float
    obstacles: tuple[PlannedObstacle, ...]
    characteristics: Characteristics
    cruise_speed_mps: float


@dataclass(frozen=True, slots=True)
class ScenarioSpec:
    """A registry entry."""

    name: str
    summary: str
    characteristics: Characteristics
    build: Callable[[ScenarioSpec, np.random.Generator], FloorPlan]


# ------------------------------------------------------------------------- polyline tools


# ---------------------------------------------------------------------------- obstacles


def _panel(
    centreline: FloatArray,
    s_m: float,
    side: int,
    width_m: float,
    rng: np.random.Generator,
    *,
    panel_width_m: float = 1.0,
    stop_here: bool = False,
) -> tuple[Surfaces, PlannedObstacle]:
    """A 1 m wide, 2 m tall panel leaning on the left (side=+1) or right (-1) wall."""
    p, n = point_at(centreline, s_m)
    lateral = side * (width_m / 2 - panel_width_m / 2 - 0.02)
    centre = p + n * lateral
    heading = float(np.arctan2(n[1], n[0]))  # the panel's length runs along the normal
    surf = box_surfaces(
        (float(centre[0]), float(centre[1])),
        (panel_width_m, 0.25),
        heading,
        height_m=2.0,
        kind=SurfaceKind.OBJECT,
        albedo=float(rng.uniform(0.08, 0.16)),
        texture_seed=int(rng.integers(1 << 30)),
    )
    return surf, PlannedObstacle(s_m, lateral, panel_width_m / 2, stop_here)


def _box(
    centreline: FloatArray,
    s_m: float,
    lateral_m: float,
    rng: np.random.Generator,
    *,
    stop_here: bool = False,
) -> tuple[Surfaces, PlannedObstacle]:
    """A stack of boxes (or a cabinet): 0.5–0.8 m square, 1.6–2.0 m tall."""
    p, n = point_at(centreline, s_m)
    size = float(rng.uniform(0.5, 0.8))
    centre = p + n * lateral_m
    heading = float(np.arctan2(n[1], n[0]) + rng.uniform(-0.2, 0.2))
    surf = box_surfaces(
        (float(centre[0]), float(centre[1])),
        (size, size),
        heading,
        height_m=float(rng.uniform(1.6, 2.0)),
        kind=SurfaceKind.OBJECT,
        albedo=float(rng.uniform(0.08, 0.16)),
        texture_seed=int(rng.integers(1 << 30)),
    )
    return surf, PlannedObstacle(s_m, lateral_m, size / 2 * 1.2, stop_here)


def _crossing_pedestrians(
    centreline: FloatArray, width_m: float, s_list: list[float], rng: np.random.Generator
) -> tuple[Pedestrian, ...]:
    people = []
    for i, s_m in enumerate(s_list):
        p, n = point_at(centreline, s_m)
        half = width_m / 2 - 0.3
        # alternate people crossing the path and people walking along it
        if i % 2 == 0:
            a, b = p + n * half, p - n * half
        else:
            tangent = np.array([n[1], -n[0]])
            a = p + n * rng.uniform(-0.5, 0.5) * half - tangent * 1.5
            b = a + tangent * 3.0
        people.append(
            Pedestrian(
                (float(a[0]), float(a[1])),
                (float(b[0]), float(b[1])),
                speed_mps=float(rng.uniform(0.5, 1.1)),
                phase_s=float(rng.uniform(0, 10)),
                albedo=float(rng.uniform(0.1, 0.2)),
                texture_seed=int(rng.integers(1 << 30)),
            )
        )
    return tuple(people)


def _mixed_zones(length_m: float, rng: np.random.Generator) -> tuple[tuple[float, float, float]]:
    zones = []
    x = float(rng.uniform(1.0, 3.0))
    while x < length_m:
        span = float(rng.uniform(1.5, 3.5))
        zones.append((x, x + span, float(rng.choice([0.15, 4.0]))))
        x += span + float(rng.uniform(1.5, 4.0))
    return tuple(zones)  # type: ignore[return-value]


# ----------------------------------------------------------------------------- builders


def _assemble(
    spec: ScenarioSpec,
    rng: np.random.Generator,
    centreline: FloatArray,
    width_m: float,
    parts: list[tuple[Surfaces, PlannedObstacle]],
    *,
    pedestrians: tuple[Pedestrian, ...] = (),
    wall_height_m: float | None = None,
    cruise_mps: float = 0.7,
) -> FloorPlan:
    ch = spec.characteristics
    outdoor = ch.scenario == Scenario.OUTDOOR
    walls = corridor_walls(
        simplify(centreline),
        width_m,
        height_m=wall_height_m or (6.0 if outdoor else 2.7),
        albedo=float(rng.uniform(0.45, 0.6) if outdoor else rng.uniform(0.6, 0.8)),
        seed=int(rng.integers(1 << 20)),
    )
    light = LIGHT_LEVELS[ch.light]
    extent = float(np.max(centreline[:, 0]) + 2.0)
    zones = _mixed_zones(extent, rng) if ch.light == Light.MIXED else ()
    world = World(
        static=Surfaces.concat([walls, *[s for s, _ in parts]]),
        pedestrians=pedestrians,
        outdoor=outdoor,
        ceiling_m=6.0 if outdoor else 2.7,
        light_level=light,
        light_zones=zones,
        floor_albedo=0.25 if outdoor else 0.35,
        seed=int(rng.integers(1 << 30)),
    )
    return FloorPlan(
        name=spec.name,
        world=world,
        centreline=centreline,
        width_m=width_m,
        obstacles=tuple(sorted((o for _, o in parts), key=lambda o: o.s_m)),
        characteristics=ch,
        cruise_speed_mps=cruise_mps,
    )


def _build_straight(spec: ScenarioSpec, rng: np.random.Generator) -> FloorPlan:
    ch = spec.characteristics
    outdoor = ch.scenario == Scenario.OUTDOOR
    length = float(rng.uniform(22.0, 28.0))
    width = float(rng.uniform(4.0, 6.0) if outdoor else rng.uniform(2.2, 3.0))
    if ch.obstacles == Obstacles.PEDESTRIANS:
        width = max(width, 3.5)
    centreline = np.array([[0.0, 0.0], [length, 0.0]])
    parts = []
    stop = ch.behaviour == Behaviour.STAND_STILL
    if ch.obstacles == Obstacles.OBJECTS:
        s = 4.0
        side = 1
        while s < length - 3.0:
            # near the middle of the path, so the pilot has to swerve round it
            lateral = side * float(rng.uniform(0.0, 0.3))
            parts.append(_box(centreline, s, lateral, rng, stop_here=stop and side > 0))
            s += float(rng.uniform(4.0, 6.5))
            side = -side
    people: tuple[Pedestrian, ...] = ()
    if ch.obstacles == Obstacles.PEDESTRIANS:
        people = _crossing_pedestrians(centreline, width, [5.0, 11.0, 17.0, 22.0], rng)
    return _assemble(spec, rng, centreline, width, parts, pedestrians=people)


def _build_u_turn(spec: ScenarioSpec, rng: np.random.Generator) -> FloorPlan:
    ch = spec.characteristics
    width = 2.0
    straight = 9.0
    centreline = resample(u_centreline(straight, 1.5), 0.25)
    total = float(arc_lengths(centreline)[-1])
    stop = ch.behaviour == Behaviour.STAND_STILL
    s3 = straight + np.pi * 1.5
    positions = [
        (3.0 + rng.uniform(-0.3, 0.3), -1),
        (6.0 + rng.uniform(-0.3, 0.3), 1),
        (s3 + 3.0 + rng.uniform(-0.3, 0.3), -1),
        (s3 + 6.0 + rng.uniform(-0.3, 0.3), 1),
    ]
    parts = [
        _panel(centreline, float(s), side, width, rng, stop_here=stop and i % 2 == 0)
        for i, (s, side) in enumerate(positions)
        if s < total - 1.0
    ]
    return _assemble(spec, rng, centreline, width, parts, cruise_mps=0.5)


def _build_turns(spec: ScenarioSpec, rng: np.random.Generator) -> FloorPlan:
    ch = spec.characteristics
    outdoor = ch.scenario == Scenario.OUTDOOR
    width = float(rng.uniform(3.5, 5.0) if outdoor else rng.uniform(2.0, 2.6))
    legs = [float(rng.uniform(5.0, 8.0)) for _ in range(4)]
    turns = [float(rng.choice([-1.0, 1.0])) * np.pi / 2 for _ in range(3)]
    pts = [np.zeros(2)]
    heading = 0.0
    for i, leg in enumerate(legs):
        pts.append(pts[-1] + leg * np.array([np.cos(heading), np.sin(heading)]))
        if i < len(turns):
            heading += turns[i]
    coarse = np.array(pts)
    centreline = round_corners(coarse, radius_m=width * 0.6)
    parts = []
    people: tuple[Pedestrian, ...] = ()
    total = float(arc_lengths(centreline)[-1])
    stop = ch.behaviour == Behaviour.STAND_STILL
    if ch.obstacles == Obstacles.OBJECTS:
        for i, s in enumerate(np.arange(4.0, total - 3.0, 7.0)):
            lateral = (1 if i % 2 else -1) * float(rng.uniform(0.0, 0.3))
            parts.append(_box(centreline, float(s), lateral, rng, stop_here=stop))
    if ch.obstacles == Obstacles.PEDESTRIANS:
        people = _crossing_pedestrians(
            centreline, width, [float(s) for s in np.arange(5.0, total - 3.0, 6.0)], rng
        )
    return _assemble(spec, rng, centreline, width, parts, pedestrians=people)


def _ch(
    scenario: Scenario,
    path: PathKind,
    obstacles: Obstacles,
    behaviour: Behaviour,
    light: Light,
    height_m: float,
    place_id: str,
) -> Characteristics:
    return Characteristics(
        scenario=scenario,
        path=path,
        obstacles=obstacles,
        behaviour=behaviour,
        light=light,
        height_m=height_m,
        place_id=place_id,
        pilot="scripted",
        notes="emulated",
    )


IN, OUT = Scenario.INDOOR, Scenario.OUTDOOR
NO, OBJ, PED = Obstacles.NONE, Obstacles.OBJECTS, Obstacles.PEDESTRIANS
OVER, STAND, NA = Behaviour.OVERPASSING, Behaviour.STAND_STILL, Behaviour.NOT_APPLICABLE

SCENARIOS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            "corridor-straight",
            "indoor straight corridor, no obstacles, normal light, 1.0 m",
            _ch(IN, PathKind.STRAIGHT, NO, NA, Light.NORMAL, 1.0, "emu-corridor"),
            _build_straight,
        ),
        ScenarioSpec(
            "corridor-dark",
            "indoor straight corridor with boxes, dark, 0.5 m",
            _ch(IN, PathKind.STRAIGHT, OBJ, OVER, Light.DARK, 0.5, "emu-corridor-dark"),
            _build_straight,
        ),
        ScenarioSpec(
            "u-turn",
            "the paper's in-field test: 2 m U corridor, 180° turn, four 1 m panels on "
            "alternating walls, 1.0 m",
            _ch(IN, PathKind.MIXED, OBJ, OVER, Light.NORMAL, 1.0, "emu-u-corridor"),
            _build_u_turn,
        ),
        ScenarioSpec(
            "u-turn-stand",
            "the U corridor; the pilot stands still in front of panels, 0.5 m",
            _ch(IN, PathKind.MIXED, OBJ, STAND, Light.NORMAL, 0.5, "emu-u-corridor"),
            _build_u_turn,
        ),
        ScenarioSpec(
            "office-turns",
            "indoor corridor with three 90° turns, no obstacles, mixed light, 1.5 m",
            _ch(IN, PathKind.TURNS, NO, NA, Light.MIXED, 1.5, "emu-office"),
            _build_turns,
        ),
        ScenarioSpec(
            "hallway-pedestrians",
            "wide indoor hallway with walking people, bright, 1.0 m",
            _ch(IN, PathKind.STRAIGHT, PED, OVER, Light.BRIGHT, 1.0, "emu-hallway"),
            _build_straight,
        ),
        ScenarioSpec(
            "outdoor-bright",
            "outdoor path between facades with objects, bright sun, 1.5 m",
            _ch(OUT, PathKind.STRAIGHT, OBJ, OVER, Light.BRIGHT, 1.5, "emu-campus"),
            _build_straight,
        ),
        ScenarioSpec(
            "outdoor-pedestrians",
            "outdoor path with turns and pedestrians; the pilot waits for them, 1.0 m",
            _ch(OUT, PathKind.TURNS, PED, STAND, Light.NORMAL, 1.0, "emu-campus"),
            _build_turns,
        ),
        ScenarioSpec(
            "outdoor-dusk",
            "outdoor path with turns and objects at dusk (dark), 0.5 m",
            _ch(OUT, PathKind.TURNS, OBJ, OVER, Light.DARK, 0.5, "emu-campus-dusk"),
            _build_turns,
        ),
    )
}
DEFAULT_SCENARIO = "u-turn"


def build_floor_plan(name: str, rng: np.random.Generator) -> FloorPlan:
    """The floor plan of scenario ``name`` drawn with ``rng`` (deterministic per seed)."""
    try:
        spec = SCENARIOS[name]
    except KeyError:
        raise EmulatorError(
            f"unknown scenario {name!r}; choose one of {sorted(SCENARIOS)!r} "
            "(see `dronet-collect emulate --list-scenarios`)"
        ) from None
    return spec.build(spec, rng)

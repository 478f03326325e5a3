"""Pure. The characteristics of one acquisition in PULP-Dronet v3's vocabulary
(``characteristics.json``): every MCAP's ``acquisition`` metadata record, copied into every row."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import StrEnum

from schemas.errors import ConfigError


class Scenario(StrEnum):
    INDOOR = "indoor"
    OUTDOOR = "outdoor"


class PathKind(StrEnum):
    STRAIGHT = "straight"
    TURNS = "turns"
    MIXED = "mixed"


class Obstacles(StrEnum):
    NONE = "none"
    OBJECTS = "objects"
    PEDESTRIANS = "pedestrians"


class Behaviour(StrEnum):
    OVERPASSING = "overpassing"
    STAND_STILL = "stand_still"
    NOT_APPLICABLE = "n/a"


class Light(StrEnum):
    DARK = "dark"
    NORMAL = "normal"
    BRIGHT = "bright"
    MIXED = "mixed"


FLIGHT_HEIGHTS_M: tuple[float, ...] = (0.5, 1.0, 1.5)


@dataclass(frozen=True, slots=True)
class Characteristics:
    """What was flown, where and how; every field is a string in the MCAP metadata record."""

    scenario: Scenario = Scenario.INDOOR
    path: PathKind = PathKind.STRAIGHT
    obstacles: Obstacles = Obstacles.NONE
    behaviour: Behaviour = Behaviour.NOT_APPLICABLE
    light: Light = Light.NORMAL
    height_m: float = 0.5
    date: str = ""  # ISO date of the flight, "2026-12-14"
    place_id: str = ""  # free text id of the place, e.g. "corridor-b2"
    pilot: str = ""
    notes: str = ""

    def to_metadata(self) -> dict[str, str]:
        """The MCAP metadata record (a str -> str map)."""
        return {key: str(value) for key, value in asdict(self).items()}

    @classmethod
    def from_metadata(cls, record: dict[str, str]) -> Characteristics:
        """Parse a metadata record; unknown keys are ignored, bad values raise ConfigError."""
        defaults = cls()
        names = {f.name for f in fields(cls)}
        raw = {k: v for k, v in record.items() if k in names}
        try:
            return cls(
                scenario=Scenario(raw.get("scenario", defaults.scenario)),
                path=PathKind(raw.get("path", defaults.path)),
                obstacles=Obstacles(raw.get("obstacles", defaults.obstacles)),
                behaviour=Behaviour(raw.get("behaviour", defaults.behaviour)),
                light=Light(raw.get("light", defaults.light)),
                height_m=float(raw.get("height_m", defaults.height_m)),
                date=raw.get("date", ""),
                place_id=raw.get("place_id", ""),
                pilot=raw.get("pilot", ""),
                notes=raw.get("notes", ""),
            )
        except ValueError as err:
            raise ConfigError(f"bad acquisition characteristics {raw!r}: {err}") from err

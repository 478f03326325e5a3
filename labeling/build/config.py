"""Pure. The build configuration: frozen dataclasses parsed strictly from TOML (defaults: the
PULP-Dronet v3 paper; keys in ``labeling/build.example.toml``); a bad key is a ConfigError."""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from enum import StrEnum
from typing import Any

from schemas.errors import ConfigError


class YawSource(StrEnum):
    """Which logged variable the yaw-rate label comes from (both deg/s, left positive)."""

    COMMAND = "ctrltarget.yaw"  # the pilot's gamepad command, as the paper
    CONTROLLER = "controller.yawRate"  # the controller's yaw-rate setpoint


class SplitMethod(StrEnum):
    ACQUISITION = "acquisition"  # whole acquisitions, stratified on label bins (default)
    TEMPORAL = "temporal"  # the paper's per-acquisition, per-bin temporal rule


@dataclass(frozen=True, slots=True)
class CollisionConfig:
    threshold_mm: int = 2000  # paper: obstacle in line of sight closer than 2 m
    valid_statuses: tuple[int, ...] = (0,)  # VL53L1x range status 0 = valid


@dataclass(frozen=True, slots=True)
class YawConfig:
    source: YawSource = YawSource.COMMAND
    full_scale_dps: float = 90.0  # full stick; PULP-Dronet's loader divides by 90


@dataclass(frozen=True, slots=True)
class BalanceConfig:
    # Fraction of yaw-rate == 0 frames removed (seeded). pulp-dronet's dataset_partitioning.py
    # keeps a zero-yaw frame with p = 0.15, i.e. removes 85 %.
    remove_fraction: float = 0.85
    # When set, overrides remove_fraction: remove just enough zero-yaw frames that they make up
    # this share of all frames (nothing is removed when the share is already lower).
    target_zero_share: float | None = None


@dataclass(frozen=True, slots=True)
class AugmentConfig:
    enabled: bool = True
    copies_per_frame: int = 1  # augmented copies per training frame (paper: ~2x train size)
    crop_size_px: int = 200  # PULP-Dronet input is 200x200
    flip_probability: float = 0.5  # horizontal flip; negates the yaw-rate label
    brightness_min: float = 0.7  # multiplicative gain drawn uniformly in [min, max]
    brightness_max: float = 1.3
    vignetting_max: float = 0.5  # corner darkening strength drawn uniformly in [0, max]
    blur_probability: float = 0.3  # Gaussian blur applied with this probability
    blur_sigma_max_px: float = 1.5  # sigma drawn uniformly in [0.3, max] when applied
    jpeg_quality: int = 90  # re-encoding quality of augmented copies (originals are not re-encoded)


@dataclass(frozen=True, slots=True)
class SplitConfig:
    method: SplitMethod = SplitMethod.ACQUISITION
    train: float = 0.7
    valid: float = 0.1
    test: float = 0.2
    # temporal method only: frames closer than this to a frame of another split of the same
    # acquisition are dropped (0 = the paper's rule exactly).
    guard_s: float = 0.0


@dataclass(frozen=True, slots=True)
class SyncBoundConfig:
    # refuse a recording whose /sync/match states a p99 uncertainty above this (None: any);
    # the GPIO tick states 6.1 ms, the host clock what its fit found
    max_uncertainty_ms: float | None = None


@dataclass(frozen=True, slots=True)
class OutputConfig:
    # Also store every row's network input decoded: a `pixels` column of crop_size_px^2 uint8
    # (originals centre-cropped as PULP-Dronet's CenterCrop does, copies as they are). A
    # trainer then reads arrays without decoding a JPEG, at ~6x the bytes of the JPEG column.
    pixels: bool = False


@dataclass(frozen=True, slots=True)
class BuildConfig:
    seed: int = 0  # every random choice (balance, split, augmentation) derives from it
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    yaw: YawConfig = field(default_factory=YawConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    split: SplitConfig = field(default_factory=SplitConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    sync: SyncBoundConfig = field(default_factory=SyncBoundConfig)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (enums as strings, tuples as lists), for the manifest."""
        doc: dict[str, Any] = _jsonable(asdict(self))
        return doc

    @property
    def fractions(self) -> tuple[float, float, float]:
        return (self.split.train, self.split.valid, self.split.test)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, StrEnum):
        return str(value)
    return value


_SECTIONS: dict[str, type[Any]] = {
    "collision": CollisionConfig,
    "yaw": YawConfig,
    "balance": BalanceConfig,
    "augment": AugmentConfig,
    "split": SplitConfig,
    "output": OutputConfig,
    "sync": SyncBoundConfig,
}


def _convert(section: str, name: str, default: Any, value: Any) -> Any:
    where = f"{section}.{name}" if section else name
    if isinstance(default, StrEnum):
        try:
            return type(default)(value)
        except ValueError:
            choices = [str(c) for c in type(default)]
            raise ConfigError(
                f"config key {where!r}: {value!r} is not one of {choices!r}"
            ) from None
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config key {where!r}: {value!r} is not true/false")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"config key {where!r}: {value!r} is not an integer")
        return value
    if isinstance(default, float) or default is None:
        if (
            not isinstance(value, int | float)
            or isinstance(value, bool)
            or not math.isfinite(value)
        ):
            raise ConfigError(f"config key {where!r}: {value!r} is not a number")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, list) or not all(isinstance(v, int) for v in value):
            raise ConfigError(f"config key {where!r}: {value!r} is not a list of integers")
        return tuple(value)
    raise AssertionError(f"unhandled config type for {where}")  # pragma: no cover


def _section(section: str, cls: type[Any], table: Any) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"config key {section!r} must be a table ([{section}])")
    defaults = cls()
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown config key {section}.{unknown[0]!s} ({unknown!r}); known keys of "
            f"[{section}]: {names!r}"
        )
    values = {n: _convert(section, n, getattr(defaults, n), table[n]) for n in names if n in table}
    return cls(**values)


def parse_config(text: str, *, source: str = "<config>") -> BuildConfig:
    """Parse TOML text; ``source`` names the file in error messages."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config {source!r} is not valid TOML: {err}") from err
    top_names = [f.name for f in fields(BuildConfig)]
    unknown = sorted(set(doc) - set(top_names))
    if unknown:
        raise ConfigError(
            f"unknown config key {unknown[0]!r} in {source!r}; known keys: {top_names!r}"
        )
    defaults = BuildConfig()
    values: dict[str, Any] = {}
    try:
        for name in top_names:
            if name not in doc:
                continue
            if name in _SECTIONS:
                values[name] = _section(name, _SECTIONS[name], doc[name])
            else:
                values[name] = _convert("", name, getattr(defaults, name), doc[name])
        config = BuildConfig(**values)
        validate(config)
    except ConfigError as err:
        raise ConfigError(f"config {source!r}: {err}") from err
    return config


def validate(config: BuildConfig) -> None:
    """Ranges and consistency; raises ConfigError naming the key."""
    fractions = config.fractions
    if any(f < 0 for f in fractions) or not math.isclose(sum(fractions), 1.0, abs_tol=1e-6):
        raise ConfigError(
            f"split fractions train/valid/test {fractions!r} must be >= 0 and sum to 1"
        )
    a, b = config.augment, config.balance
    checks: list[tuple[str, object, bool]] = [
        (
            "collision.threshold_mm",
            config.collision.threshold_mm,
            config.collision.threshold_mm > 0,
        ),
        ("yaw.full_scale_dps", config.yaw.full_scale_dps, config.yaw.full_scale_dps > 0),
        ("balance.remove_fraction", b.remove_fraction, 0.0 <= b.remove_fraction <= 1.0),
        (
            "balance.target_zero_share",
            b.target_zero_share,
            b.target_zero_share is None or 0.0 <= b.target_zero_share < 1.0,
        ),
        ("augment.copies_per_frame", a.copies_per_frame, a.copies_per_frame >= 0),
        ("augment.crop_size_px", a.crop_size_px, 16 <= a.crop_size_px <= 244),
        ("augment.flip_probability", a.flip_probability, 0.0 <= a.flip_probability <= 1.0),
        ("augment.brightness_min", a.brightness_min, 0.0 < a.brightness_min <= a.brightness_max),
        ("augment.vignetting_max", a.vignetting_max, 0.0 <= a.vignetting_max <= 1.0),
        ("augment.blur_probability", a.blur_probability, 0.0 <= a.blur_probability <= 1.0),
        ("augment.blur_sigma_max_px", a.blur_sigma_max_px, a.blur_sigma_max_px >= 0.3),
        ("augment.jpeg_quality", a.jpeg_quality, 1 <= a.jpeg_quality <= 100),
        ("split.guard_s", config.split.guard_s, config.split.guard_s >= 0.0),
    ]
    for key, value, ok in checks:
        if not ok:
            raise ConfigError(
                f"config key {key!r} = {value!r} is out of range; see labeling/build.example.toml"
            )


class ExportFormat(StrEnum):
    """Layouts `dronet-collect export` writes (kept here so the CLI starts fast)."""

    PULP_DRONET = "pulp-dronet"

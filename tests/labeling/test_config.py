"""The build config: paper defaults, a documented example, strict parsing."""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

import pytest

from labeling.build.config import BuildConfig, SplitMethod, YawSource, parse_config
from schemas.errors import ConfigError

EXAMPLE = Path(__file__).resolve().parents[2] / "labeling" / "build.example.toml"


def test_defaults_are_the_papers_settings() -> None:
    config = BuildConfig()
    assert config.collision.threshold_mm == 2000
    assert config.collision.valid_statuses == (0,)
    assert config.yaw.source is YawSource.COMMAND
    assert config.yaw.full_scale_dps == 90.0
    assert config.fractions == (0.7, 0.1, 0.2)
    assert config.split.method is SplitMethod.ACQUISITION
    assert config.augment.enabled and config.augment.crop_size_px == 200


def test_the_example_parses_to_the_defaults() -> None:
    assert parse_config(EXAMPLE.read_text(), source=str(EXAMPLE)) == BuildConfig()


def test_the_example_documents_every_key() -> None:
    text = EXAMPLE.read_text()
    for f in fields(BuildConfig):
        section = getattr(BuildConfig(), f.name)
        if hasattr(section, "__dataclass_fields__"):
            assert f"[{f.name}]" in text
            for key in section.__dataclass_fields__:
                line = re.search(rf"^#? ?{key} = .*$", text, flags=re.MULTILINE)
                assert line, f"{f.name}.{key} is not in the example"
                block = text[: line.start()].split("\n\n")[-1].splitlines()
                assert any(b.startswith("#") for b in block), f"{f.name}.{key} has no comment"
        else:
            assert re.search(rf"^{f.name} = ", text, flags=re.MULTILINE)


def test_values_are_parsed() -> None:
    config = parse_config(
        'seed = 7\n[split]\nmethod = "temporal"\nguard_s = 1\n[balance]\ntarget_zero_share = 0.2\n'
    )
    assert config.seed == 7
    assert config.split.method is SplitMethod.TEMPORAL
    assert config.split.guard_s == 1.0
    assert config.balance.target_zero_share == 0.2


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("sed = 1", "unknown config key 'sed'"),
        ("[split]\ntrian = 0.7", "unknown config key split.trian"),
        ("[augment.extra]\nx = 1", "unknown config key augment.extra"),
        ("seed = 'one'", "'seed': 'one' is not an integer"),
        ("[split]\nmethod = 'random'", "is not one of"),
        ("[split]\ntrain = 0.8", "must be >= 0 and sum to 1"),
        ("[augment]\nflip_probability = 2.0", "'augment.flip_probability' = 2.0"),
        ("[collision]\nvalid_statuses = 0", "not a list of integers"),
        ("seed = ", "not valid TOML"),
    ],
)
def test_bad_config_is_one_line(text: str, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(text, source="b.toml")
    assert needle in str(err.value)
    assert "\n" not in str(err.value)

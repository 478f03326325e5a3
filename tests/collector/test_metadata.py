"""--meta / --meta-file parsing into metadata records."""

from __future__ import annotations

import pytest

from collector.errors import RecordingError
from collector.metadata import build_metadata


def test_pairs_and_file_merge_with_options_winning() -> None:
    toml = 'light = "bright"\nplace_id = "lab"\n[emulator]\nseed = 7\nscenario = "corridor"\n'
    records = build_metadata(
        ["light=dark", "emulator.seed=8"], toml, source="m.toml", today="2026-12-14"
    )
    assert records["acquisition"]["light"] == "dark"
    assert records["acquisition"]["place_id"] == "lab"
    assert records["acquisition"]["date"] == "2026-12-14"
    assert records["acquisition"]["scenario"] == "indoor"  # defaults are written out
    assert records["emulator"] == {"seed": "8", "scenario": "corridor"}


@pytest.mark.parametrize(
    ("pairs", "message"),
    [
        (["lihgt=dark"], "unknown acquisition keys"),
        (["light=purple"], "purple"),
        (["light"], "expected KEY=VALUE"),
        (["collector.version=9"], "written by the recorder"),
    ],
)
def test_bad_metadata_is_refused_before_the_flight(pairs: list[str], message: str) -> None:
    with pytest.raises(RecordingError, match=message):
        build_metadata(pairs, None, source="-", today="2026-12-14")


def test_bad_toml_names_the_file() -> None:
    with pytest.raises(RecordingError, match=r"m\.toml"):
        build_metadata([], "light = ", source="m.toml", today="2026-12-14")

"""The output rule: never over an input, replace only what the same command made."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from formats.errors import OutputError
from formats.outputs import check_output, overlap


def test_overlap_names_how_an_output_meets_an_input(tmp_path: Path) -> None:
    sessions = tmp_path / "s"
    (sessions / "a").mkdir(parents=True)
    recording = sessions / "a.mcap"
    recording.write_bytes(b"x")
    assert overlap(sessions, sessions) == "is"
    assert overlap(tmp_path / "s" / ".." / "s", sessions) == "is"
    assert overlap(tmp_path, recording) == "contains"
    assert overlap(sessions / "a" / "dataset", sessions) == "lies inside"
    assert overlap(tmp_path / "other", sessions) is None
    assert overlap(tmp_path / "s2", sessions) is None  # a common prefix is not a parent
    link = tmp_path / "link"
    link.symlink_to(sessions)
    assert overlap(link, sessions) == "is"
    hard = tmp_path / "hard.mcap"
    os.link(recording, hard)
    assert overlap(hard, recording) == "is"


def test_an_existing_output_is_replaced_only_when_ours_and_asked(tmp_path: Path) -> None:
    out = tmp_path / "out"
    new = check_output(out, [], option="--out", overwrite=False, kind="ours", ours=bool)
    assert new.replaces is None and new.replaced_line() is None
    out.mkdir()
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_output(out, [], option="--out", overwrite=False, kind="ours", ours=lambda p: True)
    with pytest.raises(OutputError, match="is not ours; nothing was replaced"):
        check_output(out, [], option="--out", overwrite=True, kind="ours", ours=lambda p: False)
    replaced = check_output(out, [], option="--out", overwrite=True, kind="ours", ours=Path.is_dir)
    assert replaced.replaced_line() == f"replaced {str(out)!r} (ours)"


def test_an_overlap_is_refused_even_with_overwrite(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="is the input"):
        check_output(tmp_path, [tmp_path], option="--out", overwrite=True, kind="k", ours=bool)
    with pytest.raises(OutputError, match="contains the input"):
        check_output(
            tmp_path, [tmp_path / "x.mcap"], option="--out", overwrite=True, kind="k", ours=bool
        )

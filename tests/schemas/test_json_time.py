"""Host times in JSON are ``{sec, nsec}`` objects; every reader takes them and the integer ns of
recordings made before, to the same tables and the same dataset."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from collector.sync.recording_io import read_recording
from labeling.build.config import BuildConfig
from labeling.build.pipeline import build_dataset
from labeling.recordings.load import load_acquisition
from schemas import topics
from schemas.json_time import NS_PER_S, time_json, time_ns, with_ns_times
from tests.conftest import property_settings
from tests.fixtures.mcap_factory import make_frames, write_acquisition, write_session


@property_settings(200)
@given(st.integers(min_value=0, max_value=2**63 - 1))
def test_time_objects_hold_every_int64_ns(t_ns: int) -> None:
    obj = time_json(t_ns)
    assert 0 <= obj["nsec"] < NS_PER_S and obj["sec"] < 2**53  # exact as JavaScript numbers
    assert time_ns(obj) == t_ns
    assert time_ns(json.loads(json.dumps(obj))) == t_ns


@pytest.mark.parametrize(
    "bad", [{"sec": 1}, {"sec": 1, "nsec": NS_PER_S}, {"sec": 1.5, "nsec": 0}, "12", None, 1.0]
)
def test_malformed_times_are_refused(bad: object) -> None:
    with pytest.raises(ValueError):
        time_ns(bad)


def test_both_forms_give_the_integer() -> None:
    new = with_ns_times({"seq": 1, "host_receive_time": {"sec": 1797435696, "nsec": 274533218}})
    assert new == {"seq": 1, "host_receive_ns": 1797435696274533218}
    assert with_ns_times({"host_receive_ns": 5}) == {"host_receive_ns": 5}


@pytest.fixture(scope="module")
def two_forms(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("forms")
    write_session(root / "new", 3, n_frames=30)
    write_session(root / "old", 3, n_frames=30, legacy_json=True)
    return root / "new", root / "old"


def test_the_two_forms_differ_on_disk(two_forms: tuple[Path, Path]) -> None:
    new, old = two_forms
    assert (new / "acq00.mcap").read_bytes() != (old / "acq00.mcap").read_bytes()


def test_load_reads_both_forms_alike(two_forms: tuple[Path, Path]) -> None:
    new, old = two_forms
    a = load_acquisition(new / "acq01.mcap", with_states=True)
    b = load_acquisition(old / "acq01.mcap", with_states=True)
    pd.testing.assert_frame_equal(a.frames, b.frames)
    assert a.states is not None and b.states is not None
    pd.testing.assert_frame_equal(a.states, b.states)
    assert int(a.frames["host_receive_ns"].iloc[0]) > 2**53  # the values that need it


def test_resync_reads_both_forms_alike(two_forms: tuple[Path, Path]) -> None:
    new, old = two_forms
    a, b = read_recording(new / "acq02.mcap"), read_recording(old / "acq02.mcap")
    for name in ("seq", "tick", "host_ns", "first_byte_ns", "size_bytes"):
        assert np.array_equal(getattr(a.frames, name), getattr(b.frames, name)), name
    for sa, sb in zip(a.states, b.states, strict=True):
        assert np.array_equal(sa.host_ns, sb.host_ns) and np.array_equal(sa.tick_raw, sb.tick_raw)


def test_build_makes_the_same_dataset_from_both_forms(
    two_forms: tuple[Path, Path], tmp_path: Path
) -> None:
    new, old = two_forms
    hashes = []
    for source in (new, old):
        out = tmp_path / source.name
        build_dataset(source, out, BuildConfig(), workers=1, show_progress=False)
        hashes.append(json.loads((out / "manifest.json").read_text())["content_sha256"])
    assert hashes[0] == hashes[1]


def test_unmatched_fields_are_absent_not_null(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    frames = [replace(f, matched=i % 3 != 0) for i, f in enumerate(make_frames(20))]
    acquisition = write_acquisition(tmp_path, "acq", frames=frames)
    with acquisition.path.open("rb") as stream:
        bodies = [
            json.loads(m.data)
            for _s, c, m in make_reader(stream).iter_messages()
            if c.message_encoding == "json"
        ]
    assert bodies and not any(v is None for body in bodies for v in body.values())
    assert any(body.get("matched") is False for body in bodies)  # not vacuous
    assert not any("host_receive_ns" in body for body in bodies)


def _blocks(n: int, *, legacy: bool, legacy_at: int = -1) -> list[bytes]:
    out = []
    for i in range(n):
        t_ns = 1_797_435_696_274_533_218 + 10_000_000 * i
        host = (
            b'"host_receive_ns":%d' % t_ns
            if legacy or i == legacy_at
            else b'"host_receive_time":{"sec":%d,"nsec":%d}' % divmod(t_ns, NS_PER_S)
        )
        out.append(
            b'{"tick":%d,"tick_raw":%d,"epoch":0,%s,"range":{"front":%d}}' % (i, i, host, 900 + i)
        )
    return out


@pytest.mark.parametrize("case", ["new", "mixed"])
def test_the_state_log_reads_time_objects_exactly(case: str) -> None:
    from labeling.recordings.load import states_from_messages
    from labeling.recordings.states import block_table_arrow

    topic = topics.log_block_topic("range")
    path = Path("x.mcap")
    new = _blocks(6, legacy=False, legacy_at=3 if case == "mixed" else -1)
    got = states_from_messages({topic: new}, [topic], path)
    expected = states_from_messages({topic: _blocks(6, legacy=True)}, [topic], path)
    pd.testing.assert_frame_equal(got, expected)
    assert int(got["host_receive_ns"].iloc[0]) == 1_797_435_696_274_533_218
    assert (block_table_arrow(new) is not None) == (case == "new")  # Arrow reads the objects


def test_a_malformed_time_is_a_damaged_file() -> None:
    from labeling.errors import DatasetError
    from labeling.recordings.load import states_from_messages

    topic = topics.log_block_topic("range")
    bad = [m.replace(b'"nsec":', b'"nsec":1', 1) for m in _blocks(3, legacy=False)]  # >= 1e9
    with pytest.raises(DatasetError):
        states_from_messages({topic: bad}, [topic], Path("x.mcap"))

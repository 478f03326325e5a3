"""The MCAP loader: frame tables and JPEGs back from contract files; one-line errors otherwise."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from labeling.errors import DatasetError
from labeling.recordings.jpegs import JpegReader, iter_jpegs
from labeling.recordings.load import (
    FRAME_COLUMNS,
    find_recordings,
    load_acquisition,
    load_recordings,
)
from schemas import topics
from schemas.overrides import FrameEdit, Overrides, dump_overrides
from tests.fixtures.mcap_factory import (
    FixtureFrame,
    render_frame,
    truncate,
    write_acquisition,
    write_session,
)


def test_frame_table_matches_what_was_written(tmp_path: Path) -> None:
    written = write_acquisition(tmp_path, "flight", n_frames=25, seed=3)
    acq = load_acquisition(written.path)
    assert acq.acquisition_id == "flight"
    assert list(acq.frames.columns) == list(FRAME_COLUMNS)
    assert acq.frames["frame_seq"].tolist() == list(range(25))
    assert acq.frames["tick"].tolist() == list(written.frame_ticks)
    assert acq.frames["t_exposure_ns"].tolist() == list(written.t_exposure_ns)
    assert acq.frames["range_mm"].tolist() == [f.range_mm for f in written.frames]
    assert acq.frames["yaw_rate_cmd_dps"].tolist() == [f.yaw_rate_cmd_dps for f in written.frames]
    assert acq.characteristics == written.characteristics
    assert acq.emulated
    assert set(acq.metadata) >= {topics.META_ACQUISITION, topics.META_COLLECTOR, topics.META_SYNC}


def test_unmatched_frames_have_null_state(tmp_path: Path) -> None:
    frames = [FixtureFrame(), FixtureFrame(matched=False), FixtureFrame(range_mm=900)]
    acq = load_acquisition(write_acquisition(tmp_path, frames=frames).path)
    assert acq.frames["matched"].tolist() == [True, False, True]
    assert acq.frames["range_mm"].isna().tolist() == [False, True, False]
    assert np.isnan(acq.frames["yaw_rate_cmd_dps"].iloc[1])


def test_frames_sharing_a_receive_time_keep_their_own_images(tmp_path: Path) -> None:
    fixture = write_acquisition(tmp_path, n_frames=6, paired_receives=True)
    acq = load_acquisition(fixture.path)
    log_times = dict(zip(acq.frames["frame_seq"], acq.frames["host_receive_ns"], strict=True))
    assert log_times[0] == log_times[1]  # the case under test
    streamed = dict(iter_jpegs(acq.path, log_times))
    expected = {seq: render_frame(seq, frame) for seq, frame in enumerate(fixture.frames)}
    assert streamed == expected
    with JpegReader(acq.path, acq.frames) as reader:
        assert [reader.get(seq) for seq in range(6)] == [expected[s] for s in range(6)]


def test_jpegs_stream_and_random_access_agree(tmp_path: Path) -> None:
    acq = load_acquisition(write_acquisition(tmp_path, n_frames=12).path)
    log_times = dict(zip(acq.frames["frame_seq"], acq.frames["host_receive_ns"], strict=True))
    streamed = dict(iter_jpegs(acq.path, log_times))
    assert sorted(streamed) == list(range(12))
    with JpegReader(acq.path, acq.frames) as reader:
        for seq in (0, 7, 11):
            assert reader.get(seq) == streamed[seq]
    image = cv2.imdecode(np.frombuffer(streamed[3], np.uint8), cv2.IMREAD_GRAYSCALE)
    assert image is not None and image.shape == (244, 324)


def test_fixture_images_decode_with_the_generic_protobuf_decoder(tmp_path: Path) -> None:
    path = write_acquisition(tmp_path, n_frames=3).path
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(topics=[topics.CAMERA_IMAGE]))
    assert [d.decoded_message.format for d in decoded] == ["jpeg"] * 3


def test_directory_lists_recordings_sorted(tmp_path: Path) -> None:
    write_session(tmp_path, 3, n_frames=5)
    (tmp_path / "notes.txt").write_text("not a recording")
    assert [p.name for p in find_recordings(tmp_path)] == ["acq00.mcap", "acq01.mcap", "acq02.mcap"]
    assert [a.acquisition_id for a in load_recordings(tmp_path)] == ["acq00", "acq01", "acq02"]


def test_overrides_sidecar_is_loaded(tmp_path: Path) -> None:
    path = write_acquisition(tmp_path, "acq0", n_frames=5).path
    edits = Overrides("acq0", {2: FrameEdit(collision=1), 3: FrameEdit(deleted=True)})
    (tmp_path / "acq0.overrides.json").write_text(dump_overrides(edits))
    assert load_acquisition(path).overrides == edits


def _one_line(err: pytest.ExceptionInfo[DatasetError]) -> str:
    message = str(err.value)
    assert "\n" not in message
    return message


def test_empty_directory(tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as err:
        load_recordings(tmp_path)
    assert "no recordings" in _one_line(err)


def test_not_an_mcap(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_bytes(b"PNG definitely not an mcap file" * 10)
    with pytest.raises(DatasetError) as err:
        load_recordings(tmp_path)
    assert "not an MCAP file" in _one_line(err)


def test_truncated_recording_points_to_recover(tmp_path: Path) -> None:
    path = truncate(write_acquisition(tmp_path, n_frames=20).path, 0.6)
    with pytest.raises(DatasetError) as err:
        load_acquisition(path)
    assert "dronet-collect recover" in _one_line(err)


def test_missing_sync_points_to_resync(tmp_path: Path) -> None:
    path = write_acquisition(tmp_path, n_frames=5, omit_topics=[topics.SYNC_MATCH]).path
    with pytest.raises(DatasetError) as err:
        load_acquisition(path)
    assert f"dronet-collect resync {path}" in _one_line(err)


def test_foreign_mcap_lacks_our_channels(tmp_path: Path) -> None:
    path = write_acquisition(
        tmp_path, n_frames=5, omit_topics=[topics.CAMERA_IMAGE, topics.CAMERA_FRAME]
    ).path
    with pytest.raises(DatasetError) as err:
        load_acquisition(path)
    assert "not a dronet-collect recording" in _one_line(err)


def test_overrides_for_another_acquisition_is_an_error(tmp_path: Path) -> None:
    path = write_acquisition(tmp_path, "acq0", n_frames=5).path
    (tmp_path / "acq0.overrides.json").write_text(dump_overrides(Overrides("other")))
    with pytest.raises(DatasetError) as err:
        load_acquisition(path)
    assert "'other'" in _one_line(err)


def test_a_resynced_recording_stands_for_its_original(tmp_path: Path) -> None:
    write_acquisition(tmp_path, "acq0", n_frames=5, omit_topics=[topics.SYNC_MATCH])
    resynced = write_acquisition(tmp_path, "acq0.resync", n_frames=5).path
    write_acquisition(tmp_path, "acq1", n_frames=5)
    assert find_recordings(tmp_path) == [resynced, tmp_path / "acq1.mcap"]
    (tmp_path / "acq0.overrides.json").write_text(
        dump_overrides(Overrides("acq0", {1: FrameEdit(deleted=True)}))
    )
    acq = load_acquisition(resynced)
    assert acq.acquisition_id == "acq0"
    assert acq.overrides is not None and 1 in acq.overrides.frames


def _block_messages(n: int, **overrides: bytes) -> list[bytes]:
    """Log-block messages as the recorder writes them (compact JSON, one object each)."""
    rows = []
    for i in range(n):
        rows.append(
            overrides.get(
                str(i),
                b'{"tick":%d,"tick_raw":%d,"epoch":0,"host_receive_ns":%d,'
                b'"range":{"front":%d},"controller":{"yawRate":%r}}'
                % (i, i, 1_000_000 * i + 7, 1000 + i, 0.5 * i - 3.25),
            )
        )
    return rows


ARROW_CASES = {"regular", "nan", "int-in-float-column"}  # the others take the slow path


@pytest.mark.parametrize(
    "case",
    [
        "regular",
        "float-in-int-column",  # pandas makes the column float64; Arrow's int64 refuses it
        "nan",  # Python's json writes NaN; Arrow's reader reads it as NaN too
        "extra-field",
        "int-in-float-column",  # Arrow reads 2 as 2.0, as pandas does for a mixed column
        "newline-inside",
    ],
)
def test_state_table_arrow_path_equals_the_message_by_message_decode(case: str) -> None:
    from labeling.recordings.load import decode_topics, states_from_messages
    from labeling.recordings.states import block_table_arrow, state_table

    edits = {
        "regular": {},
        "float-in-int-column": {
            "3": b'{"tick":3,"tick_raw":3,"epoch":0,"host_receive_ns":3000007,'
            b'"range":{"front":1003.5},"controller":{"yawRate":-1.75}}'
        },
        "nan": {
            "2": b'{"tick":2,"tick_raw":2,"epoch":0,"host_receive_ns":2000007,'
            b'"range":{"front":1002},"controller":{"yawRate":NaN}}'
        },
        "extra-field": {
            "4": b'{"tick":4,"tick_raw":4,"epoch":0,"host_receive_ns":4000007,'
            b'"range":{"front":1004,"back":5},"controller":{"yawRate":-1.25}}'
        },
        "int-in-float-column": {
            "5": b'{"tick":5,"tick_raw":5,"epoch":0,"host_receive_ns":5000007,'
            b'"range":{"front":1005},"controller":{"yawRate":2}}'
        },
        "newline-inside": {
            "1": b'{"tick":1,"tick_raw":1,"epoch":0,"host_receive_ns":1000007,\n'
            b'"range":{"front":1001},"controller":{"yawRate":-2.75}}'
        },
    }[case]
    base = topics.log_block_topic("range")
    other = topics.log_block_topic("state")
    raw = {
        base: _block_messages(8, **edits),
        other: [
            b'{"tick":%d,"epoch":0,"host_receive_ns":%d,"stateEstimate":{"x":%r}}'
            % (i, 2_000_000 * i, 0.1 * i)
            for i in range(4)
        ],
    }
    path = Path("x.mcap")
    expected = state_table(decode_topics(raw, path), [base, other])
    got = states_from_messages(raw, [base, other], path)
    pd.testing.assert_frame_equal(got, expected)
    # the cases Arrow reads itself, the others fall back: both ways are compared above
    arrow_read = block_table_arrow(raw[base]) is not None
    assert arrow_read == (case in ARROW_CASES), (case, arrow_read)
    assert list(got.columns)[:4] == ["tick", "epoch", "host_receive_ns", "range.front"]
    if case == "nan":
        assert got["controller.yawRate"].isna().sum() == 1
    if case == "float-in-int-column":
        assert got["range.front"].dtype == np.float64


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_nearest_merge_of_blocks_is_pandas_merge_asof(seed: int) -> None:
    # small key ranges: many ties and repeated receive times, the cases where "nearest" must
    # pick what merge_asof picks
    from labeling.recordings.states import merge_blocks

    rng = np.random.default_rng(seed)
    span = int(rng.integers(1, 60))

    def block(n: int, prefix: str) -> pd.DataFrame:
        return pd.DataFrame(
            {
                "tick": np.arange(n),
                "epoch": 0,
                "host_receive_ns": rng.integers(0, span, n),
                f"{prefix}.x": rng.random(n),
                f"{prefix}.i": rng.integers(0, 9, n),
            }
        )

    n_range, n_state, n_attitude = (int(v) for v in rng.integers(1, 40, 3))
    blocks = {
        topics.log_block_topic("range"): block(n_range, "range"),
        topics.log_block_topic("state"): block(n_state, "stateEstimate"),
        topics.log_block_topic("attitude"): block(n_attitude, "stabilizer"),
    }
    table = blocks[topics.log_block_topic("range")].sort_values("host_receive_ns", kind="stable")
    for topic in sorted(set(blocks) - {topics.log_block_topic("range")}):
        other = blocks[topic].sort_values("host_receive_ns", kind="stable")
        other = other.drop(columns=["tick", "epoch"])
        table = pd.merge_asof(table, other, on="host_receive_ns", direction="nearest")
    pd.testing.assert_frame_equal(merge_blocks(blocks), table.reset_index(drop=True))

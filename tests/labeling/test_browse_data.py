"""The browser's data adapter and its edit path, on real MCAP files and a real Parquet dataset."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from dronet_collect.cli import app
from formats.hashing import sha256_file
from labeling.browse.overrides import read_overrides, write_overrides
from labeling.browse.sources import DatasetSource, RecordingsSource, open_source
from labeling.browse.state import FilterField
from labeling.browse.view import BrowseApp
from labeling.build.config import BuildConfig, CollisionConfig
from labeling.build.pipeline import build_dataset
from labeling.errors import BrowseError
from schemas.overrides import FrameEdit, Overrides, parse_overrides
from tests.fixtures.mcap_factory import render_frame, write_acquisition, write_session

runner = CliRunner()


def test_recordings_source_reads_frames_labels_and_jpegs_as_recorded(tmp_path: Path) -> None:
    written = write_session(tmp_path, 2, n_frames=25, seed=3)
    source = open_source(tmp_path)
    assert isinstance(source, RecordingsSource)
    assert [s.acquisition_id for s in source.sequences()] == ["acq00", "acq01"]
    acq = written[1]
    track = source.track("acq01")
    assert len(track) == 25
    assert track.frame_seq.tolist() == list(range(25))
    assert track.t_exposure_ns.tolist() == list(acq.t_exposure_ns)
    assert track.range_mm.tolist() == [f.range_mm for f in acq.frames]
    expected = [int(f.range_status == 0 and f.range_mm < 2000) for f in acq.frames]
    assert track.collision.tolist() == expected
    assert np.allclose(
        track.yaw_rate, np.clip([f.yaw_rate_cmd_dps / 90 for f in acq.frames], -1, 1)
    )
    assert track.has_pose
    assert source.jpeg("acq01", 7) == render_frame(7, acq.frames[7])
    assert source.overrides_path("acq01") == tmp_path / "acq01.overrides.json"


def test_unmatched_frames_have_unknown_labels(tmp_path: Path) -> None:
    from tests.fixtures.mcap_factory import FixtureFrame

    frames = [FixtureFrame(), FixtureFrame(matched=False), FixtureFrame(range_mm=900)]
    write_acquisition(tmp_path, "gap", frames=frames)
    track = open_source(tmp_path).track("gap")
    assert track.collision.tolist() == [0, -1, 1]
    assert track.range_status.tolist() == [0, -1, 0]
    assert np.isnan(track.range_mm[1]) and np.isnan(track.x_m[1])


def _jpeg(value: int) -> bytes:
    ok, data = cv2.imencode(".jpg", np.full((244, 324), value, dtype=np.uint8))
    assert ok
    return bytes(data.tobytes())


def _write_dataset(root: Path) -> None:
    """A small dataset in DESIGN §5's shape: two splits, one augmented copy to be skipped."""
    rows: dict[str, list[tuple[str, int, str | None]]] = {
        "train": [("a1", 0, None), ("a1", 1, None), ("a1", 1, '{"flip": true}')],
        "test": [("b2", 5, None), ("b2", 6, None), ("b2", 7, None)],
    }
    for split, entries in rows.items():
        (root / f"split={split}").mkdir(parents=True)
        table = pa.table(
            {
                "acquisition_id": [e[0] for e in entries],
                "frame_seq": pa.array([e[1] for e in entries], pa.int64()),
                "t_exposure_ns": pa.array([e[1] * 100_000_000 for e in entries], pa.int64()),
                "image": [_jpeg(10 * e[1]) for e in entries],
                "width": [200] * 3,
                "height": [200] * 3,
                "yaw_rate": [0.5, -0.5, -0.5],
                "collision": pa.array([1, 0, 0], pa.int8()),
                "range_mm": pa.array([900, None, 3000], pa.int64()),
                "range_status": pa.array([0, None, 0], pa.int64()),
                "yaw_rate_dps": [45.0, -45.0, -45.0],
                "augmentation": pa.array([e[2] for e in entries], pa.string()),
                "source_frame_seq": pa.array([e[1] for e in entries], pa.int64()),
                "scenario": ["indoor" if split == "train" else "outdoor"] * 3,
                "path": ["straight"] * 3,
                "obstacles": ["none"] * 3,
                "behaviour": ["n/a"] * 3,
                "light": ["normal"] * 3,
                "height_m": [0.5] * 3,
                "place_id": ["p"] * 3,
                "date": ["2026-12-14"] * 3,
            }
        )
        pq.write_table(table, root / f"split={split}" / "part-0.parquet")
    _write_manifest(root, {"inputs": [{"acquisition_id": a, "splits": []} for a in ("a1", "b2")]})


def _write_manifest(root: Path, fields: dict[str, object]) -> None:
    """The manifest a dataset is browsed with: every data file listed with its sha256."""
    files = {p.relative_to(root).as_posix(): sha256_file(p) for p in root.rglob("*.parquet")}
    doc = {"format": "dronet-collect dataset", "schema_version": 2, "files": files, **fields}
    (root / "manifest.json").write_text(json.dumps(doc))


def test_dataset_source_lists_original_frames_and_is_read_only_without_sessions(
    tmp_path: Path,
) -> None:
    _write_dataset(tmp_path / "ds")
    source = open_source(tmp_path / "ds")
    assert isinstance(source, DatasetSource)
    infos = {s.acquisition_id: s for s in source.sequences()}
    assert infos["a1"].n_frames == 2 and infos["b2"].n_frames == 3
    assert str(infos["b2"].characteristics.scenario) == "outdoor"
    assert (infos["a1"].split, infos["b2"].split) == ("train", "test")
    track = source.track("a1")
    assert track.frame_seq.tolist() == [0, 1]
    assert track.collision.tolist() == [1, 0]
    assert np.isnan(track.range_mm[1]) and track.range_status[1] == -1
    assert not track.has_pose
    assert source.jpeg("a1", 1) == _jpeg(10)
    assert source.overrides_path("a1") is None


def test_dataset_edits_go_beside_the_recordings(tmp_path: Path) -> None:
    _write_dataset(tmp_path / "ds")
    (tmp_path / "sessions").mkdir()
    source = open_source(tmp_path / "ds", tmp_path / "sessions")
    assert source.overrides_path("b2") == tmp_path / "sessions" / "b2.overrides.json"
    inputs = [{"acquisition_id": "b2", "path": str(tmp_path / "sessions" / "b2.mcap")}]
    _write_manifest(tmp_path / "ds", {"inputs": inputs})
    assert open_source(tmp_path / "ds").overrides_path("b2") == (
        tmp_path / "sessions" / "b2.overrides.json"
    )


def test_open_source_rejects_what_it_cannot_browse(tmp_path: Path) -> None:
    with pytest.raises(BrowseError, match="no recordings"):
        open_source(tmp_path)
    (tmp_path / "f").write_text("x")
    with pytest.raises(BrowseError, match="not a directory"):
        open_source(tmp_path / "f")
    (tmp_path / "ds" / "split=x").mkdir(parents=True)
    (tmp_path / "ds" / "split=x" / "a.parquet").write_bytes(b"PAR1")
    with pytest.raises(BrowseError, match=r"no manifest\.json"):
        open_source(tmp_path / "ds")  # a dataset is browsed only with its manifest
    _write_manifest(tmp_path / "ds", {"inputs": []})
    (tmp_path / "ds" / "split=x" / "a.parquet").write_bytes(b"PAR1 damaged")
    with pytest.raises(BrowseError, match="1 damaged or changed"):
        open_source(tmp_path / "ds")
    (tmp_path / "bad.mcap").write_bytes(b"not an mcap")
    with pytest.raises(BrowseError, match="not an MCAP"):
        open_source(tmp_path)


def test_browse_command_bad_input_is_one_line_exit_2(tmp_path: Path) -> None:
    result = runner.invoke(app, ["browse", str(tmp_path), "--port", "0"])
    assert result.exit_code == 2
    assert result.output.strip().startswith("dronet-collect: error: no recordings")
    assert len(result.output.strip().splitlines()) == 1


def test_overrides_round_trip_atomically(tmp_path: Path) -> None:
    path = tmp_path / "a.overrides.json"
    assert read_overrides(path, "a") == Overrides("a")
    edits = Overrides("a", {3: FrameEdit(collision=1), 5: FrameEdit(deleted=True)})
    write_overrides(path, edits)
    assert read_overrides(path, "a") == edits
    assert [p.name for p in tmp_path.iterdir()] == ["a.overrides.json"]  # no temp file left
    with pytest.raises(BrowseError, match="not 'b'"):
        read_overrides(path, "b")
    path.write_text("{")
    with pytest.raises(BrowseError, match="bad overrides"):
        read_overrides(path, "a")


def test_an_unwritable_sidecar_is_our_error(tmp_path: Path) -> None:
    with pytest.raises(BrowseError, match="cannot save overrides"):
        write_overrides(tmp_path / "missing-dir" / "a.overrides.json", Overrides("a"))


@pytest.mark.slow
def test_concurrent_edits_all_land_in_the_sidecar(tmp_path: Path) -> None:
    """viser runs callbacks in a 32-thread pool: overlapping edits must not lose each other."""
    write_acquisition(tmp_path, "acq0", n_frames=40, seed=2)
    viewer = BrowseApp(open_source(tmp_path), port=0)
    try:
        track = open_source(tmp_path).track("acq0")
        barrier = threading.Barrier(16)

        def edit(frame: int) -> None:
            barrier.wait()
            with viewer._lock:  # seek + toggle as one transaction, as a hotkey does
                viewer.seek(frame)
                viewer.toggle_deleted()
                viewer.toggle_collision()

        threads = [threading.Thread(target=edit, args=(2 * k,)) for k in range(16)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        sidecar = parse_overrides((tmp_path / "acq0.overrides.json").read_text(), source="t")
        assert sorted(sidecar.frames) == [2 * k for k in range(16)]
        for k in range(16):
            edit_k = sidecar.frames[2 * k]
            assert edit_k.deleted
            assert edit_k.collision == 1 - int(track.collision[2 * k])
        assert sidecar == viewer.state.overrides
    finally:
        viewer.close()
    reopened = BrowseApp(open_source(tmp_path), port=0)
    try:
        assert reopened.state.overrides == sidecar
    finally:
        reopened.close()


def _playing(viewer: BrowseApp) -> bool:
    return viewer.state.playing


@pytest.mark.slow
def test_play_follows_the_recorded_times_and_stops_at_the_end(tmp_path: Path) -> None:
    write_acquisition(tmp_path, "acq0", n_frames=8, seed=1)  # ~0.7 s of flight
    viewer = BrowseApp(open_source(tmp_path), port=0)
    try:
        viewer.set_playing(True)
        assert _playing(viewer)
        deadline = time.monotonic() + 30.0
        while _playing(viewer):
            assert time.monotonic() < deadline, "playback never reached the end"
            time.sleep(0.05)
        assert viewer.state.frame_index == 7
        viewer.set_playing(True)  # at the end: rewinds and plays again
        assert _playing(viewer) and viewer.state.frame_index == 0
        viewer.step(+1)  # stepping pauses
        assert not _playing(viewer) and viewer.state.frame_index == 1
    finally:
        viewer.close()


@pytest.mark.slow
def test_filters_reopen_the_first_matching_sequence(tmp_path: Path) -> None:
    write_session(tmp_path, 3, n_frames=5)
    viewer = BrowseApp(open_source(tmp_path), port=0)
    try:
        infos = {s.acquisition_id: s.characteristics for s in viewer.state.sequences}
        assert viewer.state.current == "acq00"
        other = next(str(c.light) for c in infos.values() if c.light != infos["acq00"].light)
        viewer.set_filter(FilterField.LIGHT, other)
        expected = sorted(a for a, c in infos.items() if str(c.light) == other)
        assert viewer.state.current == expected[0]
        assert viewer.state.frame_index == 0 and viewer.state.n_frames == 5
        viewer.set_filter(FilterField.LIGHT, "any")
        assert viewer.state.current == expected[0]  # still visible: stays open
    finally:
        viewer.close()


@pytest.mark.slow
def test_a_filter_nothing_passes_leaves_nothing_to_edit(tmp_path: Path) -> None:
    write_session(tmp_path, 2, n_frames=5)
    viewer = BrowseApp(open_source(tmp_path), port=0)
    try:
        viewer.set_filter(FilterField.SCENARIO, "no-such-scenario")
        assert viewer.state.current is None and viewer.state.n_frames == 0
        viewer.toggle_collision()
        viewer.toggle_deleted()
        viewer.step(+1)
        assert not list(tmp_path.glob("*.overrides.json"))
        viewer.set_filter(FilterField.SCENARIO, "any")
        assert viewer.state.current == "acq00"
    finally:
        viewer.close()


def test_recordings_show_the_configured_rule(tmp_path: Path) -> None:
    acq = write_acquisition(tmp_path, "acq0", n_frames=20, seed=4)
    config = BuildConfig(collision=CollisionConfig(threshold_mm=3000))
    track = open_source(tmp_path, config=config).track("acq0")
    expected = [int(f.range_status == 0 and f.range_mm < 3000) for f in acq.frames]
    assert track.collision.tolist() == expected
    assert track.threshold_mm == 3000  # the range plot's line is the rule's threshold


def test_a_dataset_shows_the_threshold_it_was_built_with(tmp_path: Path) -> None:
    sessions = tmp_path / "sessions"
    write_session(sessions, 1, n_frames=20, seed=5)
    config = BuildConfig(collision=CollisionConfig(threshold_mm=1500))
    build_dataset(sessions, tmp_path / "ds", config, workers=1, show_progress=False)
    source = open_source(tmp_path / "ds")
    acq = source.sequences()[0].acquisition_id
    assert source.track(acq).threshold_mm == 1500
    assert open_source(sessions).track(acq).threshold_mm == BuildConfig().collision.threshold_mm


@pytest.mark.slow
def test_an_edit_made_on_a_built_dataset_is_applied_by_the_next_build(tmp_path: Path) -> None:
    """The whole loop: build, browse the dataset, toggle a label, rebuild, see it applied."""
    sessions = tmp_path / "sessions"
    write_session(sessions, 2, n_frames=30, seed=6)
    config = BuildConfig()
    build_dataset(sessions, tmp_path / "ds", config, workers=1, show_progress=False)
    source = open_source(tmp_path / "ds")  # the manifest leads back to the recordings
    assert isinstance(source, DatasetSource)
    acq = source.sequences()[0].acquisition_id
    assert source.overrides_path(acq) == sessions / f"{acq}.overrides.json"
    viewer = BrowseApp(source, port=0)
    try:
        track = source.track(acq)
        assert track.has_pose and len(track) == source.sequences()[0].n_frames
        frame_seq, label = int(track.frame_seq[3]), int(track.collision[3])
        viewer.seek(3)
        viewer.toggle_collision()
    finally:
        viewer.close()
    build_dataset(sessions, tmp_path / "ds2", config, workers=1, show_progress=False)
    rebuilt = pq.read_table(tmp_path / "ds2" / "data").to_pandas()
    row = rebuilt[
        (rebuilt["acquisition_id"] == acq)
        & (rebuilt["frame_seq"] == frame_seq)
        & rebuilt["augmentation"].isna()
    ]
    assert len(row) == 1
    assert int(row["collision"].iloc[0]) == 1 - label
    assert bool(row["collision_overridden"].iloc[0])


@pytest.mark.slow
def test_a_broken_sidecar_is_shown_but_never_overwritten(tmp_path: Path) -> None:
    _write_dataset(tmp_path / "ds")
    (tmp_path / "sessions").mkdir()
    sidecar = tmp_path / "sessions" / "a1.overrides.json"
    broken = '{"version": 1, "acquisition_id": "a1", "frames": {"0": {"x": 1}}}'
    sidecar.write_text(broken)
    viewer = BrowseApp(open_source(tmp_path / "ds", tmp_path / "sessions"), port=0)
    try:
        assert viewer.state.current == "a1"  # the sequence still opens
        with pytest.raises(BrowseError, match=r"edits are off.*unknown keys"):
            viewer.toggle_collision()
        assert sidecar.read_text() == broken
    finally:
        viewer.close()


def test_recordings_with_a_broken_sidecar_are_refused_like_build(tmp_path: Path) -> None:
    write_acquisition(tmp_path, "acq0", n_frames=3)
    (tmp_path / "acq0.overrides.json").write_text("{")
    with pytest.raises(BrowseError, match=r"bad overrides file.*fix or delete"):
        open_source(tmp_path)

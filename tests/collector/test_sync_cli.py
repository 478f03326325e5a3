"""`dronet-collect resync` and the sync part of `inspect`, on real MCAP files read back."""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from collector.errors import SyncError
from collector.matching import FrameEvent, StateSample
from collector.sync import SyncConfig, synchronise
from collector.sync.online import RecorderMatcher, recorder_matcher
from collector.sync.recording_io import read_matches, read_recording
from dronet_collect.cli import app
from schemas.wire import LOG_BLOCKS
from tests.collector.test_sync_sim import SimConfig, simulate
from tests.fixtures.mcap_factory import write_acquisition

runner = CliRunner()


def _topics(path: Path) -> Counter[str]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return Counter(ch.topic for _, ch, _ in reader.iter_messages())


def test_resync_writes_a_new_file_with_new_matches(tmp_path: Path) -> None:
    acq = write_acquisition(tmp_path, n_frames=50)
    before = hashlib.sha256(acq.path.read_bytes()).hexdigest()
    out = tmp_path / "out.mcap"
    result = runner.invoke(app, ["resync", str(acq.path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "50/50 frames matched" in result.output
    assert hashlib.sha256(acq.path.read_bytes()).hexdigest() == before  # source untouched
    assert _topics(out) == _topics(acq.path)  # every channel copied, /sync/match replaced
    matches, sync_meta = read_matches(out)
    assert [m.frame_seq for m in matches] == list(range(50))
    assert sync_meta["frames"] == "50"
    assert sync_meta["latency_source"] in {"estimated", "stream", "prior"}
    recording = read_recording(out)
    assert recording.frames.seq.size == 50
    with out.open("rb") as stream:
        names = [m.name for m in make_reader(stream).iter_metadata()]
    assert names.count("sync") == 1 and "acquisition" in names


def test_resync_default_output_and_bad_inputs(tmp_path: Path) -> None:
    acq = write_acquisition(tmp_path, n_frames=20)
    assert runner.invoke(app, ["resync", str(acq.path)]).exit_code == 0
    assert (tmp_path / "acq0.resync.mcap").exists()
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    result = runner.invoke(app, ["resync", str(junk), "-o", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2
    assert "junk.mcap" in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
    same = runner.invoke(app, ["resync", str(acq.path), "-o", str(acq.path)])
    assert same.exit_code == 2 and "is the input" in same.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "acq0.mcap",
        "acq0.resync.mcap",
        "junk.mcap",
    ]


def test_inspect_reports_sync_quality_and_plots(tmp_path: Path) -> None:
    acq = write_acquisition(tmp_path, n_frames=30)
    png = tmp_path / "residuals.png"
    result = runner.invoke(app, ["inspect", str(acq.path), "--plot", str(png)])
    assert result.exit_code == 0, result.output
    assert "sync: " in result.output and "|residual| p50" in result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    as_json = runner.invoke(app, ["inspect", str(acq.path), "--json"])
    assert json.loads(as_json.output)["sync"]["frames"] == 30


def test_the_recorder_adapter_equals_offline() -> None:
    rec = simulate(SimConfig(duration_s=12, loss=0.02), np.random.default_rng(11))
    config = SyncConfig(latency_ns=45_000_000)
    matcher = RecorderMatcher([t.spec for t in rec.states], config)
    events: list[tuple[int, int, int, int]] = []
    for b, table in enumerate(rec.states):
        events += [(int(h), 0, b, r) for r, h in enumerate(table.host_ns.tolist())]
    events += [(int(h), 1, 0, j) for j, h in enumerate(rec.frames.host_ns.tolist())]
    bodies: list[dict[str, object]] = []
    for _, kind, b, r in sorted(events):
        if kind == 0:
            t = rec.states[b]
            values = {k: float(v[r]) for k, v in t.values.items()}
            sample = StateSample(t.spec.name, 0, int(t.tick_raw[r]), 0, int(t.host_ns[r]), values)
            found = matcher.add_state(sample)
        else:
            f = rec.frames
            frame = FrameEvent(int(f.seq[r]), int(f.tick[r]), 0, int(f.host_ns[r]), "ok")
            found = matcher.add_frame(frame)
        bodies += [dict(m.body) for m in found]
    bodies += [dict(m.body) for m in matcher.finish()]
    # the adapter has no JPEGs here, so the frames carry no image motion: NaN shifts offline too
    frames = type(rec.frames)(
        rec.frames.seq, rec.frames.tick, rec.frames.host_ns,
        np.full(rec.frames.seq.size, np.nan), rec.frames.ok,
    )  # fmt: skip
    offline = synchronise(frames, rec.states, config)
    assert bodies == [m.to_json() for m in offline.matches]
    assert matcher.metadata()["matched"] == str(offline.summary.matched)


def test_recorder_matcher_reads_the_time_scale() -> None:
    scaled = recorder_matcher(LOG_BLOCKS, {"emulator": {"time_scale": "10"}})
    assert scaled.engine.config.time_scale == 10.0
    assert recorder_matcher(LOG_BLOCKS, {}).engine.config.time_scale == 1.0
    with pytest.raises(SyncError, match="time_scale 'fast'"):
        recorder_matcher(LOG_BLOCKS, {"emulator": {"time_scale": "fast"}})

"""Sync: throughput and accuracy against the anchor (pulp-dronet ``dataset_post_processing.py``).

    .venv/bin/python benchmarks/bench_sync.py            # everything (~3 min)
    .venv/bin/python benchmarks/bench_sync.py throughput # (a) only
    .venv/bin/python benchmarks/bench_sync.py accuracy   # (b) only: emulated acquisitions

(a) 100 k frames against 1 M state samples: our ``match_nearest`` (searchsorted, max gap) and
    interpolation, against the anchor's ``argmin |state_tick − image_tick|`` per image (O(N·M),
    timed on a subset and extrapolated), plus the whole clock model on a long synthetic flight.
(b) Emulated acquisitions (``dronet-collect emulate`` + ``record`` + ``resync``), default sync
    settings (latency *estimated*), scored against the emulator's ``--truth``: error of the
    exposure estimate and of the matched state's true time, ours beside the anchor's (and beside
    ours with the exposure fixed at 8 ms instead of reconstructed from brightness); then a run
    with frame drops, radio loss and an STM32 reboot, where no frame may be matched across a gap
    or an epoch.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from collector.sync import SyncConfig, synchronise  # noqa: E402
from collector.sync.match import (  # noqa: E402
    SyncMatch,
    interpolate_at,
    match_nearest,
)
from collector.sync.recording_io import config_for, read_matches, read_recording  # noqa: E402
from dronet_collect import flights as emulated  # noqa: E402
from schemas.wire import TICK_PERIOD_NS  # noqa: E402
from tests.collector.test_sync_sim import SimConfig, simulate  # noqa: E402

MS = 1e6


def anchor_argmin(image_ticks: np.ndarray, state_ticks: np.ndarray) -> np.ndarray:
    """The anchor's rule, as dataset_post_processing.py applies it: one argmin per image."""
    return np.asarray([int(np.argmin(np.abs(state_ticks - t))) for t in image_ticks.tolist()])


def throughput() -> None:
    rng = np.random.default_rng(0)
    n_states, n_frames = 1_000_000, 100_000
    # 1 M samples at 100 Hz (≈ 2.8 h) with 5 % loss; frames at ~10 Hz over the same span
    t_states = np.sort(np.cumsum(rng.choice([10, 10, 10, 20], n_states) * 1_000_000)).astype(
        np.int64
    )
    t_frames = np.sort(rng.uniform(0, t_states[-1], n_frames)).astype(np.int64)
    values = rng.normal(0, 30, n_states)
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        idx = match_nearest(t_frames, t_states, 30_000_000)
        yaw = interpolate_at(t_frames, t_states, values, 30_000_000)
        best = min(best, time.perf_counter() - start)
    assert idx.size == yaw.size == n_frames
    state_ticks = t_states // TICK_PERIOD_NS
    frame_ticks = t_frames // TICK_PERIOD_NS
    subset = 200
    start = time.perf_counter()
    anchor_argmin(frame_ticks[:subset], state_ticks)
    per_frame = (time.perf_counter() - start) / subset
    anchor_s = per_frame * n_frames
    print("## (a) throughput: 100 000 frames against 1 000 000 state samples")
    print()
    print("| method | time | |")
    print("|---|---:|---|")
    print(f"| ours: searchsorted + gap + interpolation | {best * 1e3:.1f} ms | best of 3 |")
    print(
        f"| anchor: argmin per image | {anchor_s:.1f} s | extrapolated from {subset} images "
        f"({per_frame * 1e3:.2f} ms each) |"
    )
    print(f"| ratio | {anchor_s / best:,.0f}× | |")
    rec = simulate(SimConfig(duration_s=600), np.random.default_rng(1))
    n = sum(t.tick_raw.size for t in rec.states)
    start = time.perf_counter()
    result = synchronise(rec.frames, rec.states, SyncConfig())
    full_s = time.perf_counter() - start
    print(
        f"| whole clock model (`synchronise`): 600 s flight, {n:,} samples, "
        f"{rec.frames.seq.size:,} frames | {full_s:.2f} s | {n / full_s:,.0f} samples/s |"
    )
    assert result.summary.frames == rec.frames.seq.size
    print()


def main(args: list[str]) -> int:
    if not args or "throughput" in args:
        throughput()
    if not args or "accuracy" in args:
        accuracy()
    return 0


def run_acquisition(
    work: Path, name: str, scenario: str, duration_s: float, time_scale: float, faults: list[str]
) -> tuple[Path, Path]:
    """emulate + record one acquisition through the real sockets; returns (mcap, truth dir)."""
    fault_args = [a for f in faults for a in ("--fault", f)]
    emulator = emulated.start_emulator(
        ["--scenario", scenario, "--duration", str(duration_s), "--time-scale", str(time_scale),
         *fault_args],
        work / f"{name}-truth", work / f"{name}.emulator.log",
    )  # fmt: skip
    try:
        recorder = emulated.start_recorder(
            emulator, work,
            ["--name", name, "--duration", str(duration_s / time_scale + 2),
             "--meta", f"emulator.time_scale={time_scale}",
             "--meta", f"emulator.scenario={scenario}"],
        )  # fmt: skip
        _out, err = recorder.communicate()
        if recorder.returncode != 0:
            raise RuntimeError(f"record failed: {err[-2000:]}")
    finally:
        emulator.stop()
    truth = emulator.truth
    return work / f"{name}.mcap", truth


@dataclass(frozen=True, slots=True)
class Scores:
    frames: int  # frames in the truth that the recording holds
    matched: int
    exposure_p50_ms: float  # |t_exposure estimate − true exposure|
    exposure_p99_ms: float
    label_p50_ms: float  # |true time of the matched state sample − true exposure|
    label_p99_ms: float
    across: int  # frames matched to a state truly beyond twice the gap (another epoch, a gap)


def _pct(x: np.ndarray) -> tuple[float, float]:
    if not x.size:
        return math.nan, math.nan
    return float(np.percentile(x, 50) / MS), float(np.percentile(x, 99) / MS)


def score(
    frame_tick: np.ndarray,
    t_exposure: np.ndarray,
    matched: np.ndarray,
    state_true_ns: np.ndarray,
    state_epoch: np.ndarray,
    truth_frames: pd.DataFrame,
    max_gap_ns: float,
) -> Scores:
    """Score per-frame estimates (aligned with ``frame_tick``) against the truth."""
    true = truth_frames.set_index("tick")
    known = np.isin(frame_tick, true.index.to_numpy())
    exposure = np.full(frame_tick.size, np.nan)
    exposure[known] = true.loc[frame_tick[known], "exposure_ns"].to_numpy()
    first_epoch = (state_epoch == 0) | np.isnan(state_epoch)
    ok = known & matched
    # device times count from tick 0 of the frame's STM32 epoch: the truth's, of the first one
    exp_err = np.abs(t_exposure - exposure)[ok & first_epoch]
    label_err = np.abs(state_true_ns - exposure)[ok]
    across = int(np.sum(ok & (np.abs(state_true_ns - exposure) > max_gap_ns * 2)))
    return Scores(int(known.sum()), int(ok.sum()), *_pct(exp_err), *_pct(label_err), across)


def evaluate(mcap: Path, truth: Path, config: SyncConfig) -> tuple[Scores, Scores, Scores, str]:
    """(ours offline = resync, ours online = the recorder's, the anchor) and our latency line."""
    frames_truth = pd.read_parquet(truth / "frames.parquet")
    samples = pd.read_parquet(truth / "samples.parquet")
    has_range = samples.groupby("block")["range.front"].apply(lambda c: c.notna().mean())
    range_block = samples[samples["block"] == has_range.idxmax()]  # the block logging range
    recording = read_recording(mcap)
    result = synchronise(recording.frames, recording.states, config_for(recording, config))
    online, online_meta = read_matches(mcap)
    tick = recording.frames.tick
    # true time of a matched state: the range-block sample with that tick nearest our estimate
    by_tick = range_block.groupby(["epoch", "tick"])["true_ns"].apply(np.asarray).to_dict()
    exposure_of = frames_truth.drop_duplicates("tick").set_index("tick")["exposure_ns"]

    def ours(matches: list[SyncMatch] | tuple[SyncMatch, ...]) -> Scores:
        by_seq = {m.frame_seq: m for m in matches}
        rows = [by_seq.get(int(s)) for s in recording.frames.seq]
        t_exp = np.asarray([math.nan if m is None else m.t_exposure_ns for m in rows])
        hit = np.asarray([m is not None and m.matched for m in rows])
        true_state = np.full(tick.size, np.nan)
        epoch = np.full(tick.size, np.nan)
        for i, m in enumerate(rows):
            if m is None or not m.matched or m.state_tick is None or m.t_state_ns is None:
                continue
            if m.state_epoch is not None:  # device times count from that epoch's tick 0
                cands = by_tick.get((m.state_epoch, m.state_tick))
                if cands is not None and int(tick[i]) in exposure_of.index:
                    # the sample of that tick nearest the truth's exposure (1-2 per tick)
                    true_exposure = float(exposure_of.loc[int(tick[i])])
                    true_state[i] = cands[int(np.argmin(np.abs(cands - true_exposure)))]
                    epoch[i] = m.state_epoch
                continue
            for e in sorted({int(k[0]) for k in by_tick}):  # type: ignore[index]
                cands = by_tick.get((e, m.state_tick))
                if cands is not None:
                    j = int(np.argmin(np.abs(cands - m.t_state_ns)))
                    if not np.isfinite(true_state[i]) or abs(cands[j] - m.t_state_ns) < abs(
                        true_state[i] - m.t_state_ns
                    ):
                        true_state[i], epoch[i] = cands[j], e
        return score(tick, t_exp, hit, true_state, epoch, frames_truth, config.max_gap_ns)

    # the anchor: argmin |state_tick − image_tick| over the range block as recorded (its ticks
    # are the wire's, unwrapped by the recorder); exposure = tick · 15 ms, no gap, no epochs
    rec_range = recording.states[0]
    st_tick = np.asarray(rec_range.tick_raw, dtype=np.int64)
    idx = np.searchsorted(np.sort(st_tick), tick)  # speed only: equals argmin on sorted ticks
    order = np.argsort(st_tick, kind="stable")
    sorted_ticks = st_tick[order]
    lo = np.clip(idx - 1, 0, sorted_ticks.size - 1)
    hi = np.clip(idx, 0, sorted_ticks.size - 1)
    pick = np.where(np.abs(sorted_ticks[hi] - tick) < np.abs(sorted_ticks[lo] - tick), hi, lo)
    picked = sorted_ticks[pick]
    true_state = np.full(tick.size, np.nan)
    truth_first = range_block[range_block["epoch"] == 0].groupby("tick")["true_ns"].min()
    truth_any = range_block.groupby("tick")["true_ns"].min()
    for i, t in enumerate(picked.tolist()):
        if t in truth_first.index:
            true_state[i] = truth_first[t]
        elif t in truth_any.index:
            true_state[i] = truth_any[t]
    epochs = np.where(np.isin(picked, truth_first.index.to_numpy()), 0.0, 1.0)
    anchor = score(
        tick, tick * float(TICK_PERIOD_NS), np.ones(tick.size, dtype=np.bool_), true_state,
        epochs, frames_truth, config.max_gap_ns,
    )  # fmt: skip
    # Is the emulator keeping real time? Host ns per simulated ns from the recorded samples
    # joined to the truth by tick; a loaded machine slows the simulation and stretches every
    # host-derived device time by that ratio (not a sync error: host time is then not sim time).
    first_true = range_block[range_block["epoch"] == 0].groupby("tick")["true_ns"].min()
    rec_ticks = np.asarray(rec_range.tick_raw, dtype=np.int64)
    drops = np.flatnonzero(np.diff(rec_ticks) < -100)  # the first STM32 reboot, if any
    before = np.arange(rec_ticks.size) <= (drops[0] if drops.size else rec_ticks.size)
    joined = np.isin(rec_ticks, first_true.index.to_numpy()) & before
    realtime = math.nan
    if joined.sum() > 10:
        sim = first_true.reindex(rec_ticks[joined]).to_numpy().astype(np.float64)
        host = rec_range.host_ns[joined].astype(np.float64)
        realtime = float(np.polyfit(sim - sim[0], host - host[0], 1)[0])
    lat = result.summary.latency
    online_lat = online_meta.get("latency_ns", "?")
    line = (
        f"latency {lat.latency_ns / MS:.1f} ms ({lat.source.value}, R² {lat.r2:.3f}, "
        f"{lat.pairs} pairs; online {float(online_lat) / MS:.1f} ms "
        f"{online_meta.get('latency_source', '?')}), drift {result.summary.drift_ppm:+.0f} ppm, "
        f"host jitter {result.summary.sample_jitter_ns / MS:.2f} ms, emulator pace "
        f"{(realtime - 1) * 1e6:+.0f} ppm host vs simulated time"
        + (" (NOT real time: the box was overloaded)" if abs(realtime - 1) > 5e-4 else "")
    )
    return ours(result.matches), ours(online), anchor, line


def _row(name: str, s: Scores) -> str:
    return (
        f"| {name} | {s.matched}/{s.frames} | {s.exposure_p50_ms:.2f} | {s.exposure_p99_ms:.2f} | "
        f"{s.label_p50_ms:.2f} | {s.label_p99_ms:.2f} | {s.across} |"
    )


def accuracy() -> None:
    config = SyncConfig()
    runs = [
        ("u-turn", "u-turn", 60.0, 1.0, []),
        ("office-turns", "office-turns", 60.0, 1.0, []),
        ("faults", "u-turn", 60.0, 1.0,
         ["camera_drop=0.1", "radio_loss=0.05", "stm32_reboot_s=35"]),
    ]  # fmt: skip
    print("## (b) accuracy on emulated acquisitions (emulate + record, then resync), vs --truth")
    print()
    print("| run / method | matched | exposure p50 ms | p99 ms | label p50 ms | p99 ms | "
          "across gap/epoch |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|")
    notes = []
    calibrated_ns: int | None = None
    keep = os.environ.get("BENCH_SYNC_KEEP")  # a directory to keep the recordings in
    # BENCH_SYNC_REUSE=1 with BENCH_SYNC_KEEP: score the recordings kept there by an earlier run
    # again (resync of the same bytes: compares two versions of the sync code, not two flights)
    reuse = bool(keep and os.environ.get("BENCH_SYNC_REUSE"))
    with tempfile.TemporaryDirectory() as tmp:
        if keep:
            tmp = keep
            Path(tmp).mkdir(parents=True, exist_ok=True)
        for name, scenario, duration, scale, faults in runs:
            mcap, truth = Path(tmp) / f"{name}.mcap", Path(tmp) / f"{name}-truth"
            if not (reuse and mcap.exists() and truth.is_dir()):
                mcap, truth = run_acquisition(Path(tmp), name, scenario, duration, scale, faults)
            offline, online, anchor, line = evaluate(mcap, truth, config)
            print(_row(f"{name}: ours (resync, default)", offline))
            print(_row(f"{name}: ours (online, as recorded)", online))
            fixed_exposure = SyncConfig(exposure_ns=8_000_000)  # a fixed 8 ms exposure, same run
            print(
                _row(
                    f"{name}: ours (resync, exposure fixed 8 ms)",
                    evaluate(mcap, truth, fixed_exposure)[0],
                )
            )
            if calibrated_ns is not None:
                fixed = SyncConfig(latency_ns=calibrated_ns)
                print(
                    _row(
                        f"{name}: ours (resync, calibrated latency)",
                        evaluate(mcap, truth, fixed)[0],
                    )
                )
            print(_row(f"{name}: anchor argmin", anchor))
            if calibrated_ns is None:  # "calibrate the drone" on the first flight only
                frames = pd.read_parquet(truth / "frames.parquet")
                calibrated_ns = int((frames["latch_ns"] - frames["exposure_ns"]).median())
                notes.append(
                    f"- calibrated latency (median latch − exposure of the first flight, "
                    f"applied to the later ones): {calibrated_ns / MS:.1f} ms"
                )
            notes.append(f"- {name} ({scenario}, {duration:g} s, time scale {scale:g}"
                         f"{', ' + ' '.join(faults) if faults else ''}): {line}")  # fmt: skip
    print()
    print(
        "exposure = |estimated exposure − true exposure| (the anchor's estimate is tick·15 ms); "
        "label = |true time of the matched state sample − true exposure|; across = matched "
        "frames whose state is from another STM32 epoch or further than 2×max gap in truth."
    )
    print()
    print("\n".join(notes))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

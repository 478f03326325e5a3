"""collector.sync and its parts: literal cases, property tests against naive oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from collector.errors import SyncError
from collector.sync import SyncConfig, SyncEngine, synchronise
from collector.sync.clock import (
    EpochRule,
    assign_epochs,
    fit_clock_line,
    placement_stats,
    refine_schedule,
    truncated_normal_mean,
    wrap_ticks,
)
from collector.sync.image_motion import column_profile, profile_shift_px
from collector.sync.latency import LatencySource, estimate_latency
from collector.sync.match import SyncMatch, interpolate_at, match_nearest
from collector.sync.model import POSE_VARS
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS, LogBlockSpec
from tests.collector.test_sync_sim import SimConfig, simulate

MS = 1_000_000
TICK = 15 * MS
HOST0 = 1_700_000_000_000_000_000


def _hosts(ticks: list[int]) -> np.ndarray:
    return HOST0 + np.asarray(ticks, dtype=np.int64) * TICK


# ------------------------------------------------------------------------ unwrap and epochs
def test_a_24_bit_wrap_continues_the_epoch() -> None:
    raw = np.array([2**24 - 3, 2**24 - 1, 1, 4])
    hosts = _hosts([2**24 - 3, 2**24 - 1, 2**24 + 1, 2**24 + 4])
    got = assign_epochs(raw, hosts, EpochRule())
    assert got.tick.tolist() == [2**24 - 3, 2**24 - 1, 2**24 + 1, 2**24 + 4]
    assert got.epoch.tolist() == [0, 0, 0, 0]


def test_a_reboot_starts_an_epoch_and_presync_zeros_are_dropped() -> None:
    # ticks 500, 501; the STM32 reboots: 0 (before its sync pulse), then 12 and 13
    raw = np.array([500, 501, 0, 0, 12, 13])
    hosts = _hosts([500, 501, 600, 700, 800, 801])
    got = assign_epochs(raw, hosts, EpochRule())
    assert got.accepted.tolist() == [True, True, False, False, True, True]
    assert got.epoch[got.accepted].tolist() == [0, 0, 1, 1]
    assert got.tick[got.accepted].tolist() == [500, 501, 12, 13]


def test_a_late_packet_is_reordering_not_a_reboot() -> None:
    raw = np.array([500, 503, 498, 504])
    got = assign_epochs(raw, _hosts([500, 503, 503, 504]), EpochRule())
    assert got.epoch.tolist() == [0, 0, 0, 0]
    assert got.tick.tolist() == [500, 503, 498, 504]


def test_a_reboot_near_the_wrap_is_not_taken_for_a_wrap() -> None:
    # 100 ticks before the wrap the STM32 reboots; 4 s later it counts from 1 again. A modular
    # unwrap alone would call 1 a wrap (+101 ticks); the host clock says 267 ticks passed.
    raw = np.array([2**24 - 100, 1])
    got = assign_epochs(raw, _hosts([0, 267]), EpochRule())
    assert got.epoch.tolist() == [0, 1]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=st.integers(1, 2**26),
    steps=st.lists(st.integers(1, 300), min_size=1, max_size=80),
)
def test_unwrap_of_wrap_is_identity(start: int, steps: list[int]) -> None:
    ticks = start + np.concatenate([[0], np.cumsum(steps)]).astype(np.int64)
    raw = wrap_ticks(ticks)
    got = assign_epochs(raw, HOST0 + ticks * TICK, EpochRule())
    # raw 0 is what the STM32 logs before its sync pulse: dropped, even right after a wrap
    assert got.accepted.tolist() == (raw != 0).tolist()
    ok = got.accepted
    if ok.any():
        # the first message fixes the epoch's wrap count; differences are exact after that
        first = int(np.flatnonzero(ok)[0])
        assert (got.tick[ok] - got.tick[first]).tolist() == (ticks[ok] - ticks[first]).tolist()
        assert set(got.epoch[ok].tolist()) == {0}
        assert got.tick[first] == ticks[first] % LOG_TICK_MODULUS


# ---------------------------------------------------------------------- clock fit, placement
def test_the_line_fit_ignores_a_stalled_packet() -> None:
    tick = np.arange(100, dtype=np.int64)
    host = 1_000 + tick * TICK
    host[50] += 900 * MS  # one packet stalled for 0.9 s
    line = fit_clock_line(tick, host, nominal_slope_ns=TICK)
    assert line.slope_ns == pytest.approx(TICK, rel=1e-9)
    assert line.intercept_ns == pytest.approx(1_000, abs=1)


def test_truncated_normal_mean_limits() -> None:
    lo, hi = np.array([0.0]), np.array([15.0 * MS])
    assert truncated_normal_mean(lo, hi, np.array([4.0 * MS]), 1.0)[0] == pytest.approx(4 * MS)
    assert truncated_normal_mean(lo, hi, np.array([40.0 * MS]), 1.0)[0] == 15 * MS
    assert truncated_normal_mean(lo, hi, np.array([4.0 * MS]), math.inf)[0] == 7.5 * MS
    mid = truncated_normal_mean(lo, hi, np.array([-2.0 * MS]), 3.0 * MS)[0]
    assert 0 < mid < 4 * MS


def test_placement_stats_finds_the_delay_offset_and_jitter() -> None:
    rng = np.random.default_rng(0)
    u = rng.uniform(0, TICK, 5000) + 2 * MS + rng.normal(0, 1 * MS, 5000)
    stats = placement_stats(u, TICK)
    assert stats.jitter_ns == pytest.approx(1 * MS, rel=0.25)
    assert stats.offset_ns == pytest.approx(2 * MS, abs=1 * MS)


def test_samples_snap_onto_their_10ms_schedule() -> None:
    true = 3.3 * MS + 10 * MS * np.arange(30)
    tick = np.floor(true / TICK)
    rng = np.random.default_rng(1)
    coarse = np.clip(true + rng.normal(0, 0.5 * MS, 30), tick * TICK, (tick + 1) * TICK)
    times, snapped = refine_schedule(coarse, tick * TICK, (tick + 1) * TICK, 10 * MS, 0.5 * MS)
    assert snapped.all()
    assert np.abs(times - true).max() < 0.3 * MS


# ------------------------------------------------------------------------------ matching
def test_match_nearest_literal() -> None:
    states = np.array([0, 10, 20, 20, 40])
    got = match_nearest(np.array([4, 5, 6, 21, 33, 100, -7]), states, 8)
    assert got.tolist() == [0, 0, 1, 2, 4, -1, 0]


def _naive(query: np.ndarray, states: np.ndarray, gap: int) -> list[int]:
    """The anchor's rule (argmin |Δ|, first on ties) plus the gap: O(N·M), obviously right."""
    out = []
    for q in query.tolist():
        d = np.abs(states - q)
        i = int(np.argmin(d))
        out.append(i if d[i] <= gap else -1)
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    states=st.lists(st.integers(-1000, 1000), min_size=1, max_size=60),
    query=st.lists(st.integers(-1200, 1200), min_size=1, max_size=60),
    gap=st.integers(0, 300),
)
def test_match_nearest_equals_the_naive_oracle(
    states: list[int], query: list[int], gap: int
) -> None:
    s = np.sort(np.asarray(states, dtype=np.int64))
    q = np.asarray(query, dtype=np.int64)
    assert match_nearest(q, s, gap).tolist() == _naive(q, s, gap)


def test_interpolation_continuous_and_angles() -> None:
    t = np.array([0, 10, 20, 100])
    v = np.array([0.0, 1.0, 3.0, 5.0])
    got = interpolate_at(np.array([5, 15, 20, 60, 101, -3]), t, v, 10)
    assert got[:3].tolist() == [0.5, 2.0, 3.0]
    assert math.isnan(got[3])  # both neighbours beyond the gap
    assert got[4] == 5.0 and got[5] == 0.0  # one neighbour within the gap: its value
    yaw = interpolate_at(
        np.array([5]), np.array([0, 10]), np.array([179.0, -179.0]), 10, angle_deg=True
    )
    assert abs(abs(yaw[0]) - 180.0) < 1e-9  # through ±180°, not through 0


def test_sync_match_json_round_trip() -> None:
    m = SyncMatch(3, 120, 0, True, 1_800_000_000, HOST0, 1_805_000_000, 5_000_000, 121, 1500, 0)
    assert SyncMatch.from_json(m.to_json()) == m
    body = m.to_json()
    assert "yaw_deg" not in body  # unknown: absent (Foxglove takes one type per field)
    assert body["host_receive_time"] == {"sec": HOST0 // 10**9, "nsec": HOST0 % 10**9}
    assert "host_receive_ns" not in body
    legacy = {**dict.fromkeys(SyncMatch.__slots__), **body, "host_receive_ns": HOST0}
    del legacy["host_receive_time"]  # recordings made before: nulls, integer ns
    assert SyncMatch.from_json(legacy) == m


# ----------------------------------------------------------------- image motion and latency
def test_profile_shift_sign_and_size() -> None:
    rng = np.random.default_rng(2)
    wide = (rng.random((244, 400)) * 255).astype(np.uint8)
    prev = wide[:, 40:364]
    curr = wide[:, 33:357]  # the scene moved 7 px to the right
    assert profile_shift_px(column_profile(prev), column_profile(curr)) == pytest.approx(7, abs=0.3)


def test_latency_is_found_from_shifts_and_yaw() -> None:
    t = np.arange(0, 30e9, 10e6)
    yaw = 30 * np.sin(t / 1.3e9)
    exposure = np.arange(1e9, 29e9, 100e6)
    shift = -3.7 * np.diff(30 * np.sin(exposure / 1.3e9), prepend=np.nan)
    latch = exposure + 52e6
    got = estimate_latency(
        latch[:-1][1:], latch[1:][1:], shift[1:][1:], t, yaw,
        max_latency_ns=200 * MS, step_ns=MS, prior_ns=40 * MS, min_pairs=20, min_r2=0.3,
    )  # fmt: skip
    assert got.source == LatencySource.ESTIMATED
    assert got.latency_ns == pytest.approx(52 * MS, abs=0.5 * MS)
    assert got.gain_px_per_deg == pytest.approx(-3.7, rel=0.01)


def test_latency_falls_back_to_the_prior_without_turns() -> None:
    t = np.arange(0, 10e9, 10e6)
    got = estimate_latency(
        np.arange(10.0), np.arange(10.0) + 1, np.zeros(10), t, np.zeros(t.size),
        max_latency_ns=200 * MS, step_ns=MS, prior_ns=40 * MS, min_pairs=20, min_r2=0.3,
    )  # fmt: skip
    assert got.source == LatencySource.PRIOR and got.latency_ns == 40 * MS


# ------------------------------------------------------------------------ the whole engine
def test_engine_needs_the_range_block() -> None:
    with pytest.raises(SyncError, match=r"range\.front"):
        SyncEngine([LogBlockSpec("attitude", 50, ("stabilizer.roll",))], SyncConfig())


def test_synthetic_recording_beats_the_quantum() -> None:
    rec = simulate(SimConfig(duration_s=40), np.random.default_rng(5))
    res = synchronise(rec.frames, rec.states, SyncConfig())
    assert res.summary.latency.source == LatencySource.ESTIMATED
    assert res.summary.latency.latency_ns == pytest.approx(rec.latency_ns, abs=2 * MS)
    t_e = np.array([m.t_exposure_ns for m in res.matches], dtype=np.float64)
    err = np.abs(t_e - rec.frame_exposure_ns)
    assert all(m.matched for m in res.matches)
    assert np.median(err) < 3 * MS  # a nearest-tick match has a 15 ms quantum + the latency
    assert res.summary.drift_ppm == pytest.approx(80 + 40_000 / TICK * 1e6, abs=100)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    loss=st.sampled_from([0.0, 0.05, 0.3]),
    reboot=st.sampled_from([None, 7.0]),
    drop=st.sampled_from([0.0, 0.2]),
)
def test_matches_are_monotonic_within_the_gap_and_equal_the_oracle(
    seed: int, loss: float, reboot: float | None, drop: float
) -> None:
    cfg = SimConfig(duration_s=20, loss=loss, reboot_at_s=reboot, frame_drop=drop)
    rec = simulate(cfg, np.random.default_rng(seed))
    sync_cfg = SyncConfig(latency_ns=45 * MS)
    res = synchronise(rec.frames, rec.states, sync_cfg)
    epochs, t_state, _ = res.engine.refined_series("range")
    matched = [m for m in res.matches if m.matched]
    for m in matched:
        assert m.residual_ns is not None and abs(m.residual_ns) <= sync_cfg.max_gap_ns
    by_time = sorted(matched, key=lambda m: (m.state_epoch or 0, m.t_exposure_ns))
    states = [(m.state_epoch or 0, m.t_state_ns or 0) for m in by_time]
    assert states == sorted(states)
    # the oracle: every matched frame's state is the argmin over its epoch's placed samples
    for m in res.matches:
        if m.t_state_ns is None:
            continue
        pool = np.sort(t_state[epochs == m.state_epoch])
        (want,) = _naive(np.array([m.t_exposure_ns]), pool, sync_cfg.max_gap_ns)
        assert want >= 0 and pool[want] == m.t_state_ns
    # and on the truth: the matched sample's tick is the STM32's tick at the true exposure, give
    # or take the sample spacing; on average exactly (a counter offset one tick off: by one)
    range_ticks, range_true = rec.states[0].tick_raw, rec.sample_true_ns[0]
    steps: dict[int, list[int]] = {}
    for m, exposure in zip(res.matches, rec.frame_exposure_ns, strict=True):
        if not m.matched or m.state_tick is None or m.state_epoch is None:
            continue
        rebooted = range_true >= (reboot or math.inf) * 1e9
        pool = rebooted if m.state_epoch == 1 else ~rebooted
        nearest = np.flatnonzero(pool)[np.argmin(np.abs(range_true[pool] - exposure))]
        steps.setdefault(m.state_epoch, []).append(m.state_tick - int(range_ticks[nearest]))
    for epoch, d in steps.items():
        # per frame within the gap (2 ticks) and a lost sample's spacing; on average exact
        assert max(map(abs, d)) <= 4 and abs(float(np.mean(d))) < 0.3, (epoch, d)
    if reboot is not None:  # after the STM32 reboot (its sync pulse 3.6 s later) frames match
        after = rec.frame_exposure_ns > (reboot + 3.6 + 0.5) * 1e9
        got = [m.matched for m, late in zip(res.matches, after, strict=True) if late]
        assert sum(got) >= 0.8 * len(got), (sum(got), len(got), res.summary.offsets)


def test_a_radio_gap_leaves_frames_unmatched_not_silently_matched() -> None:
    rec = simulate(SimConfig(duration_s=20), np.random.default_rng(8))
    hole = (8e9, 9.5e9)
    states = []
    for table, true_ns in zip(rec.states, rec.sample_true_ns, strict=True):
        keep = (true_ns < hole[0]) | (true_ns > hole[1])
        states.append(
            type(table)(
                table.spec,
                table.tick_raw[keep],
                table.host_ns[keep],
                {k: v[keep] for k, v in table.values.items()},
            )
        )
    res = synchronise(rec.frames, states, SyncConfig(latency_ns=45 * MS))
    inside = (rec.frame_exposure_ns > hole[0] + 40 * MS) & (
        rec.frame_exposure_ns < hole[1] - 40 * MS
    )
    assert inside.sum() >= 10
    assert not any(m.matched for m, i in zip(res.matches, inside, strict=True) if i)
    outside = (rec.frame_exposure_ns < hole[0] - 40 * MS) | (
        rec.frame_exposure_ns > hole[1] + 40 * MS
    )
    assert all(m.matched for m, o in zip(res.matches, outside, strict=True) if o)


def test_a_match_is_whole_or_absent_when_only_the_state_block_has_a_hole() -> None:
    """The range block within the gap but no state-block sample near: unmatched, with the
    variable that has no value named, never a match without a pose."""
    rec = simulate(SimConfig(duration_s=20), np.random.default_rng(8))
    hole = (8e9, 9.5e9)
    states = []
    for table, true_ns in zip(rec.states, rec.sample_true_ns, strict=True):
        keep = (true_ns < hole[0]) | (true_ns > hole[1])
        if POSE_VARS[0] not in table.spec.variables:
            keep[:] = True
        states.append(
            type(table)(
                table.spec,
                table.tick_raw[keep],
                table.host_ns[keep],
                {k: v[keep] for k, v in table.values.items()},
            )
        )
    assert any(POSE_VARS[0] not in t.spec.variables for t in states)  # range kept its samples
    res = synchronise(rec.frames, states, SyncConfig(latency_ns=45 * MS))
    inside = (rec.frame_exposure_ns > hole[0] + 40 * MS) & (
        rec.frame_exposure_ns < hole[1] - 40 * MS
    )
    assert inside.sum() >= 10
    for m, i in zip(res.matches, inside, strict=True):
        if i:
            assert not m.matched and m.reason == f"no {POSE_VARS[0]} within 30 ms", m
    for m in res.matches:  # whole: every field the recorded blocks carry
        if m.matched:
            assert None not in (m.range_mm, m.x_m, m.y_m, m.z_m, m.yaw_deg), m
            assert None not in (m.yaw_rate_cmd_dps, m.controller_yaw_rate_dps), m


def test_default_blocks_are_the_recorders() -> None:
    assert {b.name for b in LOG_BLOCKS} >= {"range", "state"}

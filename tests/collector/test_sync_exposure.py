"""collector.sync.exposure and the guards of collector.sync.clock against bursty arrivals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from collector.sync.clock import (
    ClockLine,
    EpochRule,
    assign_epochs,
    envelope_line,
    fit_clock_line,
    fit_plausible_line,
)
from collector.sync.epoch import ReadCheck
from collector.sync.exposure import (
    AeModel,
    ExposureTracker,
    anchor_offset,
    exposure_ns,
    linear_mean,
)

MS = 1_000_000
TICK = 15 * MS
HOST0 = 1_700_000_000_000_000_000


def _ae_loop(radiance: np.ndarray, model: AeModel) -> tuple[np.ndarray, np.ndarray]:
    """The camera's AE as the GAP8 runs it: (exposure per frame, mean linear per frame)."""
    log_gain = 0.0
    exposures, means = [], []
    for r in radiance.tolist():
        exposure = min(max(math.exp(log_gain) * 8 * MS, model.min_ns), model.max_ns)
        mean = min(r * exposure / (8 * MS), 1.0)
        exposures.append(exposure)
        means.append(mean)
        log_gain += model.rate * (math.log(model.target) - math.log(max(mean, 1e-3)))
        log_gain = min(max(log_gain, math.log(1 / 16)), math.log(7.5))
    return np.asarray(exposures), np.asarray(means)


def test_the_tracker_follows_the_ae_into_a_dark_stretch() -> None:
    model = AeModel()
    # 20 s in normal light (8 ms), 3 s at a third of the light (exposure climbs to 24 ms), back
    radiance = np.concatenate([np.full(200, 0.40), np.full(30, 0.40 / 3), np.full(200, 0.40)])
    true, means = _ae_loop(radiance, model)
    tracker = ExposureTracker(model)
    h = np.asarray([tracker.push(7 * (k + 1), m) for k, m in enumerate(means.tolist())])
    offset = anchor_offset(h, model)
    got = np.asarray([exposure_ns(x, offset, model) for x in h.tolist()])
    assert np.abs(got - true).max() < 3 * MS  # the leak (forgetting JPEG errors) costs a little
    assert got[225] > 20 * MS  # a fixed 8 ms would be 8 ms short on the half exposure here


def test_missing_frames_repeat_the_last_step_and_unknown_means_change_nothing() -> None:
    model = AeModel(leak_frames=math.inf)
    tracker = ExposureTracker(model)
    for k in range(6):  # a frame every 7 ticks, each at the target: no step
        assert tracker.push(7 * (k + 1), model.target) == 0.0
    tracker.push(49, model.target / math.e)  # this frame asks for +rate
    assert tracker.push(63, math.nan) == pytest.approx(2 * model.rate)  # tick 56 was dropped
    assert tracker.push(70, math.nan) == pytest.approx(3 * model.rate)  # unknown: same step
    assert exposure_ns(math.nan, 0.0, model) == model.typical_ns
    assert exposure_ns(100.0, 0.0, model) == model.max_ns


def test_linear_mean_inverts_the_sensor_response() -> None:
    gray = np.full((4, 4), round(255 * 0.25 ** (1 / 1.8)), dtype=np.uint8)
    assert linear_mean(gray) == pytest.approx(0.25, rel=0.02)
    assert math.isnan(linear_mean(np.zeros((0, 0), dtype=np.uint8)))


def test_a_burst_of_late_arrivals_cannot_give_an_implausible_tick_rate() -> None:
    # 128 ticks; after tick 20 the host stalled and read everything up to tick 127 at once
    tick = np.arange(128, dtype=np.int64)
    host = tick * TICK
    host[20:] = 127 * TICK + 20 * (tick[20:] - 20)  # 20 ns apart: a slope of ~0
    line = fit_plausible_line(tick, host, nominal_slope_ns=TICK, max_drift_ppm=10_000)
    assert abs(line.slope_ns / TICK - 1) < 0.01


def test_the_lower_envelope_gives_the_rate_under_one_sided_delays() -> None:
    rng = np.random.default_rng(0)
    tick = np.arange(256, dtype=np.int64)
    slope = TICK * (1 + 2_700e-6)
    delay = rng.exponential(40 * MS, tick.size) * (rng.random(tick.size) < 0.6)
    host = np.rint(tick * slope + delay).astype(np.int64)
    line = fit_plausible_line(tick, host, nominal_slope_ns=TICK, max_drift_ppm=10_000)
    assert abs(line.slope_ns / slope - 1) * 1e6 < 2_000


def test_a_stall_is_late_arrivals_not_new_epochs() -> None:
    # 100 ticks at 15 ms; arrivals of ticks 40..79 held back for 0.6 s, read in one burst
    tick = np.arange(1, 101, dtype=np.int64)
    host = HOST0 + tick * TICK
    stalled = (tick >= 40) & (tick < 80)
    host[stalled] = HOST0 + 80 * TICK + (tick[stalled] - 40) * 20_000
    got = assign_epochs(tick, host, EpochRule())
    assert got.epoch.tolist() == [0] * tick.size
    assert got.accepted.all()


def test_a_frame_read_at_once_or_with_a_late_last_chunk_is_flagged() -> None:
    check = ReadCheck()
    rng = np.random.default_rng(0)
    for size in rng.uniform(3_000, 7_000, 40).tolist():  # span ≈ 3.3 µs per byte ± 0.5 ms
        assert not check.late(size, 3_300.0 * size + rng.normal(0, 500_000))
    assert check.late(5_000, 0.0)  # all chunks read in one recv: the host was away
    assert check.late(5_000, 3_300.0 * 5_000 + 30 * MS)  # the last chunk read 30 ms late
    assert not check.late(5_000, 3_300.0 * 5_000 + 1 * MS)
    assert not check.late(math.nan, 0.0)  # no size, no opinion


def test_the_envelope_line_ignores_a_window_wide_delay() -> None:
    # a window of arrivals each late by 0..15 ms (the tick quantum) plus, on a loaded host,
    # 10 ms more for two thirds of them: the LS line moves ~7 ms, the envelope barely
    rng = np.random.default_rng(2)
    tick = np.repeat(np.arange(320, dtype=np.int64), 2)
    quantum = rng.uniform(0, TICK, tick.size)
    calm = np.rint(tick * TICK + quantum).astype(np.int64)
    loaded = calm + np.where(rng.random(tick.size) < 2 / 3, 10 * MS, 0)
    calm_ls = fit_clock_line(tick, calm, nominal_slope_ns=TICK)
    calm_env = envelope_line(tick, calm, calm_ls)
    ls = fit_clock_line(tick, loaded, nominal_slope_ns=TICK)
    env = envelope_line(tick, loaded, ls)

    def at_centre(line: ClockLine) -> float:
        return line.intercept_ns + line.slope_ns * 160

    ls_moved = abs(at_centre(ls) - at_centre(calm_ls))
    env_moved = abs(at_centre(env) - at_centre(calm_env))
    assert ls_moved > 5 * MS
    assert env_moved < ls_moved / 2


@given(
    delays_ms=st.lists(st.integers(0, 1400), min_size=2, max_size=150),
    start=st.integers(1, 2**24 - 1),
)
def test_delays_up_to_the_limit_never_start_an_epoch(delays_ms: list[int], start: int) -> None:
    # consecutive ticks (wrapping at 2^24), each arrival delayed 0..1.4 s, read in host order
    n = len(delays_ms)
    tick = start + np.arange(n, dtype=np.int64)
    host = HOST0 + tick * TICK + np.asarray(delays_ms, dtype=np.int64) * MS
    order = np.argsort(host, kind="stable")
    raw = tick[order] % 2**24
    got = assign_epochs(raw, host[order], EpochRule())
    ok = got.accepted
    assert ok.tolist() == (raw != 0).tolist()  # only the pre-sync value 0 is dropped
    assert set(got.epoch[ok].tolist()) <= {0}
    first = int(np.flatnonzero(ok)[0]) if ok.any() else 0
    if ok.any():
        assert (got.tick[ok] - got.tick[first]).tolist() == (
            tick[order][ok] - tick[order][first]
        ).tolist()

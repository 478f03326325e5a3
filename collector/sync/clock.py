"""Pure. The GPIO-tick clock model: the one 24-bit unwrap and epoch rule, tick→device-ns fit,
sub-tick placement from host times; device time is int ns since tick 0 of an epoch."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.wire import LOG_TICK_MODULUS, TICK_PERIOD_NS

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]

_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution -> its sigma
_SIGMA_FLOOR_NS = 50_000.0  # 50 µs: below this the host clock is better than we can check


def wrap_ticks(ticks: I64, modulus: int = LOG_TICK_MODULUS) -> I64:
    """What the STM32 puts in a log packet: the low 24 bits. ``wrap_ticks([2**24 + 5]) == [5]``."""
    return np.asarray(ticks, dtype=np.int64) % modulus


@dataclass(frozen=True, slots=True)
class EpochRule:
    """When a tick stream starts a new epoch; every field in ticks (1 tick ≈ 15 ms)."""

    reorder_ticks: int = 32  # a tick this far behind the newest one is reordering, not a reboot
    nominal_tick_ns: int = TICK_PERIOD_NS
    time_scale: float = 1.0  # device ns per host ns (the emulator's --time-scale K)
    drift_tolerance: float = 0.01  # how fast (per tick) the fastest arrivals may fall behind
    max_delay_ticks: int = 100  # a message this late (1.5 s: a stalled host) or early: new epoch
    modulus: int | None = LOG_TICK_MODULUS  # 2**24 for log packets, None for the u64 trailer


@dataclass(frozen=True, slots=True)
class EpochAssignment:
    """Per message (in the order given): unwrapped tick, epoch index, accepted flag."""

    tick: I64  # unwrapped; meaningful only where accepted
    epoch: I64
    accepted: NDArray[np.bool_]  # False: pre-sync tick 0, or too late (behind reorder_ticks)


def assign_epochs(raw_ticks: I64, host_ns: I64, rule: EpochRule) -> EpochAssignment:
    """Unwrap ticks and split them into epochs, causally, in arrival order.

    Host arrivals are only ever delayed, so the reference is the *lower envelope* of
    ``host − tick·period`` (the fastest arrivals so far, allowed to rise by ``drift_tolerance``
    per tick for a slow clock), not the last message: a host that stalls and then reads a
    backlog in one burst delays those messages but does not break the epoch. A message continues
    the current epoch when its tick (taken modulo ``rule.modulus`` nearest to what the envelope
    predicts) is at most ``reorder_ticks`` behind the newest accepted tick and its lateness against
    the envelope is within ±``max_delay_ticks``; otherwise it starts a new epoch (an STM32 reboot
    restarts its counter; tick 0 is the value before the sync pulse and is never accepted).
    Causal by design: an online matcher gets the same answer message by message.
    """
    raw = np.asarray(raw_ticks, dtype=np.int64)
    host = np.asarray(host_ns, dtype=np.int64)
    n = raw.size
    tick = np.zeros(n, dtype=np.int64)
    epoch = np.zeros(n, dtype=np.int64)
    accepted = np.zeros(n, dtype=np.bool_)
    state = EpochTracker(rule)
    for i in range(n):
        t, e, ok = state.push(int(raw[i]), int(host[i]))
        tick[i], epoch[i], accepted[i] = t, e, ok
    return EpochAssignment(tick, epoch, accepted)


class EpochTracker:
    """The causal state behind :func:`assign_epochs` (one message at a time, O(1) memory): the
    one epoch rule, stamping ``/stm32/*`` in the recorder and every sample in the engine."""

    __slots__ = (
        "_begun",
        "_envelope_ns",
        "_epoch",
        "_max_tick",
        "_origin_host",
        "_rule",
        "_started",
    )

    def __init__(self, rule: EpochRule) -> None:
        self._rule = rule
        self._epoch = -1
        self._started = False  # the current epoch has a tick (its counter is synced)
        self._begun = False  # ...or it was begun by a tick 0 that no epoch continues
        self._origin_host = 0
        self._envelope_ns = 0.0  # min of (host − origin)·scale − tick·nominal, at _max_tick
        self._max_tick = 0

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def max_tick(self) -> int:
        return self._max_tick

    def push(self, raw_tick: int, host_ns: int) -> tuple[int, int, bool]:
        """(unwrapped tick, epoch, accepted) of the next message in arrival order.

        A late packet from before a wrap that preceded the epoch's first tick (raw 5, then raw
        2^24 − 6) proves the counter had wrapped: the epoch's base moves up one modulus (tick
        2^24 − 6, the next raw 7 is 2^24 + 7), so no tick is ever negative; the ticks before it
        (at most ``reorder_ticks`` of them) keep the old base.

        Raw tick 0 is what the STM32 logs before its sync pulse, so it is never accepted. It
        is labelled with the epoch it continues (as the wrapped tick k·2^24 at a 24-bit wrap),
        and one that continues none (a rebooted STM32 waiting for its pulse) begins the next
        epoch, which the first tick after it continues: every message carries the epoch of the
        STM32 boot that sent it.
        """
        rule = self._rule
        if not self._started:
            if raw_tick == 0:  # before the first tick, or after a reboot's tick 0
                return 0, max(self._epoch, 0), False
            return self._start(raw_tick, host_ns)
        nominal = rule.nominal_tick_ns
        host = (host_ns - self._origin_host) * rule.time_scale
        expected = (host - self._envelope_ns) / nominal  # the tick of an undelayed arrival
        if rule.modulus is None:
            tick = raw_tick
        else:
            wraps = round((expected - raw_tick) / rule.modulus)
            tick = raw_tick + wraps * rule.modulus
        lateness_ticks = expected - tick
        continues = (
            tick >= self._max_tick - rule.reorder_ticks
            and abs(lateness_ticks) <= rule.max_delay_ticks
        )
        if raw_tick == 0:
            if not continues:  # the STM32 restarted and waits for its sync pulse
                self._epoch += 1
                self._started, self._begun = False, True
                return 0, self._epoch, False
            return max(tick, 0), self._epoch, False
        if not continues:
            return self._start(raw_tick, host_ns)
        if tick < 0 and rule.modulus is not None:  # wrapped before the epoch's first tick
            tick += rule.modulus
            self._max_tick += rule.modulus
            self._envelope_ns -= rule.modulus * nominal
        if tick > self._max_tick:
            self._envelope_ns += rule.drift_tolerance * nominal * (tick - self._max_tick)
            self._max_tick = tick
        self._envelope_ns = min(self._envelope_ns, host - tick * nominal)
        return tick, self._epoch, True

    def _start(self, raw_tick: int, host_ns: int) -> tuple[int, int, bool]:
        if not self._begun:
            self._epoch += 1
        self._started, self._begun = True, False
        self._max_tick = raw_tick
        self._origin_host = host_ns
        self._envelope_ns = -float(raw_tick) * self._rule.nominal_tick_ns
        return raw_tick, self._epoch, True


# ------------------------------------------------------------------------------ the local fit
@dataclass(frozen=True, slots=True)
class ClockLine:
    """``host_ns ≈ intercept_ns + slope_ns·tick`` fitted on one window of log samples."""

    intercept_ns: float
    slope_ns: float  # host ns per tick
    jitter_ns: float  # robust sigma of the host residuals (includes the tick quantum)
    samples: int


def fit_clock_line(tick: I64, host_ns: I64, *, nominal_slope_ns: float) -> ClockLine:
    """Least squares of host time on tick without outliers beyond 3.5 sigma (MAD), 3 passes.

    Radio delays are positive and skewed; the rejection keeps stalled packets from tilting the
    line, and the start (a median of pair slopes) keeps a whole burst of them from it.
    Fewer than 8 samples or a span under 8 ticks: the nominal slope, median intercept.
    """
    x = np.asarray(tick, dtype=np.float64)
    y = np.asarray(host_ns, dtype=np.float64)
    if x.size == 0:
        return ClockLine(0.0, nominal_slope_ns, math.inf, 0)
    x0 = float(x[0])
    xc = x - x0
    if x.size < 8 or float(xc.max() - xc.min()) < 8:
        intercept = float(np.median(y - nominal_slope_ns * xc))
        return ClockLine(intercept - nominal_slope_ns * x0, nominal_slope_ns, math.inf, x.size)
    # Start from a median of pair slopes (i, i + n/2): robust to a burst of late packets (a
    # radio queue flushing at connect) that would tilt a least-squares line by seconds.
    half = x.size // 2
    dx = xc[half : 2 * half] - xc[:half]
    ok = dx > 0
    slope = (
        float(np.median((y[half : 2 * half][ok] - y[:half][ok]) / dx[ok]))
        if ok.any()
        else nominal_slope_ns
    )
    intercept = float(np.median(y - slope * xc))
    keep = np.ones(x.size, dtype=np.bool_)
    sigma = math.inf
    for _ in range(3):
        resid = y - (intercept + slope * xc)
        mad = float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        sigma = max(_MAD_TO_SIGMA * mad, 1.0)
        keep = np.abs(resid - np.median(resid[keep])) <= 3.5 * sigma
        if int(keep.sum()) < 8:
            break
        slope, intercept = _lstsq_line(xc[keep], y[keep])
    return ClockLine(intercept - slope * x0, slope, sigma, int(x.size))


def fit_plausible_line(
    tick: I64,
    host_ns: I64,
    *,
    nominal_slope_ns: float,
    max_drift_ppm: float,
    previous: ClockLine | None = None,
) -> ClockLine:
    """:func:`fit_clock_line`, with a guard on the rate: a GAP8 tick is 15 ms ± a few 1000 ppm.

    A slope further than ``max_drift_ppm`` from nominal is a fit broken by bursty arrivals (a
    stalled host reading its backlog at once: one packet in five seconds late by up to the
    stall); then the line through the *lower envelope* (the least-delayed arrival of every 4
    ticks: arrivals are only ever delayed) is used, and if that is implausible too, the previous
    segment's slope or the nominal one, through the median offset.
    """
    line = fit_clock_line(tick, host_ns, nominal_slope_ns=nominal_slope_ns)
    if _plausible(line.slope_ns, nominal_slope_ns, max_drift_ppm):
        return line
    x = np.asarray(tick, dtype=np.int64)
    y = np.asarray(host_ns, dtype=np.float64)
    if x.size >= 8:
        key = (x - x.min()) // 4
        lag = y - nominal_slope_ns * (x - x.min()).astype(np.float64)
        order = np.lexsort((lag, key))
        first = np.ones(order.size, dtype=np.bool_)
        first[1:] = key[order][1:] != key[order][:-1]
        pick = order[first]  # the least-delayed message of every 4-tick bin
        env = fit_clock_line(
            x[pick], np.asarray(host_ns, dtype=np.int64)[pick], nominal_slope_ns=nominal_slope_ns
        )
        if _plausible(env.slope_ns, nominal_slope_ns, max_drift_ppm):
            return ClockLine(env.intercept_ns, env.slope_ns, line.jitter_ns, line.samples)
    slope = nominal_slope_ns
    if previous is not None and _plausible(previous.slope_ns, nominal_slope_ns, max_drift_ppm):
        slope = previous.slope_ns
    if x.size == 0:
        return ClockLine(line.intercept_ns, slope, line.jitter_ns, 0)
    intercept = float(np.median(y - slope * x.astype(np.float64)))
    return ClockLine(intercept, slope, line.jitter_ns, line.samples)


def envelope_line(tick: I64, host_ns: I64, line: ClockLine, bin_ticks: int = 4) -> ClockLine:
    """``line`` moved onto the lower envelope of its samples: the median over bins of
    ``bin_ticks`` of each bin's least-delayed arrival.

    A loaded host delays whole stretches of arrivals; a least-squares line follows the mean
    delay of its window (a few ms, up to tens under heavy load) and shifts every time placed on
    it. The fastest arrival of each bin is late by about the transport time only, so a line
    through the envelope stays put; the anchor and every segment use it alike, so the constant
    (about half a tick below the centre) cancels.
    """
    x = np.asarray(tick, dtype=np.int64)
    if x.size < 8:
        return line
    r = np.asarray(host_ns, dtype=np.float64) - (line.intercept_ns + line.slope_ns * x)
    key = (x - x.min()) // bin_ticks
    order = np.lexsort((r, key))
    first = np.ones(order.size, dtype=np.bool_)
    first[1:] = key[order][1:] != key[order][:-1]
    shift = float(np.median(r[order][first]))
    return ClockLine(line.intercept_ns + shift, line.slope_ns, line.jitter_ns, line.samples)


def _plausible(slope_ns: float, nominal_ns: float, max_drift_ppm: float) -> bool:
    return math.isfinite(slope_ns) and abs(slope_ns / nominal_ns - 1.0) * 1e6 <= max_drift_ppm


def _lstsq_line(x: F64, y: F64) -> tuple[float, float]:
    xm, ym = float(x.mean()), float(y.mean())
    dx = x - xm
    var = float(np.dot(dx, dx))
    slope = float(np.dot(dx, y - ym)) / var if var > 0 else 0.0
    return slope, ym - slope * xm


# ---------------------------------------------------------------------- sub-tick placement
def truncated_normal_mean(lo: F64, hi: F64, mu: F64, sigma: float) -> F64:
    """Mean of N(mu, sigma²) restricted to [lo, hi]: the tick is the prior, host time the evidence.

    ``sigma`` → 0 gives ``clip(mu, lo, hi)``; ``sigma`` → ∞ gives the middle ``(lo + hi) / 2``.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    if not math.isfinite(sigma) or sigma > 1e12:
        return (lo + hi) / 2
    s = max(sigma, 1.0)
    a = (lo - mu) / s
    b = (hi - mu) / s
    za = norm_cdf(a)
    zb = norm_cdf(b)
    mass = zb - za
    pa = np.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)
    pb = np.exp(-0.5 * b * b) / math.sqrt(2 * math.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = mu + s * (pa - pb) / mass
    # Far outside the interval the mass underflows: the nearest end is the answer.
    bad = ~np.isfinite(mean) | (mass < 1e-12)
    mean = np.where(bad, np.clip(mu, lo, hi), mean)
    return np.clip(mean, lo, hi)


def norm_cdf(z: F64) -> F64:
    """Φ(z) via Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), vectorised."""
    x = np.abs(z) / math.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (
        0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
    )
    erf = 1.0 - poly * np.exp(-x * x)
    return 0.5 * (1.0 + np.sign(z) * erf)


@dataclass(frozen=True, slots=True)
class PlacementStats:
    """How host times sit inside their ticks: offset and jitter, both device ns."""

    offset_ns: float  # constant host-delay difference removed before placing
    jitter_ns: float  # sigma of the host evidence, after removing the tick quantum


def placement_stats(u_ns: F64, period_ns: float) -> PlacementStats:
    """Offset and jitter from ``u = host-derived time − tick edge`` (uniform on [0, P) + noise).

    If the whole 1–99 % range fits inside one tick, the offset centres it (any constant delay is
    removed without clipping); otherwise the median is centred. Jitter: variance minus P²/12
    (``placement_stats`` of U(0, 15 ms) + N(0, 1 ms²) gives a jitter of about 1 ms).
    """
    u = np.asarray(u_ns, dtype=np.float64)
    if u.size < 4:
        return PlacementStats(0.0, math.inf)
    q03, q01, q50, q99, q97 = np.quantile(u, [0.03, 0.01, 0.5, 0.99, 0.97])
    lo, hi = q99 - period_ns, q01
    offset = (lo + hi) / 2 if lo <= hi else q50 - period_ns / 2
    # var(U(0, P) + noise) ≈ P²/12 + σ². Clipping 3 % tails keeps late (reordered, stalled)
    # packets out; U(0, P) clipped the same way has variance 0.08247·P² instead of P²/12.
    var = float(np.var(np.clip(u, q03, q97))) - 0.08247 * period_ns**2
    jitter = max(math.sqrt(max(var, 0.0)), _SIGMA_FLOOR_NS)
    return PlacementStats(float(offset), jitter)


def refine_schedule(
    coarse_ns: F64, lo_ns: F64, hi_ns: F64, period_ns: float, jitter_ns: float
) -> tuple[F64, NDArray[np.bool_]]:
    """Snap one block's samples onto its fixed log schedule ``phase + k·period`` (STM32 timer).

    ``coarse_ns`` are the samples' host-placed times (sorted), ``lo/hi`` their tick intervals.
    The schedule index k comes from rounding against a line refitted twice; a sample keeps its
    schedule time only if that lies inside its tick (0.5 ms slack). Returns (times, snapped).
    Needs host jitter below a fifth of the period, or the indices are guesses: then unchanged.
    """
    c = np.asarray(coarse_ns, dtype=np.float64)
    snapped = np.zeros(c.size, dtype=np.bool_)
    if c.size < 8 or not jitter_ns < period_ns / 5:
        return c, snapped
    k = np.rint((c - c[0]) / period_ns)
    k = np.maximum.accumulate(k)
    phase, step = c[0], period_ns
    for _ in range(3):
        step, phase = _lstsq_line(k, c)
        if not step > 0:
            return c, snapped
        k = np.rint((c - phase) / step)
    sched = phase + step * k
    slack = 500_000.0
    snapped = (sched >= lo_ns - slack) & (sched <= hi_ns + slack)
    unique = np.ones(c.size, dtype=np.bool_)
    unique[1:] = np.diff(k) > 0  # two samples on one slot: keep neither snapped
    unique[:-1] &= np.diff(k) > 0
    snapped &= unique
    return np.where(snapped, np.clip(sched, lo_ns, hi_ns), c), snapped

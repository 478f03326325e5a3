"""The counter-offset test: accepted only when the phases pin one integer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collector.sync.offset import OffsetRule, decide_offset, phase_stats

RULE = OffsetRule()


def _phases(rng: np.random.Generator, n: int, shift: float, jitter_ticks: float) -> np.ndarray:
    """Frame phases: uniform over one tick, plus host jitter, minus the counter offset."""
    return rng.uniform(0.0, 1.0, n) + rng.normal(0.0, jitter_ticks, n) + shift


def test_phase_stats_of_uniform_phases() -> None:
    s = phase_stats(np.random.default_rng(0).uniform(0.0, 1.0, 64_000))
    assert math.isclose(s.location, 0.5, abs_tol=0.01) and math.isclose(s.sigma, 0.29, abs_tol=0.02)
    assert s.n == 64_000 and s.se < 0.002
    late = np.concatenate([np.full(60, 0.5), np.full(4, 50.0)])  # 4 late reads of 50 ticks
    assert phase_stats(late).location == 0.5


@pytest.mark.parametrize("offset", [1037, -3, 0, 2**24 + 5])
def test_the_offset_is_found_at_one_ms_of_jitter(offset: int) -> None:
    rng = np.random.default_rng(offset % 1000)
    ref = phase_stats(_phases(rng, 64, 0.2, 1 / 15))
    post = phase_stats(_phases(rng, 64, 0.2 - offset, 1 / 15))
    decision = decide_offset(ref, post, RULE)
    assert decision.offset == offset, decision
    assert decision.reason == ""


def test_too_few_frames_on_either_side_is_no_estimate() -> None:
    rng = np.random.default_rng(1)
    many, few = phase_stats(_phases(rng, 64, 0.0, 0.05)), phase_stats(_phases(rng, 15, 0, 0.05))
    assert "reference" in decide_offset(few, many, RULE).reason
    assert "after the reboot" in decide_offset(many, few, RULE).reason
    assert decide_offset(many, few, RULE).offset is None


def test_half_a_tick_off_is_refused() -> None:
    rng = np.random.default_rng(2)
    ref = phase_stats(_phases(rng, 64, 0.0, 0.05))
    post = phase_stats(_phases(rng, 64, -10.45, 0.05))  # the delays moved by ~7 ms
    decision = decide_offset(ref, post, RULE)
    assert decision.offset is None and "nearest integer" in decision.reason
    assert abs(decision.estimate - 10.45) < 3 * decision.se


def test_a_loaded_host_widens_the_interval_until_it_is_refused() -> None:
    """At 20 ms of host jitter (1.3 ticks) 64 frames do not pin the offset: refused."""
    rng = np.random.default_rng(3)
    ref = phase_stats(_phases(rng, 64, 0.0, 1.3))
    post = phase_stats(_phases(rng, 64, -7.0, 1.3))
    decision = decide_offset(ref, post, RULE)
    assert decision.offset is None, decision
    assert decision.se > 0.15


def test_wrong_offsets_are_rare_at_the_acceptance_edge() -> None:
    """2000 draws at 3 ms of jitter: with 16 frames a side (the minimum) about half are
    accepted, never a wrong integer; with 64 a side (the rule's) all of them."""
    rng = np.random.default_rng(4)
    for frames, least in ((16, 600), (64, 1990)):
        wrong = accepted = 0
        for _ in range(2000):
            offset = int(rng.integers(-5000, 5000))
            ref = phase_stats(_phases(rng, frames, 0.3, 0.2))
            post = phase_stats(_phases(rng, frames, 0.3 - offset, 0.2))
            decision = decide_offset(ref, post, RULE)
            accepted += decision.offset is not None
            wrong += decision.offset is not None and decision.offset != offset
        assert wrong == 0 and accepted >= least, (frames, accepted)

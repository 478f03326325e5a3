"""Splits: whole acquisitions near 70/10/20 by frames; the paper's temporal rule; guard gaps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labeling.build.split import DROPPED, SplitFractions, assign_acquisitions, assign_temporal

PAPER = SplitFractions(0.7, 0.1, 0.2)


def _bin_counts(rng: np.random.Generator, n_acq: int) -> np.ndarray:
    sizes = rng.integers(60, 400, n_acq)
    shares = rng.dirichlet(np.ones(6) * 2, n_acq)
    return np.floor(shares * sizes[:, None]).astype(np.int64) + 1


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), n_acq=st.integers(12, 80))
def test_fractions_by_frames_within_3_points(seed: int, n_acq: int) -> None:
    rng = np.random.default_rng(seed)
    counts = _bin_counts(rng, n_acq)
    code = assign_acquisitions(counts, PAPER, rng=np.random.default_rng(seed))
    assert set(code.tolist()) <= {0, 1, 2}, "every acquisition in exactly one split"
    frames = counts.sum(axis=1)
    shares = np.array([frames[code == s].sum() for s in range(3)]) / frames.sum()
    assert np.all(np.abs(shares - PAPER.as_array()) <= 0.03), shares


def test_label_bins_are_stratified() -> None:
    rng = np.random.default_rng(3)
    counts = _bin_counts(rng, 60)
    code = assign_acquisitions(counts, PAPER, rng=rng)
    overall = counts.sum(axis=0) / counts.sum()
    for s in range(3):
        part = counts[code == s].sum(axis=0)
        assert np.all(np.abs(part / part.sum() - overall) < 0.06)


def test_same_seed_same_split_and_the_seed_breaks_ties() -> None:
    counts = _bin_counts(np.random.default_rng(0), 30)
    a = assign_acquisitions(counts, PAPER, rng=np.random.default_rng(1))
    b = assign_acquisitions(counts, PAPER, rng=np.random.default_rng(1))
    assert np.array_equal(a, b)
    alike = np.full((10, 6), 20, dtype=np.int64)  # ten interchangeable acquisitions
    splits = {
        tuple(assign_acquisitions(alike, PAPER, rng=np.random.default_rng(s))) for s in range(5)
    }
    assert len(splits) > 1


def _paper_rule(t_ns: list[int], bins: list[int]) -> list[int]:
    """pulp-dronet dataset_partitioning.py, written out as its loops (without its zero-yaw
    test-set thinning, which is our balancing step): the oracle."""
    out = [DROPPED] * len(t_ns)
    for b in sorted(set(bins)):
        members = sorted(
            (t, i) for i, (t, bb) in enumerate(zip(t_ns, bins, strict=True)) if bb == b
        )
        n = len(members)
        for j, (_, i) in enumerate(members):
            if j < 0.7 * (n - 1):
                out[i] = 0
            elif j > 0.8 * (n - 1):
                out[i] = 2
            else:
                out[i] = 1
    return out


@settings(max_examples=100, deadline=None)
@given(bins=st.lists(st.integers(0, 5), min_size=1, max_size=300), seed=st.integers(0, 1000))
def test_temporal_reproduces_the_papers_rule(bins: list[int], seed: int) -> None:
    t_ns = np.random.default_rng(seed).permutation(len(bins)) * 100_000_000
    code = assign_temporal(t_ns, np.array(bins), PAPER)
    assert code.tolist() == _paper_rule(t_ns.tolist(), bins)


def test_guard_gap_drops_frames_next_to_another_split() -> None:
    t_ns = np.arange(100) * 100_000_000  # 10 frame/s, one bin
    plain = assign_temporal(t_ns, np.zeros(100, dtype=np.int64), PAPER)
    guarded = assign_temporal(t_ns, np.zeros(100, dtype=np.int64), PAPER, guard_ns=250_000_000)
    assert (plain == DROPPED).sum() == 0
    dropped = np.flatnonzero(guarded == DROPPED)
    boundaries = np.flatnonzero(np.diff(plain) != 0)  # last index before each change
    for b in boundaries:
        assert {b - 1, b, b + 1, b + 2} <= set(dropped.tolist())
    kept = np.flatnonzero(guarded != DROPPED)
    for s in range(3):
        mine = t_ns[kept][guarded[kept] == s]
        others = t_ns[kept][guarded[kept] != s]
        gaps = np.abs(mine[:, None] - others[None, :])
        assert gaps.min() >= 250_000_000


@pytest.mark.parametrize("n_acq", [0, 1, 2, 3])
def test_few_acquisitions_still_assign(n_acq: int) -> None:
    counts = np.full((n_acq, 6), 10, dtype=np.int64)
    code = assign_acquisitions(counts, PAPER, rng=np.random.default_rng(0))
    assert len(code) == n_acq and set(code.tolist()) <= {0, 1, 2}
    if n_acq == 3:
        assert sorted(code.tolist()) == [0, 1, 2]

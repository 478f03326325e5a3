"""Pure. Split codes (0 train, 1 valid, 2 test, -1 dropped by the guard): by whole acquisition
(greedy + moves + swaps, label-bin stratified) or the paper's per-bin temporal rule."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

SPLITS = ("train", "valid", "test")
DROPPED = -1
STRATIFY_WEIGHT = 0.1  # label-bin shares matter less than the frame fractions
SOFT_TOLERANCE = 0.02  # beyond 2 points off a fraction the size error dominates everything
_MAX_PASSES = 4


@dataclass(frozen=True, slots=True)
class SplitFractions:
    train: float = 0.7
    valid: float = 0.1
    test: float = 0.2

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.train, self.valid, self.test], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class _Objective:
    """What an assignment is judged against: the split targets and the label-bin shares."""

    targets: NDArray[np.float64]  # frames per split wanted
    bin_share: NDArray[np.float64]  # the whole dataset's share of each label bin
    fractions: NDArray[np.float64]
    total: float
    require_all: bool  # an empty split with a positive fraction is (almost) never accepted

    def costs(self, sizes: NDArray[np.float64], bins: NDArray[np.float64]) -> NDArray[np.float64]:
        """The cost of ``k`` candidate assignments at once: sizes (k, 3), bins (k, 3, n_bins)."""
        error = np.abs(sizes - self.targets) / self.total
        size_term = np.sum(error**2, axis=-1) + 100.0 * np.sum(
            np.maximum(error - SOFT_TOLERANCE, 0) ** 2, axis=-1
        )
        if self.require_all:  # an empty valid or test split is worse than skewed fractions
            size_term = size_term + 1e3 * np.sum((sizes == 0) & (self.fractions > 0), axis=-1)
        shares = bins / np.maximum(sizes, 1.0)[..., None]
        strat_term = np.sum(self.fractions[:, None] * (shares - self.bin_share) ** 2, axis=(-2, -1))
        result: NDArray[np.float64] = size_term + STRATIFY_WEIGHT * strat_term
        return result

    def cost(self, sizes: NDArray[np.float64], bins: NDArray[np.float64]) -> float:
        """The cost of one assignment: sizes (3,), bins (3, n_bins)."""
        return float(self.costs(sizes[None], bins[None])[0])


def assign_acquisitions(
    bin_counts: NDArray[np.int64], fractions: SplitFractions, *, rng: np.random.Generator
) -> NDArray[np.int64]:
    """Split code per acquisition (row of ``bin_counts``: frames per label bin)."""
    counts = np.asarray(bin_counts, dtype=np.float64)
    n_acq = counts.shape[0]
    if n_acq == 0:
        return np.zeros(0, dtype=np.int64)
    f = fractions.as_array()
    total = float(counts.sum()) or 1.0
    targets = f * total
    bin_share = counts.sum(axis=0) / total
    sizes_acq = counts.sum(axis=1)
    order = rng.permutation(n_acq)
    order = order[np.argsort(-sizes_acq[order], kind="stable")]
    code = np.full(n_acq, DROPPED, dtype=np.int64)
    sizes = np.zeros(3)
    bins = np.zeros((3, counts.shape[1]))

    objective = _Objective(targets, bin_share, f, total, n_acq >= int((f > 0).sum()))
    for a in order:
        best, best_cost = 0, np.inf
        for s in np.flatnonzero(f > 0):
            sizes[s] += sizes_acq[a]
            bins[s] += counts[a]
            c = objective.cost(sizes, bins)
            sizes[s] -= sizes_acq[a]
            bins[s] -= counts[a]
            if c < best_cost - 1e-15:
                best, best_cost = int(s), c
        code[a] = best
        sizes[best] += sizes_acq[a]
        bins[best] += counts[a]
    for _ in range(_MAX_PASSES):
        if not _improve(code, counts, sizes_acq, sizes, bins, objective):
            break
    return code


def _improve(
    code: NDArray[np.int64],
    counts: NDArray[np.float64],
    sizes_acq: NDArray[np.float64],
    sizes: NDArray[np.float64],
    bins: NDArray[np.float64],
    objective: _Objective,
) -> bool:
    """One pass of single moves then pairwise swaps; True when anything improved."""
    improved = False
    n_acq = len(code)
    f = objective.fractions

    def cost() -> float:
        return objective.cost(sizes, bins)

    def move(a: int, to: int) -> None:
        sizes[code[a]] -= sizes_acq[a]
        bins[code[a]] -= counts[a]
        code[a] = to
        sizes[to] += sizes_acq[a]
        bins[to] += counts[a]

    for a in range(n_acq):
        current = cost()
        origin = int(code[a])
        for s in np.flatnonzero(f > 0):
            if s == code[a]:
                continue
            move(a, int(s))
            if cost() < current - 1e-12:
                improved, current, origin = True, cost(), int(s)
            move(a, origin)
    for a in range(n_acq):
        # The swaps of a with b = a+1, a+2, ... in order, kept when they lower the cost: every
        # b left is costed at once (counts are whole numbers, so the sums are exact and a
        # swap tried and undone leaves the state as it was); the first one that helps is made
        # and the scan goes on after it.
        start = a + 1
        while start < n_acq:
            cand = np.arange(start, n_acq)
            cand = cand[code[cand] != code[a]]
            if cand.size == 0:
                break
            current = cost()
            sa, sb = int(code[a]), code[cand]
            rows = np.arange(cand.size)
            delta = sizes_acq[cand] - sizes_acq[a]  # what split sa gains, split sb loses
            trial_sizes = np.repeat(sizes[None], cand.size, axis=0)
            trial_sizes[rows, sa] += delta
            trial_sizes[rows, sb] -= delta
            delta_bins = counts[cand] - counts[a]
            trial_bins = np.repeat(bins[None], cand.size, axis=0)
            trial_bins[rows, sa] += delta_bins
            trial_bins[rows, sb] -= delta_bins
            better = np.flatnonzero(objective.costs(trial_sizes, trial_bins) < current - 1e-12)
            if better.size == 0:
                break
            b = int(cand[better[0]])
            sb_b = int(code[b])
            move(a, sb_b)
            move(b, sa)
            improved = True
            start = b + 1
    return improved


def assign_temporal(
    t_ns: NDArray[np.int64],
    label_bin: NDArray[np.int64],
    fractions: SplitFractions,
    *,
    guard_ns: int = 0,
) -> NDArray[np.int64]:
    """Split code per frame of ONE acquisition by the paper's per-bin temporal rule."""
    code = np.full(len(t_ns), DROPPED, dtype=np.int64)
    f_train = fractions.train
    for b in np.unique(label_bin):
        idx = np.flatnonzero(label_bin == b)
        idx = idx[np.argsort(t_ns[idx], kind="stable")]
        n = len(idx)
        i = np.arange(n, dtype=np.float64)
        codes = np.ones(n, dtype=np.int64)
        codes[i < f_train * (n - 1)] = 0
        # 1 - f_test, not f_train + f_valid: 0.7 + 0.1 = 0.7999999999999999 in floats, and
        # the paper's boundary is the literal 0.8 (frame 4 of 6 must be valid, not test).
        codes[i > (1.0 - fractions.test) * (n - 1)] = 2
        code[idx] = codes
    if guard_ns > 0:
        code = _apply_guard(np.asarray(t_ns, dtype=np.int64), code, guard_ns)
    return code


def _apply_guard(
    t_ns: NDArray[np.int64], code: NDArray[np.int64], guard_ns: int
) -> NDArray[np.int64]:
    """Drop frames within guard_ns of a frame of another split (decided on the original codes)."""
    out = code.copy()
    for s in range(3):
        mine = np.flatnonzero(code == s)
        others = np.sort(t_ns[(code != s) & (code != DROPPED)])
        if len(mine) == 0 or len(others) == 0:
            continue
        pos = np.searchsorted(others, t_ns[mine])
        left = np.abs(t_ns[mine] - others[np.clip(pos - 1, 0, len(others) - 1)])
        right = np.abs(others[np.clip(pos, 0, len(others) - 1)] - t_ns[mine])
        out[mine[np.minimum(left, right) < guard_ns]] = DROPPED
    return out

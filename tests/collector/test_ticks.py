"""24-bit tick unwrap: wraps, late packets and reboots (epochs)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from collector.sync.ticks import REORDER_TICKS, TickUnwrapper, UnwrappedTick
from schemas.wire import LOG_TICK_MODULUS

M = LOG_TICK_MODULUS


def unwrap_all(raws: list[int]) -> list[tuple[int, int]]:
    unwrapper = TickUnwrapper()
    return [(u.tick, u.epoch) for u in map(unwrapper.unwrap, raws)]


def test_the_docstring_examples() -> None:
    assert unwrap_all([M - 6, 5]) == [(M - 6, 0), (M + 5, 0)]
    assert unwrap_all([90_000, 12]) == [(90_000, 0), (12, 1)]
    assert unwrap_all([500, 498, 501]) == [(500, 0), (498, 0), (501, 0)]


def test_a_late_packet_across_the_wrap_stays_in_the_epoch() -> None:
    assert unwrap_all([M - 2, 1, M - 1, 3]) == [(M - 2, 0), (M + 1, 0), (M - 1, 0), (M + 3, 0)]


@given(st.lists(st.integers(1, 300), min_size=1, max_size=200), st.integers(0, M - 1))
def test_unwrap_inverts_the_modulo_of_a_rising_counter(steps: list[int], start: int) -> None:
    ticks = [start]
    for step in steps:
        ticks.append(ticks[-1] + step)
    unwrapper = TickUnwrapper()
    assert [unwrapper.unwrap(t % M) for t in ticks] == [UnwrappedTick(t, 0) for t in ticks]


def test_a_late_packet_from_before_a_wrap_that_preceded_the_first_tick_is_not_negative() -> None:
    # the first tick seen follows a wrap (raw 5 = true M + 5); a packet sent 11 ticks earlier
    # (raw M - 6) arrives late: the counter wrapped before the first tick, so the epoch's base
    # moves up one modulus (the ticks before it keep the old base)
    assert unwrap_all([5, M - 6, 7]) == [(5, 0), (M - 6, 0), (M + 7, 0)]
    assert unwrap_all([1, 2, M - 1, 3, 0, M - 2]) == [
        (1, 0), (2, 0), (M - 1, 0), (M + 3, 0), (M, 0), (M - 2, 0),
    ]  # fmt: skip


@given(
    st.integers(M - 200, M + 200),
    st.integers(0, REORDER_TICKS),
    st.lists(st.tuples(st.integers(1, 20), st.integers(0, REORDER_TICKS)), min_size=1, max_size=60),
)
def test_ticks_are_never_negative_and_follow_the_counter_after_a_wrap_before_the_first(
    start: int, first_late: int, steps: list[tuple[int, int]]
) -> None:
    """A rising counter near a wrap, each packet delivered up to REORDER_TICKS late: every
    unwrapped tick is >= 0 and = raw mod 2^24, one epoch, and tick − true tick is one constant
    from the first rebase on (a late packet from before the wrap moves the base once)."""
    true = [start]
    for step, _ in steps:
        true.append(true[-1] + step)
    delays = [first_late] + [late for _, late in steps]
    # arrival order: by send tick + lateness (ties: send order)
    order = sorted(range(len(true)), key=lambda i: (true[i] + delays[i], i))
    unwrapper = TickUnwrapper()
    out = [(true[i], unwrapper.unwrap(true[i] % M)) for i in order]
    assert all(u.tick >= 0 and u.tick % M == t % M and u.epoch == 0 for t, u in out)
    offsets = [u.tick - t for t, u in out]
    assert offsets == sorted(offsets)  # the base only moves up
    assert len(set(offsets)) <= 2 and max(offsets) - min(offsets) in (0, M)

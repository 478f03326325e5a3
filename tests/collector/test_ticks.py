"""24-bit tick unwrap: wraps, late packets and reboots (epochs)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from collector.ticks import TickUnwrapper, UnwrappedTick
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

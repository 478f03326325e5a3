"""The one epoch rule for the GPIO clock: 24-bit unwrap, late packets and reboots (epochs)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from collector.sync.clock import EpochRule, EpochTracker
from schemas.wire import LOG_TICK_MODULUS, TICK_PERIOD_NS

M = LOG_TICK_MODULUS
RULE = EpochRule()
REORDER = RULE.reorder_ticks
HOST0 = 1_800_000_000_000_000_000


def unwrap_all(raws: list[int], sent: list[int] | None = None) -> list[tuple[int, int]]:
    """(tick, epoch) of raw ticks arriving one tick apart (or at their ``sent`` tick's time)."""
    tracker = EpochTracker(RULE)
    at = sent if sent is not None else list(range(len(raws)))
    return [
        tracker.push(raw, HOST0 + t * TICK_PERIOD_NS)[:2] for raw, t in zip(raws, at, strict=True)
    ]


def test_wraps_late_packets_and_reboots() -> None:
    assert unwrap_all([M - 6, 5], [0, 11]) == [(M - 6, 0), (M + 5, 0)]
    assert unwrap_all([90_000, 12]) == [(90_000, 0), (12, 1)]
    assert unwrap_all([500, 498, 501], [0, 1, 2]) == [(500, 0), (498, 0), (501, 0)]
    assert unwrap_all([500, 500 - REORDER - 1]) == [(500, 0), (500 - REORDER - 1, 1)]


def test_a_late_packet_across_the_wrap_stays_in_the_epoch() -> None:
    assert unwrap_all([M - 2, 1, M - 1, 3], [0, 3, 4, 5]) == [
        (M - 2, 0), (M + 1, 0), (M - 1, 0), (M + 3, 0),
    ]  # fmt: skip


def test_tick_0_is_never_placed_and_carries_the_epoch_of_the_boot_that_sent_it() -> None:
    tracker = EpochTracker(RULE)
    assert tracker.push(0, HOST0) == (0, 0, False)  # before the first sync pulse
    assert tracker.push(700, HOST0 + 1) == (700, 0, True)
    # a rebooted STM32 waiting for its pulse: tick 0 continues no epoch, so it begins the next
    assert tracker.push(0, HOST0 + 2 * TICK_PERIOD_NS) == (0, 1, False)
    assert tracker.epoch == 1
    assert tracker.push(0, HOST0 + 20 * TICK_PERIOD_NS) == (0, 1, False)
    assert tracker.push(3, HOST0 + 40 * TICK_PERIOD_NS) == (3, 1, True)  # its new pulse
    assert tracker.push(1, HOST0 + 41 * TICK_PERIOD_NS) == (1, 1, True)  # a late packet
    assert tracker.push(0, HOST0 + 42 * TICK_PERIOD_NS) == (0, 1, False)  # a late pre-sync 0
    assert tracker.push(5, HOST0 + 43 * TICK_PERIOD_NS) == (5, 1, True)


def test_tick_0_at_a_wrap_is_labelled_with_the_wrapped_tick_in_its_epoch() -> None:
    # the counter passes 2^24: its low 24 bits read 0 for one tick (not placed: the STM32 logs
    # 0 before its sync pulse too), but the sample is labelled where it belongs
    assert unwrap_all([M - 2, M - 1, 0, 1], [0, 1, 2, 3]) == [
        (M - 2, 0), (M - 1, 0), (M, 0), (M + 1, 0),
    ]  # fmt: skip
    tracker = EpochTracker(RULE)
    tracker.push(M - 1, HOST0)
    assert tracker.push(0, HOST0 + TICK_PERIOD_NS) == (M, 0, False)


@given(st.lists(st.integers(1, 300), min_size=1, max_size=200), st.integers(1, M - 1))
def test_unwrap_inverts_the_modulo_of_a_rising_counter(steps: list[int], start: int) -> None:
    ticks = [start]
    for step in steps:
        ticks.append(ticks[-1] + step)
    got = unwrap_all([t % M for t in ticks], [t - start for t in ticks])
    assert all(t % M == 0 or g == (t, 0) for t, g in zip(ticks, got, strict=True))


def test_a_late_packet_from_before_a_wrap_that_preceded_the_first_tick_is_not_negative() -> None:
    # the first tick seen follows a wrap (raw 5 = true M + 5); a packet sent 11 ticks earlier
    # (raw M - 6) arrives late: the counter wrapped before the first tick, so the epoch's base
    # moves up one modulus (the ticks before it keep the old base)
    assert unwrap_all([5, M - 6, 7], [11, 12, 13]) == [(5, 0), (M - 6, 0), (M + 7, 0)]


@given(
    st.integers(M - 200, M + 200),
    st.integers(0, REORDER),
    st.lists(st.tuples(st.integers(1, 20), st.integers(0, REORDER)), min_size=1, max_size=60),
)
def test_ticks_are_never_negative_and_follow_the_counter_after_a_wrap_before_the_first(
    start: int, first_late: int, steps: list[tuple[int, int]]
) -> None:
    """A rising counter near a wrap, each packet delivered up to REORDER ticks late: every
    unwrapped tick is >= 0 and = raw mod 2^24, one epoch, and tick − true tick is one constant
    from the first rebase on (a late packet from before the wrap moves the base once)."""
    true = [start]
    for step, _ in steps:
        true.append(true[-1] + step)
    delays = [first_late] + [late for _, late in steps]
    # arrival order: by send tick + lateness (ties: send order); a wrapped 0 is a pre-sync 0
    order = sorted(range(len(true)), key=lambda i: (true[i] + delays[i], i))
    order = [i for i in order if true[i] % M]
    tracker = EpochTracker(RULE)
    out = []
    for i in order:
        tick, epoch, _ = tracker.push(true[i] % M, HOST0 + (true[i] + delays[i]) * TICK_PERIOD_NS)
        out.append((true[i], tick, epoch))
    assert all(u >= 0 and u % M == t % M and e == 0 for t, u, e in out)
    offsets = [u - t for t, u, _ in out]
    assert offsets == sorted(offsets)  # the base only moves up
    assert len(set(offsets)) <= 2 and max(offsets) - min(offsets) in (0, M)

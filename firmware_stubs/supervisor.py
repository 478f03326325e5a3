"""Pure. The firmware supervisor's state machine (``supervisor_state_machine.c``), table for table:
one 25 Hz cycle's condition bits -> at most one transition."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag


class State(IntEnum):
    """``supervisorState_t`` in firmware order."""

    NOT_INITIALIZED = 0
    PRE_FLIGHT_CHECKS_NOT_PASSED = 1
    PRE_FLIGHT_CHECKS_PASSED = 2
    ARMING = 3
    READY_TO_FLY = 4
    FLYING = 5
    LANDED = 6
    RESET = 7
    WARNING_LEVEL_OUT = 8
    EXCEPTION_FREE_FALL = 9
    LOCKED = 10
    CRASHED = 11


class Cond(IntFlag):
    """``SUPERVISOR_CB_*`` condition bits."""

    NONE = 0
    ARMED = 1 << 0
    IS_FLYING = 1 << 1
    IS_TUMBLED = 1 << 2
    WDT_WARNING = 1 << 3
    WDT_TIMEOUT = 1 << 4
    EMERGENCY_STOP = 1 << 5
    CRASHED = 1 << 6
    PREFLIGHT_TIMEOUT = 1 << 7
    LANDING_TIMEOUT = 1 << 8
    DECK_FAULT = 1 << 9
    RPM_AT_ARMING_VALID = 1 << 10
    SPINUP_TIMEOUT = 1 << 11
    MOTORS_NOT_RESPONDING = 1 << 12


class Combine(IntEnum):
    ALL = 0
    ANY = 1
    ALWAYS = 2
    NEVER = 3


@dataclass(frozen=True, slots=True)
class Transition:
    new_state: State
    triggers: Cond = Cond.NONE
    negated_triggers: Cond = Cond.NONE
    trigger_combiner: Combine = Combine.ALL
    blockers: Cond = Cond.NONE
    negated_blockers: Cond = Cond.NONE
    blocker_combiner: Combine = Combine.NEVER


_S, _C, _K = State, Cond, Combine
_ESTOP = Transition(_S.EXCEPTION_FREE_FALL, _C.EMERGENCY_STOP, trigger_combiner=_K.ANY)
TRANSITIONS: dict[State, tuple[Transition, ...]] = {
    _S.NOT_INITIALIZED: (Transition(_S.PRE_FLIGHT_CHECKS_NOT_PASSED, trigger_combiner=_K.ALWAYS),),
    _S.PRE_FLIGHT_CHECKS_NOT_PASSED: (
        _ESTOP,
        Transition(
            _S.PRE_FLIGHT_CHECKS_PASSED,
            trigger_combiner=_K.ALWAYS,
            blockers=_C.IS_TUMBLED | _C.DECK_FAULT,
            blocker_combiner=_K.ANY,
        ),
    ),
    _S.PRE_FLIGHT_CHECKS_PASSED: (
        _ESTOP,
        Transition(
            _S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            _C.IS_TUMBLED | _C.DECK_FAULT,
            trigger_combiner=_K.ANY,
        ),
        Transition(_S.ARMING, _C.ARMED, blockers=_C.IS_TUMBLED, blocker_combiner=_K.ANY),
    ),
    _S.ARMING: (
        _ESTOP,
        Transition(
            _S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            _C.IS_TUMBLED | _C.SPINUP_TIMEOUT,
            _C.ARMED,
            trigger_combiner=_K.ANY,
        ),
        Transition(_S.READY_TO_FLY, _C.RPM_AT_ARMING_VALID),
    ),
    _S.READY_TO_FLY: (
        Transition(
            _S.EXCEPTION_FREE_FALL,
            _C.EMERGENCY_STOP | _C.MOTORS_NOT_RESPONDING,
            trigger_combiner=_K.ANY,
        ),
        Transition(
            _S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            _C.IS_TUMBLED | _C.PREFLIGHT_TIMEOUT | _C.DECK_FAULT,
            _C.ARMED,
            trigger_combiner=_K.ANY,
        ),
        Transition(_S.FLYING, _C.IS_FLYING),
    ),
    _S.FLYING: (
        Transition(
            _S.EXCEPTION_FREE_FALL,
            _C.WDT_TIMEOUT | _C.EMERGENCY_STOP | _C.DECK_FAULT | _C.MOTORS_NOT_RESPONDING,
            trigger_combiner=_K.ANY,
        ),
        Transition(_S.CRASHED, _C.IS_TUMBLED, trigger_combiner=_K.ANY),
        Transition(_S.RESET, negated_triggers=_C.ARMED),
        Transition(_S.WARNING_LEVEL_OUT, _C.WDT_WARNING),
        Transition(_S.LANDED, negated_triggers=_C.IS_FLYING),
    ),
    _S.LANDED: (
        Transition(_S.RESET, _C.LANDING_TIMEOUT, _C.ARMED, trigger_combiner=_K.ANY),
        Transition(_S.EXCEPTION_FREE_FALL, _C.MOTORS_NOT_RESPONDING),
        Transition(_S.FLYING, _C.IS_FLYING),
    ),
    _S.RESET: (Transition(_S.PRE_FLIGHT_CHECKS_NOT_PASSED, trigger_combiner=_K.ALWAYS),),
    _S.WARNING_LEVEL_OUT: (
        Transition(
            _S.EXCEPTION_FREE_FALL,
            _C.WDT_TIMEOUT | _C.IS_TUMBLED | _C.EMERGENCY_STOP | _C.DECK_FAULT,
            trigger_combiner=_K.ANY,
        ),
        Transition(_S.EXCEPTION_FREE_FALL, _C.MOTORS_NOT_RESPONDING),
        Transition(_S.FLYING, negated_triggers=_C.WDT_WARNING | _C.WDT_TIMEOUT),
    ),
    _S.EXCEPTION_FREE_FALL: (Transition(_S.LOCKED, trigger_combiner=_K.ALWAYS),),
    _S.LOCKED: (Transition(_S.LOCKED, trigger_combiner=_K.NEVER, blocker_combiner=_K.ALWAYS),),
    _S.CRASHED: (
        Transition(_S.PRE_FLIGHT_CHECKS_NOT_PASSED, negated_triggers=_C.CRASHED | _C.IS_TUMBLED),
        Transition(_S.LOCKED, _C.EMERGENCY_STOP),
    ),
}

CAN_FLY = frozenset({State.READY_TO_FLY, State.FLYING, State.WARNING_LEVEL_OUT, State.LANDED})
MOTORS_ALLOWED = CAN_FLY | {State.ARMING}
ARMED_STATES = MOTORS_ALLOWED  # leaving these disarms (postTransitionActions)
IS_FLYING_STATES = frozenset({State.FLYING, State.WARNING_LEVEL_OUT})


def _met(conditions: Cond, required: Cond, negated: Cond, combiner: Combine) -> bool:
    if combiner == Combine.ALL:
        return (required & ~conditions) == 0 and (conditions & negated) == 0
    if combiner == Combine.ANY:
        return (conditions & required) != 0 or (negated & ~conditions) != 0
    return combiner == Combine.ALWAYS


def next_state(state: State, conditions: Cond) -> State:
    """The first transition of ``state``'s list whose triggers hold and blockers do not."""
    for t in TRANSITIONS[state]:
        if _met(conditions, t.triggers, t.negated_triggers, t.trigger_combiner) and not _met(
            conditions, t.blockers, t.negated_blockers, t.blocker_combiner
        ):
            return t.new_state
    return state

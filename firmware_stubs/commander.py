"""Pure. The STM32's flight control as the firmware runs it (``docs/protocols.md``): setpoint
packets applied at their arrival (simulated ns), 10 ms stabilizer cycles with the planner, priority
slot, 25 Hz supervisor and watchdog (500 ms level out, 2000 ms motors off)."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from enum import IntEnum

from firmware_stubs.setpoints import (
    NULL_SETPOINT,
    HighLevelCommand,
    Mode,
    Setpoint,
    decode_generic,
    decode_high_level,
    decode_rpyt,
    shortest_rad,
    smooth_step,
)
from firmware_stubs.supervisor import (
    ARMED_STATES,
    CAN_FLY,
    IS_FLYING_STATES,
    MOTORS_ALLOWED,
    Cond,
    State,
    next_state,
)

STEP_NS = 10_000_000  # stabilizer cycle as the emulator runs it (position control at 100 Hz)
SUPERVISOR_EVERY_STEPS = 4  # RATE_SUPERVISOR 25 Hz
WDT_STABILIZE_NS = 500_000_000  # COMMANDER_WDT_TIMEOUT_STABILIZE
WDT_SHUTDOWN_NS = 2_000_000_000  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
IS_FLYING_HYSTERESIS_NS = 2_000_000_000
PREFLIGHT_TIMEOUT_NS = 30_000_000_000
LANDING_TIMEOUT_NS = 3_000_000_000
SPINUP_TIMEOUT_NS = 2_000_000_000
ESTOP_WATCHDOG_NS = 1_000_000_000
TILT_ACC_Z_G, TILT_TIME_NS = 0.5, 1_000_000_000  # SUPERVISOR_TUMBLE_CHECK_ACCEPTED_TILT_*
UPSIDE_DOWN_ACC_Z_G, UPSIDE_DOWN_TIME_NS = -0.2, 100_000_000
DEFAULT_TAKEOFF_VELOCITY_MPS = 0.5
EBUSY = 16

PRIORITY_DISABLE, PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 0, 1, 2
PORT_RPYT, PORT_GENERIC, PORT_HIGH_LEVEL, PORT_SUPERVISOR, PORT_PLATFORM = 3, 7, 8, 9, 13
SUPERVISOR_INFO_BITS = {  # crtp_supervisor.h: CMD_CAN_BE_ARMED.. -> bit of supervisor.info
    0x01: 0, 0x02: 1, 0x03: 2, 0x04: 3, 0x05: 4, 0x06: 5, 0x07: 6, 0x08: 7, 0x09: 8, 0x0A: 9,
    0x0B: 10,
}  # fmt: skip
CMD_GET_STATE_BITFIELD = 0x0C


def _arming_kind(do_arm: bool, success: bool) -> str:
    """``arm``, ``disarm``, or ``arm_refused`` (not in the pre-flight-checks-passed state)."""
    return ("arm" if do_arm else "disarm") + ("" if success else "_refused")


class Planner(IntEnum):
    """``enum trajectory_state``."""

    IDLE = 0
    FLYING = 1
    LANDING = 3
    DISABLED = 4


@dataclass(frozen=True, slots=True)
class Measured:
    """What the state estimator and the accelerometer report in one cycle."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    yaw_deg: float
    acc_z_g: float  # body z specific force: 1 level, 0 free fall, -1 upside down at rest
    free_fall: bool


@dataclass(frozen=True, slots=True)
class Control:
    """One cycle's output: the setpoint flown (``ctrltarget.*``), motors, supervisor."""

    setpoint: Setpoint
    motors_on: bool
    state: State
    info: int  # supervisor.info


@dataclass(frozen=True, slots=True)
class Receipt:
    """What one received packet was and what the STM32 answered."""

    kind: str
    setpoint: Setpoint | None
    replies: list[bytes]


@dataclass(frozen=True, slots=True)
class _Trajectory:
    t0_ns: int
    duration_ns: int
    x_m: float
    y_m: float
    z0_m: float
    z1_m: float
    yaw0_rad: float
    yaw1_rad: float

    def done(self, t_ns: int) -> bool:
        return t_ns >= self.t0_ns + self.duration_ns

    def evaluate(self, t_ns: int) -> Setpoint:
        span_s = self.duration_ns * 1e-9
        s = 1.0 if self.duration_ns <= 0 else (t_ns - self.t0_ns) / self.duration_ns
        p, dp = smooth_step(s)
        rate = 0.0 if span_s <= 0 or s >= 1.0 else dp / span_s
        dz, dyaw = self.z1_m - self.z0_m, self.yaw1_rad - self.yaw0_rad
        return Setpoint(
            kind="high_level",
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
            x_m=self.x_m,
            y_m=self.y_m,
            z_m=self.z0_m + dz * p,
            vz_mps=dz * rate,
            yaw_deg=math.degrees(self.yaw0_rad + dyaw * p),
            yaw_rate_dps=math.degrees(dyaw * rate),
        )


class FlightControl:
    """Commander slot + high-level planner + supervisor of one STM32."""

    def __init__(self, *, auto_arm: bool = False) -> None:
        self.auto_arm = auto_arm  # CONFIG_MOTORS_REQUIRE_ARMING unset: the drone arms itself
        self._slot = NULL_SETPOINT
        self._slot_ns = 0
        self._priority = PRIORITY_DISABLE
        self._thrust_locked = True
        self._planner = Planner.IDLE
        self._trajectory: _Trajectory | None = None
        self._group_mask = 0
        self._hl_pos = (0.0, 0.0, 0.0)
        self._hl_yaw_rad = 0.0
        self.state = State.NOT_INITIALIZED
        self.armed = False
        self.crashed = False
        self._tumbled = False
        self._estop = False
        self._estop_watchdog_ns: int | None = None
        self._latest_thrust_ns: int | None = None
        self._latest_arming_ns = 0
        self._latest_landing_ns: int | None = None
        self._arming_start_ns: int | None = None
        self._tumble_since_ns: int | None = None
        self._now_ns = 0
        self.info = 0

    # ------------------------------------------------------------------ packets
    def receive(self, t_ns: int, port: int, channel: int, payload: bytes) -> Receipt | None:
        """Apply one packet at ``t_ns``; None for packets that are not the setpoint path's."""
        self._now_ns = t_ns
        if port == PORT_RPYT and channel == 0:
            if self._priority == PRIORITY_DISABLE:
                self._thrust_locked = True
            if len(payload) >= 14 and struct.unpack_from("<H", payload, 12)[0] == 0:
                self._thrust_locked = False
            sp = decode_rpyt(payload, thrust_locked=self._thrust_locked)
            self._set_setpoint(sp, PRIORITY_CRTP, t_ns)
            return Receipt(sp.kind, sp, [])
        if port == PORT_GENERIC and channel == 0:
            sp = decode_generic(payload)
            self._set_setpoint(sp, PRIORITY_CRTP, t_ns)
            return Receipt(sp.kind, sp, [])
        if port == PORT_GENERIC and channel == 1:
            if payload[:1] == b"\x00":
                self._priority = PRIORITY_HIGHLEVEL  # commanderRelaxPriority
                return Receipt("notify_setpoint_stop", None, [])
            return Receipt("meta_unknown", None, [])
        if port == PORT_HIGH_LEVEL:
            command = decode_high_level(payload)
            ret = self._high_level(command, t_ns)
            reply = bytes([0x80 | channel]) + payload[:3].ljust(3, b"\0") + bytes([ret & 0xFF])
            return Receipt(f"hl_{command.command}", None, [reply])
        if port == PORT_SUPERVISOR:
            return self._supervisor_packet(channel, payload)
        if port == PORT_PLATFORM and channel == 0:
            return self._platform_command(payload)
        return None

    def _supervisor_packet(self, channel: int, payload: bytes) -> Receipt:
        cmd = payload[0] if payload else -1
        if channel == 1:
            if cmd == 0x01:
                do_arm = payload[1:2] != b"\x00"
                success = self._request_arming(do_arm)
                reply = bytes([0x91, 0x81, success, self.armed])
                return Receipt(_arming_kind(do_arm, success), None, [reply])
            if cmd == 0x02:
                success = self._request_recovery()
                return Receipt(
                    "crash_recovery", None, [bytes([0x91, 0x82, success, not self.crashed])]
                )
            if cmd == 0x03:
                self._estop = True
                return Receipt("emergency_stop", None, [])
            if cmd == 0x04:
                self._estop_watchdog_ns = self._now_ns
                return Receipt("emergency_stop_watchdog", None, [])
            return Receipt("supervisor_unknown", None, [])
        if cmd == CMD_GET_STATE_BITFIELD:
            return Receipt("supervisor_info", None, [b"\x90\x8c" + struct.pack("<H", self.info)])
        if cmd in SUPERVISOR_INFO_BITS:
            value = (self.info >> SUPERVISOR_INFO_BITS[cmd]) & 1
            return Receipt("supervisor_info", None, [bytes([0x90, 0x80 | cmd, value])])
        return Receipt("supervisor_unknown", None, [])

    def _platform_command(self, payload: bytes) -> Receipt:
        cmd = payload[0] if payload else -1
        if cmd == 0x01:  # deprecated arming through the platform port
            if len(payload) < 2:  # no argument: refused, state reported
                return Receipt("arm_refused", None, [bytes([0xD0, 1, False, self.armed])])
            do_arm = payload[1] != 0
            success = self._request_arming(do_arm)
            reply = bytes([0xD0, 1, success, self.armed])
            return Receipt(_arming_kind(do_arm, success), None, [reply])
        if cmd == 0x02:
            success = self._request_recovery()
            return Receipt("crash_recovery", None, [bytes([0xD0, 2, success, not self.crashed])])
        if cmd == 0x03:
            return Receipt("user_notification", None, [b"\xd0"])
        return Receipt("platform_command", None, [b"\xd0" + payload])

    def _request_arming(self, do_arm: bool) -> bool:
        if do_arm == self.armed:
            return True
        if do_arm and self.state != State.PRE_FLIGHT_CHECKS_PASSED:
            return False
        self.armed = do_arm
        return True

    def _request_recovery(self) -> bool:
        if not self.crashed:
            return True
        if not self._tumbled:
            self.crashed = False
            return True
        return False

    def _set_setpoint(self, sp: Setpoint, priority: int, t_ns: int) -> None:
        if priority >= self._priority:
            self._slot, self._slot_ns, self._priority = sp, t_ns, priority
            if priority > PRIORITY_HIGHLEVEL:
                self._planner = Planner.IDLE  # crtpCommanderHighLevelStop

    # ------------------------------------------------------------- high level
    def _high_level(self, command: HighLevelCommand, t_ns: int) -> int:
        if command.command == "group_mask":
            self._group_mask = command.group_mask
            return 0
        if command.command == "unsupported":
            return 0
        in_group = command.group_mask == 0 or (command.group_mask & self._group_mask) != 0
        if command.command == "stop":
            if in_group:
                self._planner = Planner.IDLE
            return 0
        if self.state not in CAN_FLY:
            return EBUSY  # crtpCommanderBlock(!canFly)
        if not in_group:
            return 0
        takeoff = command.command == "takeoff"
        if takeoff and self._planner != Planner.IDLE:
            return 1
        if not takeoff and self._planner == Planner.LANDING:
            return 1
        x, y, z = self._hl_pos
        height = command.height_m + (z if command.relative else 0.0)
        if command.relative and not takeoff:
            height = z - command.height_m  # land: relative height points down
        duration_s = command.duration_s
        if command.by_velocity:
            velocity = (
                command.velocity_mps if command.velocity_mps > 0 else DEFAULT_TAKEOFF_VELOCITY_MPS
            )
            duration_s = abs(height - z) / velocity
        goal_yaw = self._hl_yaw_rad if command.use_current_yaw else command.yaw_rad
        self._trajectory = _Trajectory(
            t_ns,
            round(duration_s * 1e9),
            x,
            y,
            z,
            height,
            self._hl_yaw_rad,
            shortest_rad(self._hl_yaw_rad, goal_yaw),
        )
        self._planner = Planner.FLYING if takeoff else Planner.LANDING
        return 0

    def _planner_setpoint(self, t_ns: int, m: Measured) -> Setpoint | None:
        if self._planner in (Planner.IDLE, Planner.DISABLED) or self._trajectory is None:
            self._hl_pos = (m.x_m, m.y_m, m.z_m)
            self._hl_yaw_rad = math.radians(m.yaw_deg)
            return NULL_SETPOINT if self._planner == Planner.IDLE else None
        if self._planner == Planner.LANDING and self._trajectory.done(t_ns):
            self._planner = Planner.IDLE
        sp = self._trajectory.evaluate(t_ns)
        self._hl_pos = (sp.x_m, sp.y_m, sp.z_m)
        self._hl_yaw_rad = math.radians(sp.yaw_deg)
        return sp

    # ------------------------------------------------------------------ cycle
    def step(self, index: int, m: Measured) -> Control:
        """Stabilizer cycle ``index`` (at ``index · STEP_NS``) with the estimate ``m``."""
        t_ns = index * STEP_NS
        self._now_ns = t_ns
        can_fly = self.state in CAN_FLY
        if can_fly:
            hl = self._planner_setpoint(t_ns, m)
            if hl is not None:
                self._set_setpoint(hl, PRIORITY_HIGHLEVEL, t_ns)
        sp, sp_ns = (self._slot, self._slot_ns) if can_fly else (NULL_SETPOINT, 0)
        if index % SUPERVISOR_EVERY_STEPS == 0:
            self._supervise(t_ns, m, sp_ns)
        if self.state == State.WARNING_LEVEL_OUT:
            sp = sp.levelled()
        elif self.state not in MOTORS_ALLOWED:
            sp = NULL_SETPOINT
        motors_on = self.state in MOTORS_ALLOWED and sp.wants_thrust
        if motors_on:
            self._latest_thrust_ns = t_ns
        return Control(sp, motors_on, self.state, self.info)

    def _supervise(self, t_ns: int, m: Measured, sp_ns: int) -> None:
        c = Cond.RPM_AT_ARMING_VALID  # no DSHOT RPM check on a brushed Crazyflie
        if self.armed:
            c |= Cond.ARMED
        thrust_ns = self._latest_thrust_ns
        if thrust_ns is not None and t_ns - thrust_ns < IS_FLYING_HYSTERESIS_NS:
            c |= Cond.IS_FLYING
        if self._tumble_check(t_ns, m):
            c |= Cond.IS_TUMBLED
        age = t_ns - sp_ns
        if age > WDT_STABILIZE_NS:
            c |= Cond.WDT_WARNING
        if age > WDT_SHUTDOWN_NS:
            c |= Cond.WDT_TIMEOUT
        wd = self._estop_watchdog_ns
        if self._estop or (wd is not None and t_ns >= wd + ESTOP_WATCHDOG_NS):
            c |= Cond.EMERGENCY_STOP
        if self.crashed:
            c |= Cond.CRASHED
        if (
            self.state == State.READY_TO_FLY
            and t_ns - self._latest_arming_ns > PREFLIGHT_TIMEOUT_NS
        ):
            c |= Cond.PREFLIGHT_TIMEOUT
        landed = self._latest_landing_ns
        if landed is not None and t_ns - landed > LANDING_TIMEOUT_NS:
            c |= Cond.LANDING_TIMEOUT
        start = self._arming_start_ns
        if self.state == State.ARMING and start is not None and t_ns - start > SPINUP_TIMEOUT_NS:
            c |= Cond.SPINUP_TIMEOUT
        new = next_state(self.state, c)
        if new != self.state:
            self.state = new
            self._after_transition(t_ns)
        self._tumbled = bool(c & Cond.IS_TUMBLED)
        self.info = self._info_bits(t_ns)

    def _tumble_check(self, t_ns: int, m: Measured) -> bool:
        if m.free_fall:
            self._tumble_since_ns = None  # falling is fine: the clock restarts
        if m.acc_z_g < TILT_ACC_Z_G:
            if self._tumble_since_ns is None:
                self._tumble_since_ns = t_ns
            tumbling = t_ns - self._tumble_since_ns
            upside_down = m.acc_z_g < UPSIDE_DOWN_ACC_Z_G
            return (upside_down and tumbling > UPSIDE_DOWN_TIME_NS) or tumbling > TILT_TIME_NS
        self._tumble_since_ns = None
        return False

    def _after_transition(self, t_ns: int) -> None:
        state = self.state
        self._arming_start_ns = t_ns if state == State.ARMING else None
        if state == State.READY_TO_FLY:
            self._latest_arming_ns = t_ns
        if state == State.LANDED:
            self._latest_landing_ns = t_ns
        if state == State.CRASHED:
            self.crashed = True
        if state not in ARMED_STATES:
            self.armed = False
        if self.auto_arm and state == State.PRE_FLIGHT_CHECKS_PASSED:
            self.armed = True

    def _info_bits(self, t_ns: int) -> int:
        bits = 0
        if self.state == State.PRE_FLIGHT_CHECKS_PASSED:
            bits |= 0x0001
        if self.armed:
            bits |= 0x0002
        if self.auto_arm:
            bits |= 0x0004
        if self.state in CAN_FLY:
            bits |= 0x0008
        if self.state in IS_FLYING_STATES:
            bits |= 0x0010
        if self._tumbled:
            bits |= 0x0020
        if self.state == State.LOCKED:
            bits |= 0x0040
        if self.crashed:
            bits |= 0x0080
        if self._planner in (Planner.FLYING, Planner.LANDING):
            bits |= 0x0100
        if self._trajectory is None or self._trajectory.done(t_ns):
            bits |= 0x0200
        if self._planner == Planner.DISABLED:
            bits |= 0x0400
        return bits

    @property
    def slot(self) -> tuple[Setpoint, int, int]:
        """(setpoint, arrival ns, priority) in the commander's slot (for tests)."""
        return replace(self._slot), self._slot_ns, self._priority

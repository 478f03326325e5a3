"""Pure. The drone flown from the link: the STM32's flight control over first-order hover dynamics
from the cf2 PID defaults, stepped at 100 Hz; step ``k`` sees the packets that arrived before it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_stubs.commander import STEP_NS, Control, FlightControl, Measured, Receipt
from firmware_stubs.setpoints import NULL_SETPOINT, Mode, Setpoint
from firmware_stubs.supervisor import State
from firmware_stubs.world.flight import RACING_STEP_M, racing_line
from firmware_stubs.world.scenarios import FloorPlan
from firmware_stubs.world.world import SurfaceKind, Surfaces, clearance_m
from schemas.wire import YAW_RATE_FULL_STICK_DPS

G = 9.81
DT_S = STEP_NS * 1e-9
TAU_VELOCITY_S = 0.25
TAU_YAW_S = 0.17
TAU_VZ_S = 0.1
KP_Z = 2.0  # 1/s
KP_XY = 2.0  # 1/s (PID_POS_X_KP)
KP_YAW = 6.0  # 1/s
MAX_VZ_MPS = 1.0  # PID_POS_VEL_Z_MAX
MAX_VXY_MPS = 1.0  # PID_POS_VEL_X_MAX, for position setpoints
MAX_TILT_DEG = 20.0
MAX_ACCEL = G * math.tan(math.radians(MAX_TILT_DEG))
DRAG_PER_S = 0.35  # rotor drag when nothing controls the velocity
HOVER_THRUST = 36_000.0  # PID_VEL_THRUST_BASE
IDLE_THRUST = 20_000.0  # PID_VEL_THRUST_MIN: what a motor-on drone on the floor logs
DRONE_RADIUS_M = 0.1  # with props: closer than this to a surface is contact
FALLEN_Z_M = 0.02  # camera height of a drone lying on its back
START_BACK_M = 0.8  # the drone starts on the floor 0.8 m from the corridor's end wall
PEDESTRIAN_MAX_MPS = 2.0  # faster than any scenario's walkers (clearance look-ahead bound)


@dataclass(frozen=True, slots=True)
class HoverState:
    """The drone at one 10 ms step (what the STM32 logs, the camera is posed with, the truth)."""

    t_ns: int
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    vx_mps: float  # world frame
    vy_mps: float
    vz_mps: float
    yaw_rate_rps: float
    roll_deg: float
    pitch_deg: float
    thrust: float
    vbat_v: float
    motors_on: bool
    state: State
    info: int  # supervisor.info
    setpoint: Setpoint  # as the controller flies it (ctrltarget.*)
    upside_down: bool = False

    @property
    def yaw_rate_cmd_dps(self) -> float:
        """``ctrltarget.yaw``: the commanded yaw rate, deg/s, left positive."""
        return self.setpoint.yaw_rate_dps

    @property
    def stick(self) -> float:
        """The command as a normalised yaw axis (full stick = 90 deg/s), in [-1, 1]."""
        return max(-1.0, min(1.0, self.yaw_rate_cmd_dps / YAW_RATE_FULL_STICK_DPS))

    @property
    def speed_mps(self) -> float:
        """Forward speed (along the heading)."""
        return self.vx_mps * math.cos(self.yaw_rad) + self.vy_mps * math.sin(self.yaw_rad)

    @property
    def speed_cmd_mps(self) -> float:
        return self.setpoint.vx_mps


@dataclass(frozen=True, slots=True)
class FlightEvent:
    """Something the truth keeps: a crash, a supervisor state change, motors on/off."""

    t_ns: int
    kind: str  # "crash" | "state" | "motors" | "reboot"
    detail: str  # what was hit; "flying->landed"; "on"/"off"
    x_m: float
    y_m: float
    z_m: float
    speed_mps: float


@dataclass(frozen=True, slots=True)
class ReceivedPacket:
    """A setpoint-path packet as the STM32 got it (after the link's faults)."""

    t_ns: int
    port: int
    channel: int
    payload: bytes
    kind: str
    setpoint: Setpoint | None


@dataclass(slots=True)
class _Body:
    x: float
    y: float
    z: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    w: float = 0.0
    roll_deg: float = 0.0  # + = banked to accelerate left
    pitch_deg: float = 0.0  # + = tilted to accelerate forward
    tumbling: bool = False  # crashed: falls and lies upside down, whatever the motors do
    upside_down: bool = False


@dataclass(slots=True)
class _Log:
    received: list[ReceivedPacket] = field(default_factory=list)
    events: list[FlightEvent] = field(default_factory=list)
    late_packets: int = 0  # arrived after the step they belong to was computed (never expected)


def start_pose(plan: FloorPlan) -> tuple[float, float, float]:
    """(x, y, yaw) where both pilots start: on the racing line, 0.8 m from the end wall."""
    line = racing_line(plan, reverse=False)[0]
    start = int(START_BACK_M / RACING_STEP_M)
    yaw = float(np.arctan2(*(line[start + 5] - line[start])[::-1]))
    return float(line[start][0]), float(line[start][1]), yaw


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class RemoteFlight:
    """Steps flight control and body on demand; keeps every step for look-ups and the truth."""

    def __init__(
        self,
        plan: FloorPlan,
        rng: np.random.Generator,
        control: FlightControl,
        *,
        reboot_at_ns: int = -1,
    ) -> None:
        self.plan = plan
        self.control = control
        self._reboot_at_ns = reboot_at_ns  # the STM32 restarts: a fresh flight control
        self._rng = rng
        x, y, yaw = start_pose(plan)
        self._body = _Body(x, y, 0.0, yaw)
        self.history: list[HoverState] = []
        self.log = _Log()
        self._static: Surfaces | None = None if plan.world.pedestrians else plan.world.static
        self._clearance = (0.0, 0.0, 0, -1.0)  # (x, y, t_ns, metres) of the last exact check
        self._last = self._snapshot(0, Control(NULL_SETPOINT, False, control.state, 0), 0.0)
        self._initial = self._last

    # ----------------------------------------------------------------- queries
    def state_at(self, t_ns: int) -> HoverState:
        """The state at the last step at or before ``t_ns`` (steps on as needed)."""
        if t_ns < 0:
            return self._initial  # before the reset pulse: at rest where it starts
        index = t_ns // STEP_NS
        while len(self.history) <= index:
            self._step(len(self.history))
        return self.history[index]

    def receive(self, t_ns: int, port: int, channel: int, payload: bytes) -> Receipt | None:
        """A packet reaching the STM32 at ``t_ns``: steps up to it first, then applies it."""
        if t_ns >= 0:
            self.state_at(t_ns)
        if self.history and self.history[-1].t_ns > t_ns:
            self.log.late_packets += 1
        receipt = self.control.receive(t_ns, port, channel, payload)
        if receipt is not None:
            self.log.received.append(
                ReceivedPacket(t_ns, port, channel, bytes(payload), receipt.kind, receipt.setpoint)
            )
        return receipt

    # ---------------------------------------------------------------- stepping
    def _measured(self) -> Measured:
        b = self._body
        falling = b.z > 0.0 and (b.tumbling or not self._last.motors_on) and not self._resting()
        acc_z = -1.0 if b.upside_down else (0.0 if falling else 1.0)
        return Measured(b.x, b.y, b.z, b.vx, b.vy, b.vz, math.degrees(b.yaw), acc_z, falling)

    def _where(self) -> tuple[float, float, float, float]:
        b = self._body
        return b.x, b.y, b.z, math.sqrt(b.vx**2 + b.vy**2 + b.vz**2)

    def _resting(self) -> bool:
        b = self._body
        return b.z <= (FALLEN_Z_M if b.upside_down else 0.0) and b.vz == 0.0

    def _step(self, index: int) -> None:
        t_ns = index * STEP_NS
        before = self._last
        if 0 <= self._reboot_at_ns <= t_ns:
            self._reboot_at_ns = -1
            self.control = FlightControl(auto_arm=self.control.auto_arm)  # motors stop, disarmed
            self.log.events.append(FlightEvent(t_ns, "reboot", "stm32", *self._where()))
        ctrl = self.control.step(index, self._measured())
        b = self._body
        px, py = b.x, b.y
        if b.tumbling:
            ax, ay, az = self._tumble()
        elif ctrl.motors_on:
            ax, ay, az = self._fly(ctrl.setpoint)
        else:
            ax, ay, az = -DRAG_PER_S * b.vx, -DRAG_PER_S * b.vy, -G
            b.w += (0.0 - b.w) * DT_S / 0.5
        b.vx += ax * DT_S
        b.vy += ay * DT_S
        b.vz += az * DT_S
        b.x += b.vx * DT_S
        b.y += b.vy * DT_S
        b.z += b.vz * DT_S
        b.yaw = _wrap(b.yaw + b.w * DT_S)
        floor = FALLEN_Z_M if b.upside_down else 0.0
        if b.z <= floor:
            b.z = floor
            b.vz = max(0.0, b.vz)
            if b.vz == 0.0:  # on the floor: nothing slides or turns
                b.vx = b.vy = b.w = 0.0
                if b.tumbling:
                    b.upside_down = True
                    b.z = FALLEN_Z_M
        if not b.tumbling:
            self._contact(t_ns, px, py)
        state = self._snapshot(t_ns, ctrl, az)
        self._note_changes(before, state)
        self._last = state
        self.history.append(state)

    def _fly(self, sp: Setpoint) -> tuple[float, float, float]:
        b = self._body
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        if sp.mode_x != Mode.DISABLE or sp.mode_y != Mode.DISABLE:
            if sp.mode_x == Mode.ABS:
                tx = sp.vx_mps + KP_XY * (sp.x_m - b.x)
                ty = sp.vy_mps + KP_XY * (sp.y_m - b.y)
                norm = math.hypot(tx, ty)
                if norm > MAX_VXY_MPS:
                    tx, ty = tx * MAX_VXY_MPS / norm, ty * MAX_VXY_MPS / norm
            elif sp.velocity_body:
                tx, ty = c * sp.vx_mps - s * sp.vy_mps, s * sp.vx_mps + c * sp.vy_mps
            else:
                tx, ty = sp.vx_mps, sp.vy_mps
            ax, ay = (tx - b.vx) / TAU_VELOCITY_S, (ty - b.vy) / TAU_VELOCITY_S
            norm = math.hypot(ax, ay)
            if norm > MAX_ACCEL:
                ax, ay = ax * MAX_ACCEL / norm, ay * MAX_ACCEL / norm
            fwd, left = c * ax + s * ay, -s * ax + c * ay
            b.pitch_deg = math.degrees(math.atan(fwd / G))
            b.roll_deg = math.degrees(math.atan(left / G))
        else:
            # attitude: the firmware's pitch is minus cflib's (forward positive), roll right
            b.pitch_deg = max(-30.0, min(30.0, -sp.pitch_deg))
            b.roll_deg = max(-30.0, min(30.0, -sp.roll_deg))
            fwd = G * math.tan(math.radians(b.pitch_deg))
            left = G * math.tan(math.radians(b.roll_deg))
            ax = c * fwd - s * left - DRAG_PER_S * b.vx
            ay = s * fwd + c * left - DRAG_PER_S * b.vy
        if sp.mode_z == Mode.DISABLE:
            az = G * (sp.thrust / HOVER_THRUST - 1.0) - DRAG_PER_S * b.vz
        else:
            tz = sp.vz_mps + (KP_Z * (sp.z_m - b.z) if sp.mode_z == Mode.ABS else 0.0)
            az = (max(-MAX_VZ_MPS, min(MAX_VZ_MPS, tz)) - b.vz) / TAU_VZ_S
        if sp.mode_yaw == Mode.VELOCITY:
            w_target = math.radians(sp.yaw_rate_dps)
        elif sp.mode_yaw == Mode.ABS:
            w_target = KP_YAW * _wrap(math.radians(sp.yaw_deg) - b.yaw)
        else:
            w_target = 0.0
        if b.z <= 0.0 and az <= 0.0:
            b.pitch_deg = b.roll_deg = 0.0
            return 0.0, 0.0, 0.0  # on the floor and not lifting: the motors only spin
        b.w += (w_target - b.w) * DT_S / TAU_YAW_S
        return ax, ay, az

    def _tumble(self) -> tuple[float, float, float]:
        b = self._body
        b.vx = b.vy = 0.0
        b.w += (0.0 - b.w) * DT_S / 0.1
        return 0.0, 0.0, (0.0 if self._resting() else -G)

    def _contact(self, t_ns: int, px: float, py: float) -> None:
        b = self._body
        world = self.plan.world
        hit = ""
        if b.z > 0.0 and self._clearance_below(t_ns, DRONE_RADIUS_M):
            hit = self._nearest_kind(self._surfaces(t_ns), b.x, b.y)
        elif not world.outdoor and b.z > world.ceiling_m - 0.05:
            hit = "ceiling"
        if not hit:
            return
        speed = math.sqrt(b.vx**2 + b.vy**2 + b.vz**2)
        self.log.events.append(FlightEvent(t_ns, "crash", hit, b.x, b.y, b.z, speed))
        b.x, b.y = px, py  # it stops where it touched
        b.vx = b.vy = b.vz = 0.0
        b.tumbling = True

    def _surfaces(self, t_ns: int) -> Surfaces:
        return self._static if self._static is not None else self.plan.world.surfaces_at(t_ns)

    def _clearance_below(self, t_ns: int, limit_m: float) -> bool:
        """Whether the nearest surface is closer than ``limit_m``. Exact, but recomputed only
        when it could have changed enough: since the last check the drone moved ``d`` and a
        pedestrian at most ``PEDESTRIAN_MAX_MPS`` · elapsed."""
        b = self._body
        x, y, t0, known = self._clearance
        people = 0.0 if self._static is not None else PEDESTRIAN_MAX_MPS * (t_ns - t0) * 1e-9
        if known - math.hypot(b.x - x, b.y - y) - people > limit_m:
            return False
        metres = clearance_m(self._surfaces(t_ns), b.x, b.y)
        self._clearance = (b.x, b.y, t_ns, metres)
        return metres < limit_m

    @staticmethod
    def _nearest_kind(surfaces: Surfaces, x: float, y: float) -> str:
        a, e = surfaces.segments[:, :2], surfaces.segments[:, 2:] - surfaces.segments[:, :2]
        p = np.array([x, y])
        u = np.clip(((p - a) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-12), 0, 1)
        d = np.hypot(*(a + u[:, None] * e - p).T)
        return SurfaceKind(int(surfaces.kind[int(np.argmin(d))])).name.lower()

    def _snapshot(self, t_ns: int, ctrl: Control, az: float) -> HoverState:
        b = self._body
        if not ctrl.motors_on or b.tumbling:
            b.pitch_deg = b.roll_deg = 0.0
        if not ctrl.motors_on:
            thrust = 0.0
        elif ctrl.setpoint.mode_z == Mode.DISABLE:
            thrust = ctrl.setpoint.thrust
        elif b.z <= 0.0:
            thrust = IDLE_THRUST
        else:
            tilt = math.cos(math.radians(max(abs(b.pitch_deg), abs(b.roll_deg))))
            thrust = min(60_000.0, max(IDLE_THRUST, HOVER_THRUST * (1.0 + az / G) / tilt))
        vbat = 4.15 - 0.0012 * (t_ns * 1e-9) + float(self._rng.normal(0.0, 0.004))
        return HoverState(
            t_ns=t_ns,
            x_m=b.x,
            y_m=b.y,
            z_m=b.z,
            yaw_rad=b.yaw,
            vx_mps=b.vx,
            vy_mps=b.vy,
            vz_mps=b.vz,
            yaw_rate_rps=b.w,
            roll_deg=b.roll_deg,
            pitch_deg=b.pitch_deg,
            thrust=thrust,
            vbat_v=vbat,
            motors_on=ctrl.motors_on,
            state=ctrl.state,
            info=ctrl.info,
            setpoint=ctrl.setpoint,
            upside_down=b.upside_down,
        )

    def _note_changes(self, before: HoverState, now: HoverState) -> None:
        def event(kind: str, detail: str) -> FlightEvent:
            return FlightEvent(now.t_ns, kind, detail, now.x_m, now.y_m, now.z_m, now.speed_mps)

        if now.state != before.state:
            name = f"{before.state.name.lower()}->{now.state.name.lower()}"
            self.log.events.append(event("state", name))
        if now.motors_on != before.motors_on:
            self.log.events.append(event("motors", "on" if now.motors_on else "off"))

"""The STM32's flight control: cflib's own encoders against our decoders, the supervisor, replay."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest

from firmware_stubs.commander import STEP_NS, FlightControl, Measured
from firmware_stubs.setpoints import Mode, decode_generic, decode_high_level, decode_rpyt
from firmware_stubs.supervisor import State
from firmware_stubs.world.drone import spawn_streams
from firmware_stubs.world.hover import RemoteFlight
from firmware_stubs.world.scenarios import build_floor_plan

MS = 1_000_000
AT_REST = Measured(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, False)


class _FakeCf:
    """Just enough of a ``Crazyflie`` for cflib's Commander / HighLevelCommander to send."""

    def __init__(self) -> None:
        self.sent: list[Any] = []
        self.platform = self

    def get_protocol_version(self) -> int:
        return 12  # what the emulator reports (crtp.h)

    def send_packet(self, pk: Any) -> None:
        self.sent.append(pk)


def _cflib_packet(call: str, *args: Any) -> tuple[int, int, bytes]:
    from cflib.crazyflie.commander import Commander
    from cflib.crazyflie.high_level_commander import HighLevelCommander

    cf = _FakeCf()
    target = HighLevelCommander(cf) if call.startswith("hl_") else Commander(cf)
    getattr(target, call.removeprefix("hl_"))(*args)
    (pk,) = cf.sent
    return pk.port, pk.channel, bytes(pk.data)


def f32(x: float) -> float:
    return float(np.float32(x))


def test_cflib_hover_setpoint_decodes_to_what_was_sent() -> None:
    port, channel, data = _cflib_packet("send_hover_setpoint", 0.25, -0.1, 33.3, 0.45)
    assert (port, channel, data[0]) == (7, 0, 10)
    sp = decode_generic(data)
    assert sp.kind == "hover" and sp.velocity_body
    assert (sp.vx_mps, sp.vy_mps, sp.yaw_rate_dps, sp.z_m) == (
        f32(0.25),
        f32(-0.1),
        f32(33.3),
        f32(0.45),
    )
    assert (sp.mode_x, sp.mode_z, sp.mode_yaw) == (Mode.VELOCITY, Mode.ABS, Mode.VELOCITY)


def test_cflib_legacy_setpoint_negates_yaw_and_pitch() -> None:
    port, channel, data = _cflib_packet("send_setpoint", 2.0, 3.0, 30.0, 40000)
    assert (port, channel) == (3, 0)
    sp = decode_rpyt(data, thrust_locked=False)
    # cflib packs -pitch; the firmware negates the yaw rate: a right stick logs negative
    assert (sp.roll_deg, sp.pitch_deg, sp.yaw_rate_dps, sp.thrust) == (2.0, -3.0, -30.0, 40000)
    assert decode_rpyt(data, thrust_locked=True).thrust == 0.0


def test_cflib_stop_and_notify_stop() -> None:
    port, channel, data = _cflib_packet("send_stop_setpoint")
    assert (port, channel, data) == (7, 0, b"\x00")
    assert not decode_generic(data).wants_thrust
    port, channel, data = _cflib_packet("send_notify_setpoint_stop")
    assert (port, channel, data[:1]) == (7, 1, b"\x00")


def test_cflib_high_level_takeoff_and_land() -> None:
    port, _channel, data = _cflib_packet("hl_takeoff", 0.5, 2.0)
    assert port == 8
    cmd = decode_high_level(data)
    assert (cmd.command, cmd.height_m, cmd.duration_s, cmd.use_current_yaw) == (
        "takeoff",
        0.5,
        2.0,
        False,
    )
    cmd = decode_high_level(_cflib_packet("hl_land", 0.0, 1.5, 0, None)[2])
    assert (cmd.command, cmd.height_m, cmd.duration_s, cmd.use_current_yaw) == (
        "land",
        0.0,
        1.5,
        True,
    )


def _state(control: FlightControl) -> State:
    return control.state  # (a call: mypy would keep the narrowing of an earlier assert)


def _run(control: FlightControl, until_ms: int, start_ms: int = 0) -> None:
    for k in range(start_ms * MS // STEP_NS, until_ms * MS // STEP_NS):
        control.step(k, AT_REST)


def test_arming_is_refused_before_the_preflight_checks_and_taken_after() -> None:
    control = FlightControl()
    receipt = control.receive(0, 9, 1, b"\x01\x01")
    assert receipt is not None and receipt.replies == [b"\x91\x81\x00\x00"]  # not yet
    _run(control, 100)
    assert control.info & 0x01  # can be armed
    assert _state(control) == State.PRE_FLIGHT_CHECKS_PASSED
    receipt = control.receive(100 * MS, 9, 1, b"\x01\x01")
    assert receipt is not None and receipt.replies == [b"\x91\x81\x01\x01"]
    _run(control, 200, 100)
    assert _state(control) == State.READY_TO_FLY and control.info & 0x0A == 0x0A


def test_setpoints_before_arming_do_nothing_and_thrust_unlocks_on_zero() -> None:
    control = FlightControl()
    control.receive(0, 7, 0, struct.pack("<Bffff", 10, 0.0, 0.0, 0.0, 0.4))
    _run(control, 100)
    out = control.step(10, AT_REST)
    assert not out.motors_on and out.setpoint.kind == "null"
    control.receive(100 * MS, 9, 1, b"\x01\x01")
    _run(control, 200, 100)
    rpyt = struct.pack("<fffH", 0.0, 0.0, 0.0, 40000)
    control.receive(200 * MS, 3, 0, rpyt)
    assert not control.step(21, AT_REST).motors_on  # thrust locked from boot...
    control.receive(210 * MS, 3, 0, struct.pack("<fffH", 0.0, 0.0, 0.0, 0))
    control.receive(215 * MS, 3, 0, rpyt)
    assert control.step(22, AT_REST).motors_on  # ...until one packet with thrust 0
    assert control.slot[0].thrust == 40000


def test_emergency_stop_locks_for_good() -> None:
    control = FlightControl()
    _run(control, 100)
    control.receive(100 * MS, 9, 1, b"\x03")
    _run(control, 300, 100)
    assert control.state == State.LOCKED and control.info & 0x40
    receipt = control.receive(300 * MS, 9, 1, b"\x01\x01")
    assert receipt is not None and receipt.replies == [b"\x91\x81\x00\x00"]


def _flight() -> RemoteFlight:
    streams = spawn_streams("u-turn", 5)
    plan = build_floor_plan("u-turn", streams.plan)
    return RemoteFlight(plan, streams.flight, FlightControl())


def _packets(seed: int) -> list[tuple[int, int, int, bytes]]:
    """Arm, then jittered 100 Hz hover setpoints with random yaw rates, then silence."""
    rng = np.random.default_rng(seed)
    out = [(150 * MS, 9, 1, b"\x01\x01")]
    t = 300 * MS
    yaw = 0.0
    while t < 4000 * MS:
        if rng.random() < 0.05:
            yaw = float(rng.uniform(-90, 90))
        z = min(0.5, (t - 300 * MS) / 2e9)
        out.append((t, 7, 0, struct.pack("<Bffff", 10, 0.2, 0.0, yaw, z)))
        t += int(rng.integers(5, 15)) * MS
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_flight_is_a_function_of_its_packets_whoever_asks_when(seed: int) -> None:
    packets = _packets(seed)
    a, b = _flight(), _flight()
    rng = np.random.default_rng(100 + seed)
    for t, port, channel, payload in packets:
        a.receive(t, port, channel, payload)
        # b is also asked for states in between (as log packets and frames ask), never ahead
        for ask in sorted(rng.integers(max(0, t - 50 * MS), t + 1, size=3)):
            b.state_at(int(ask))
        b.receive(t, port, channel, payload)
    end = 6000 * MS
    assert a.state_at(end) == b.state_at(end)
    assert a.history == b.history and a.log.events == b.log.events
    assert a.log.late_packets == b.log.late_packets == 0


def test_an_stm32_reboot_mid_flight_drops_the_drone_and_disarms_it() -> None:
    streams = spawn_streams("corridor-straight", 0)
    plan = build_floor_plan("corridor-straight", streams.plan)
    flight = RemoteFlight(plan, streams.flight, FlightControl(), reboot_at_ns=3000 * MS)
    flight.receive(150 * MS, 9, 1, b"\x01\x01")
    for t in range(300, 4000, 10):
        flight.receive(t * MS, 7, 0, struct.pack("<Bffff", 10, 0.0, 0.0, 0.0, 0.4))
    assert flight.state_at(2990 * MS).z_m == pytest.approx(0.4, abs=0.01)
    after = flight.state_at(4000 * MS)
    assert not after.motors_on and after.z_m == 0.0 and not flight.control.armed
    assert [e.t_ns for e in flight.log.events if e.kind == "reboot"] == [3000 * MS]


def test_a_drone_on_its_back_sees_the_same_scene_turned_over() -> None:
    from firmware_stubs.world.camera import Camera, Pose

    streams = spawn_streams("u-turn", 0)
    plan = build_floor_plan("u-turn", streams.plan)
    upright, fallen = Camera(plan.world, 7), Camera(plan.world, 7)
    pose = Pose(1.0, 0.0, 0.02, 0.3, 0.0)
    a = upright.capture(pose, 0, 0).image
    b = fallen.capture(Pose(1.0, 0.0, 0.02, 0.3, 0.0, upside_down=True), 0, 0).image
    assert np.array_equal(b, a[::-1, ::-1]) and not np.array_equal(a, b)

"""Real cflib drives ``emulate --pilot remote``: arming, hover, watchdog, kill, crash (truth)."""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pandas as pd
import pytest

from firmware_stubs.commander import STEP_NS, SUPERVISOR_EVERY_STEPS
from tests.firmware_stubs.conftest import RunningEmulator

pytestmark = pytest.mark.slow

SUPERVISOR_PERIOD_NS = STEP_NS * SUPERVISOR_EVERY_STEPS  # 40 ms: the watchdog's resolution


@contextmanager
def connected(uri: str) -> Iterator[Any]:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(uri, cf=Crazyflie())
    opened = threading.Event()

    def run() -> None:
        scf.open_link()
        opened.set()

    threading.Thread(target=run, daemon=True).start()
    assert opened.wait(20.0), "open_link did not return"
    try:
        yield scf.cf
    finally:
        scf.close_link()


def send_every(period_s: float, until_s: float, send: Callable[[float], None]) -> None:
    """Call ``send(t)`` every ``period_s`` of wall time (t since the start) until ``until_s``."""
    t0 = time.monotonic()
    k = 0
    while (t := time.monotonic() - t0) < until_s:
        send(t)
        k += 1
        time.sleep(max(0.0, t0 + k * period_s - time.monotonic()))


def _info(cf: Any) -> int:
    """supervisor.info over the 9/0 bitfield request (cflib gives up after 0.2 s: retry)."""
    deadline = time.monotonic() + 5.0
    while (bits := int(cf.supervisor.read_bitfield())) == 0 and time.monotonic() < deadline:
        time.sleep(0.15)  # past cflib's 0.1 s cache
    return bits


def _arm(cf: Any) -> None:
    """Arm, and again until armed: a request before the supervisor's pre-flight checks have
    passed (the first 40 ms after the emulated boot; seconds on a real drone) is refused."""
    for _ in range(20):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            cf.platform.send_arming_request(True)  # the call; cflib forwards it (port 9)
        time.sleep(0.1)
        if _info(cf) & 0x02:
            return
    raise AssertionError("the drone did not arm")


def take_off(cf: Any, height_m: float = 0.4, seconds: float = 2.0) -> None:
    _arm(cf)
    time.sleep(0.1)  # arming -> ready to fly: two supervisor cycles
    send_every(0.01, seconds, lambda t: cf.commander.send_hover_setpoint(0, 0, 0, height_m))


def _truth(emu: RunningEmulator) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    return (
        pd.read_parquet(emu.truth / "trajectory.parquet"),
        pd.read_parquet(emu.truth / "setpoints.parquet"),
        pd.read_parquet(emu.truth / "events.parquet"),
    )


def test_on_the_floor_until_armed_then_hovers_and_turns_as_commanded(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--pilot", "remote", "--scenario", "corridor-straight")
    with connected(emu.radio_uri) as cf:
        # not armed: hover setpoints do nothing
        send_every(0.01, 0.5, lambda t: cf.commander.send_hover_setpoint(0, 0, 0, 0.4))
        assert not _info(cf) & 0x02  # not armed
        take_off(cf)
        assert _info(cf) & 0x12 == 0x12  # armed and flying
        send_every(0.01, 2.0, lambda t: cf.commander.send_hover_setpoint(0.3, 0, 30.0, 0.4))
        send_every(0.01, 0.3, lambda t: cf.commander.send_stop_setpoint())
    assert emu.stop() == 0
    traj, setpoints, _events = _truth(emu)
    hovers = setpoints[setpoints["kind"] == "hover"]
    first_armed = setpoints[setpoints["kind"] == "arm"]["t_ns"].iloc[0]  # the one that took
    before = traj[traj["t_ns"] < first_armed]
    assert len(before) > 20 and not before["motors_on"].any() and (before["z_m"] == 0).all()
    assert len(hovers) > 300
    turning = hovers[hovers["yaw_rate_dps"] == 30.0]
    t_turn = int(turning["t_ns"].iloc[0])
    during = traj[(traj["t_ns"] > t_turn + 1_000_000_000) & (traj["t_ns"] < t_turn + 1_900_000_000)]
    # the logged command is the pilot's, and the drone follows it (first order, τ 0.17 s)
    assert (during["sp_yaw_rate_dps"] == 30.0).all()
    assert np.degrees(during["yaw_rate_rps"].to_numpy()) == pytest.approx(30.0, abs=0.5)
    assert during["z_m"].to_numpy() == pytest.approx(0.4, abs=0.02)
    speed = np.hypot(during["vx_mps"].to_numpy(), during["vy_mps"].to_numpy())
    assert speed == pytest.approx(0.3, abs=0.03)


def test_watchdog_levels_at_half_a_second_and_cuts_the_motors_at_two(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--pilot", "remote", "--scenario", "corridor-straight")
    with connected(emu.radio_uri) as cf:
        take_off(cf)
        send_every(0.01, 1.0, lambda t: cf.commander.send_hover_setpoint(0.2, 0, 20.0, 0.4))
        time.sleep(3.0)  # silent: no setpoint at all (close_link's zero setpoint comes later)
        assert _info(cf) & 0x40  # locked
    assert emu.stop() == 0
    traj, setpoints, events = _truth(emu)
    last = int(setpoints[setpoints["kind"] == "hover"]["t_ns"].max())
    level = traj[traj["state"] == "warning_level_out"]["t_ns"].min()
    off = traj[(traj["t_ns"] > last) & ~traj["motors_on"]]["t_ns"].min()
    # firmware: age > 500 ms (> 2000 ms) at the next 25 Hz supervisor cycle
    assert 0 < level - (last + 500_000_000) <= SUPERVISOR_PERIOD_NS
    assert 0 < off - (last + 2_000_000_000) <= SUPERVISOR_PERIOD_NS
    levelled = traj[(traj["t_ns"] >= level) & (traj["t_ns"] < off)]
    assert (levelled["sp_yaw_rate_dps"] == 0).all()
    assert (levelled["roll_deg"] == 0).all() and (levelled["pitch_deg"] == 0).all()
    assert levelled["z_m"].to_numpy() == pytest.approx(0.4, abs=0.03)  # z is kept
    assert traj["state"].iloc[-1] == "locked"
    assert "flying->warning_level_out" in set(events["detail"])


def test_kill_cuts_the_motors_within_100_ms(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--pilot", "remote", "--scenario", "corridor-straight")
    with connected(emu.radio_uri) as cf:
        take_off(cf)
        cf.commander.send_stop_setpoint()
        time.sleep(0.5)
    assert emu.stop() == 0
    traj, setpoints, _events = _truth(emu)
    kill = int(setpoints[setpoints["kind"] == "stop"]["t_ns"].iloc[0])
    off = traj[(traj["t_ns"] > kill) & ~traj["motors_on"]]["t_ns"].min()
    assert 0 < off - kill <= 100_000_000
    assert traj[traj["t_ns"] > kill + 500_000_000]["z_m"].max() == 0.0  # it dropped


def test_flying_into_a_wall_is_a_crash(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--pilot", "remote", "--scenario", "corridor-straight")
    with connected(emu.radio_uri) as cf:
        take_off(cf)
        # sideways into the corridor's wall, and keep pushing
        send_every(0.01, 4.0, lambda t: cf.commander.send_hover_setpoint(0, 0.8, 0, 0.4))
        assert _info(cf) & 0x80  # crashed
    assert emu.stop() == 0
    traj, _setpoints, events = _truth(emu)
    crash = events[events["kind"] == "crash"]
    assert len(crash) == 1 and crash["detail"].iloc[0] == "wall"
    after = traj[traj["t_ns"] > int(crash["t_ns"].iloc[0]) + 1_000_000_000]
    assert not after["motors_on"].any() and after["upside_down"].all()
    assert (after["state"] == "crashed").all() and (after["info"] & 0x80).all()


def test_high_level_take_off_and_land(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--pilot", "remote", "--scenario", "corridor-straight")
    with connected(emu.radio_uri) as cf:
        _arm(cf)
        time.sleep(0.1)
        cf.high_level_commander.takeoff(0.5, 2.0, yaw=None)
        time.sleep(3.0)
        cf.high_level_commander.land(0.0, 2.0, yaw=None)
        time.sleep(3.0)
    assert emu.stop() == 0
    traj, setpoints, _events = _truth(emu)
    t_up = int(setpoints[setpoints["kind"] == "hl_takeoff"]["t_ns"].iloc[0])
    t_down = int(setpoints[setpoints["kind"] == "hl_land"]["t_ns"].iloc[0])
    hover = traj[(traj["t_ns"] > t_up + 2_500_000_000) & (traj["t_ns"] < t_down)]
    assert hover["z_m"].to_numpy() == pytest.approx(0.5, abs=0.02)
    assert (hover["sp_kind"] == "high_level").all() and hover["motors_on"].all()
    ramp = traj[(traj["t_ns"] > t_up) & (traj["t_ns"] < t_up + 2_000_000_000)]["sp_z_m"]
    assert (np.diff(ramp.to_numpy()) >= -1e-9).all()  # the planner's smooth ramp up
    landed = traj[traj["t_ns"] > t_down + 2_300_000_000]
    assert len(landed) > 20 and not landed["motors_on"].any()  # a finished landing: idle
    assert landed["z_m"].max() < 0.01

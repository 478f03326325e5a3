"""Pure. One emulated Crazyflie 2.1 + AI-deck in one world (flight, ToF, camera, GPIO clock) that
both MCUs observe; each part draws from its own RNG stream spawned from ``(scenario, seed)``."""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from firmware_stubs.clock import ClockConfig, TickClock
from firmware_stubs.commander import FlightControl
from firmware_stubs.faults import Faults
from firmware_stubs.world.camera import Camera, Pose
from firmware_stubs.world.flight import Flight
from firmware_stubs.world.hover import HoverState, RemoteFlight
from firmware_stubs.world.scenarios import FloorPlan, build_floor_plan
from firmware_stubs.world.tof import Tof
from firmware_stubs.world.world import range_ahead_m

SCRIPTED_INFO = 0x021A  # supervisor.info: armed, can fly, flying, high-level trajectory finished


@dataclass(frozen=True, slots=True)
class Streams:
    """Independent RNG streams of one emulator run."""

    plan: np.random.Generator
    flight: np.random.Generator
    clock: np.random.Generator
    gap8: np.random.Generator
    radio: np.random.Generator
    link: np.random.Generator  # TCP-side faults
    uplink: np.random.Generator  # setpoint-path faults (host -> STM32)
    tof_seed: int
    camera_seed: int


def spawn_streams(scenario: str, seed: int) -> Streams:
    """The RNG streams for ``(scenario, seed)``: same inputs, same streams, on any machine."""
    root = np.random.SeedSequence([seed, zlib.crc32(scenario.encode())])
    children = root.spawn(9)  # a 9th child leaves the first 8 as they were
    gens = [np.random.default_rng(c) for c in children[:5]]
    return Streams(
        plan=gens[0],
        flight=gens[1],
        clock=gens[2],
        gap8=gens[3],
        radio=gens[4],
        link=np.random.default_rng(children[7]),
        uplink=np.random.default_rng(children[8]),
        tof_seed=int(children[5].generate_state(1)[0]),
        camera_seed=int(children[6].generate_state(1)[0]),
    )


class Drone:
    """The emulated hardware's physical side (no I/O)."""

    def __init__(self, scenario: str, seed: int, faults: Faults, *, remote: bool = False) -> None:
        self.scenario = scenario
        self.seed = seed
        self.streams = spawn_streams(scenario, seed)
        self.plan: FloorPlan = build_floor_plan(scenario, self.streams.plan)
        # scripted: the built-in pilot flies; remote: only the link's setpoints do
        self.flight: Flight | RemoteFlight = (
            RemoteFlight(
                self.plan,
                self.streams.flight,
                FlightControl(),
                reboot_at_ns=round(faults.stm32_reboot_s * 1e9)
                if faults.stm32_reboot_s >= 0
                else -1,
            )
            if remote
            else Flight(self.plan, self.streams.flight)
        )
        self.tof = Tof(self._true_range_m, self.streams.tof_seed)
        self.camera = Camera(self.plan.world, self.streams.camera_seed)
        self.faults = faults
        self.clock = TickClock(
            ClockConfig(
                drift_ppm=faults.drift_ppm,
                rearm_jitter_mean_ns=int(faults.rearm_jitter_us * 1000),
                start_tick=faults.tick_start,
                stm32_offset=faults.stm32_tick_offset,
                stm32_lost_ticks_ns=int(faults.stm32_lost_ticks_s * 1e9)
                if faults.stm32_lost_ticks_s >= 0
                else -1,
            ),
            self.streams.clock,
        )
        self._last_values: tuple[int, dict[str, float]] | None = None
        for reboot_s in (faults.stm32_reboot_s, faults.stm32_reboot_again_s):
            if reboot_s >= 0:
                reboot_ns = int(reboot_s * 1e9)
                self.clock.stm32_reboot(reboot_ns, reboot_ns + faults.stm32_resync_ms * 1_000_000)

    def _true_range_m(self, t_ns: int) -> float:
        s = self.flight.state_at(t_ns)
        return range_ahead_m(self.plan.world, s.x_m, s.y_m, s.yaw_rad, t_ns)

    def pose_at(self, t_ns: int) -> Pose:
        s = self.flight.state_at(t_ns)
        upside_down = isinstance(s, HoverState) and s.upside_down
        return Pose(s.x_m, s.y_m, s.z_m, s.yaw_rad, s.yaw_rate_rps, upside_down)

    def capture_lead_ns(self) -> int:
        """How long after a capture's start the GAP8 may take it: a remote flight is only known
        up to now, so a frame is rendered once its mid-exposure has passed."""
        if isinstance(self.flight, RemoteFlight):
            return self.camera.next_exposure_ns() // 2
        return 0

    def log_values(self, t_ns: int) -> dict[str, float]:
        """Every log TOC variable at ``t_ns`` (the STM32's view: held ToF, estimated state)."""
        if self._last_values is not None and self._last_values[0] == t_ns:
            return self._last_values[1]  # blocks due at the same time share one sample
        s = self.flight.state_at(t_ns)
        tof = self.tof.reading_at(t_ns)
        yaw_deg = math.degrees(s.yaw_rad)
        values = {
            "range.front": tof.range_mm,
            "mRange.rangeStatusFront": tof.status,
            "controller.yawRate": math.degrees(s.yaw_rate_rps),
            "ctrltarget.yaw": s.yaw_rate_cmd_dps,
            "stateEstimateZ.rateYaw": s.yaw_rate_rps * 1000.0,
            "stateEstimate.x": s.x_m,
            "stateEstimate.y": s.y_m,
            "stateEstimate.z": s.z_m,
            "stateEstimate.yaw": yaw_deg,
            "pm.vbat": s.vbat_v,
            "stabilizer.roll": s.roll_deg,
            "stabilizer.pitch": s.pitch_deg,
            "stabilizer.yaw": yaw_deg,
            "stabilizer.thrust": s.thrust,
        }
        if isinstance(s, HoverState):
            sp = s.setpoint
            values["supervisor.info"] = s.info
            values["ctrltarget.vx"], values["ctrltarget.vy"] = sp.vx_mps, sp.vy_mps
            values["ctrltarget.z"] = sp.z_m
            values["stateEstimate.vx"], values["stateEstimate.vy"] = s.vx_mps, s.vy_mps
            values["stateEstimate.vz"] = s.vz_mps
        else:  # the scripted pilot: armed and flying hover setpoints, planner idle
            values["supervisor.info"] = SCRIPTED_INFO
            values["ctrltarget.vx"], values["ctrltarget.vy"] = s.speed_cmd_mps, 0.0
            values["ctrltarget.z"] = self.plan.characteristics.height_m
            values["stateEstimate.vx"] = s.speed_mps * math.cos(s.yaw_rad)
            values["stateEstimate.vy"] = s.speed_mps * math.sin(s.yaw_rad)
            values["stateEstimate.vz"] = 0.0
        self._last_values = (t_ns, values)
        return values

    def stm32_tick(self, t_ns: int) -> int:
        """The STM32's counter: it counts the GAP8's GPIO edges, so it stays 0 when the GAP8
        never synchronised (``sync_missed``) and stops when the GAP8 alone reset."""
        if self.faults.sync_missed:
            return 0
        reset_s = self.faults.gap8_reset_s
        if reset_s >= 0:
            t_ns = min(t_ns, int(reset_s * 1e9))
        return self.clock.stm32_tick_at(t_ns)

    def stm32_epoch(self, t_ns: int) -> int:
        return self.clock.stm32_epoch_at(t_ns)

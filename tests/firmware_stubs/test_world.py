"""Pure parts of the emulator: world geometry, scenarios, pilot, clock, faults, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from dronet_collect.cli import app
from firmware_stubs.clock import ClockConfig, TickClock
from firmware_stubs.errors import EmulatorError
from firmware_stubs.faults import Faults, parse_faults
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.world.drone import Drone
from firmware_stubs.world.flight import DEAD_ZONE, apply_dead_zone
from firmware_stubs.world.paths import arc_lengths
from firmware_stubs.world.scenarios import SCENARIOS, build_floor_plan
from firmware_stubs.world.world import SurfaceKind, Surfaces, cast_rays
from schemas.acquisition import Behaviour, Light, Obstacles, PathKind, Scenario
from schemas.wire import NinaOrder


def test_ray_cast_worked_example() -> None:
    wall = Surfaces(
        np.array([[2.0, -1.0, 2.0, 1.0]]),
        np.array([2.7]),
        np.array([int(SurfaceKind.WALL)]),
        np.array([0.7]),
        np.array([0]),
    )
    hits = cast_rays((0.0, 0.0), np.array([0.0, np.arctan2(0.5, 2.0), np.pi]), wall, k=2)
    assert hits.distance_m[0, 0] == pytest.approx(2.0) and hits.u_m[0, 0] == pytest.approx(1.0)
    assert hits.distance_m[1, 0] == pytest.approx(np.hypot(2.0, 0.5))
    assert hits.u_m[1, 0] == pytest.approx(1.5)
    assert hits.surface[2, 0] == -1 and hits.surface[0, 1] == -1  # misses behind, no 2nd hit


def test_scenarios_cover_every_metadata_axis() -> None:
    chars = [s.characteristics for s in SCENARIOS.values()]
    assert {c.scenario for c in chars} == set(Scenario)
    assert {c.path for c in chars} == set(PathKind)
    assert {c.obstacles for c in chars} == set(Obstacles)
    assert {c.behaviour for c in chars} == set(Behaviour)
    assert {c.light for c in chars} == set(Light)
    assert {c.height_m for c in chars} == {0.5, 1.0, 1.5}


def test_u_turn_is_the_papers_in_field_corridor() -> None:
    plan = build_floor_plan("u-turn", np.random.default_rng(0))
    assert plan.width_m == 2.0
    start, end = plan.centreline[1] - plan.centreline[0], plan.centreline[-1] - plan.centreline[-2]
    assert np.dot(start, end) / (np.hypot(*start) * np.hypot(*end)) == pytest.approx(-1.0)  # 180°
    assert len(plan.obstacles) == 4
    assert [o.half_width_m * 2 for o in plan.obstacles] == [1.0] * 4
    sides = [np.sign(o.lateral_m) for o in plan.obstacles]
    assert sides[0] != sides[1] and sides[2] != sides[3]  # leaning on alternating walls
    assert all(abs(o.lateral_m) + o.half_width_m == pytest.approx(0.98) for o in plan.obstacles)
    assert arc_lengths(plan.centreline)[-1] > 20


def test_unknown_scenario_is_a_one_line_error() -> None:
    with pytest.raises(EmulatorError, match="unknown scenario 'nope'"):
        build_floor_plan("nope", np.random.default_rng(0))


@given(st.floats(-2, 2))
def test_dead_zone_and_full_stick(axis: float) -> None:
    out = apply_dead_zone(axis)
    assert -1.0 <= out <= 1.0
    if abs(axis) < DEAD_ZONE:
        assert out == 0.0
    if abs(axis) >= 1.0:
        assert abs(out) == 1.0
    assert out * axis >= 0


def test_straight_flight_is_mostly_exactly_zero_yaw() -> None:
    drone = Drone("corridor-straight", 0, Faults())
    sticks = np.array([drone.flight.state_at(t * 10_000_000).stick for t in range(6000)])
    assert np.mean(sticks == 0.0) > 0.8
    assert np.max(np.abs(sticks)) == 1.0  # the turn-around at the corridor's end: full stick


def test_clock_mean_period_and_reboot_epoch() -> None:
    config = ClockConfig(drift_ppm=100.0, rearm_jitter_mean_ns=50_000)
    clock = TickClock(config, np.random.default_rng(0))
    ticks = clock.gap8_tick_at(60_000_000_000)
    assert 60e9 / ticks == pytest.approx(config.mean_period_ns, rel=0.001)
    assert clock.gap8_tick_at(0) == 0 and clock.gap8_tick_at(14_000_000) == 0
    clock.stm32_reboot(10_000_000_000, 10_500_000_000)
    assert clock.stm32_epoch_at(9_999_999_999) == 0 and clock.stm32_epoch_at(10**10) == 1
    assert clock.stm32_tick_at(10_200_000_000) == 0  # before the new reset pulse
    assert 0 < clock.stm32_tick_at(11_000_000_000) <= 34  # counting again from 0
    assert clock.gap8_tick_at(11_000_000_000) > 700  # the GAP8 never restarted


def test_tick_start_offsets_both_counters() -> None:
    clock = TickClock(ClockConfig(start_tick=0xD8F0), np.random.default_rng(0))
    assert clock.gap8_tick_at(1_000_000_000) == clock.stm32_tick_at(1_000_000_000) > 0xD8F0


def test_faults_parse_and_reject() -> None:
    faults = parse_faults(["radio_loss=0.1", "nina_order=b", "tick_start=0xFFFF00"])
    assert faults == Faults(radio_loss=0.1, nina_order=NinaOrder.B, tick_start=0xFFFF00)
    with pytest.raises(EmulatorError, match="bad fault 'bogus=1'"):
        parse_faults(["bogus=1"])
    with pytest.raises(EmulatorError, match="probability"):
        parse_faults(["camera_drop=2"])


def _writes(seed: int, order: NinaOrder = NinaOrder.A) -> list[bytes]:
    gap8 = Gap8(Drone("u-turn", seed, Faults()), Gap8Config(nina_order=order))
    return [w.data for w in gap8.pop_due(2_000_000_000)]


def test_same_seed_same_bytes_other_seed_other_bytes() -> None:
    assert _writes(5) == _writes(5)
    assert _writes(5) != _writes(6)


def test_nina_orders_send_the_footer_before_or_after_the_final_chunk() -> None:
    a, b = _writes(1, NinaOrder.A), _writes(1, NinaOrder.B)
    first_footer = a.index(b"\xff\xd9")
    assert a[first_footer + 2][:4] == b"\xff\xd8\xff\xdb"  # A: FF D9, final‖tick, header
    assert b[first_footer + 1] == b"\xff\xd9"  # B: final‖tick, FF D9, header
    assert a[first_footer + 1] == b[first_footer]
    assert a[0][:2] != b"\xff\xd8"  # the first frame after boot has no header in front


def test_camera_drop_fault_skips_frames_but_not_ticks() -> None:
    gap8 = Gap8(Drone("u-turn", 0, Faults()), Gap8Config(drop_rate=0.5))
    truths = [w.truth for w in gap8.pop_due(5_000_000_000) if w.truth is not None]
    seqs = [t.seq for t in truths]
    assert 10 < len(seqs) < 40 and seqs != list(range(len(seqs)))


runner = CliRunner()


def test_cli_lists_scenarios_and_faults() -> None:
    result = runner.invoke(app, ["emulate", "--list-scenarios"])
    assert result.exit_code == 0 and "u-turn" in result.output
    result = runner.invoke(app, ["emulate", "--list-faults"])
    assert result.exit_code == 0
    for name in ("camera_drop", "radio_loss", "stm32_reboot_s", "tick_start", "nina_order"):
        assert name in result.output


def test_cli_bad_fault_is_exit_2_one_line() -> None:
    result = runner.invoke(app, ["emulate", "--fault", "nina_order=C", "--radio-port", "0"])
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1 and "nina_order=C" in result.output


def test_cli_port_in_use_is_exit_2_one_line() -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        result = runner.invoke(app, ["emulate", "--radio-port", str(port), "--camera-port", "0"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0] and "--radio-port 0" in lines[0]

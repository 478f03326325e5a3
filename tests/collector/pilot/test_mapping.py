"""The pilot mapping: axis shaping (property tests) and the TOML file."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from collector.pilot.controls import Button
from collector.pilot.mapping import (
    DEFAULT_MAPPING,
    JOYSTICK_MAPPING,
    AxisMap,
    FlightLimits,
    FlightMode,
    InputApi,
    RawPad,
    controls_from_pad,
    mapping_to_toml,
    normalise_raw,
    parse_mapping,
    shape_axis,
)
from schemas.errors import ConfigError
from tests.conftest import property_settings

axes = st.builds(
    AxisMap,
    input=st.just("leftx"),
    invert=st.booleans(),
    dead_zone=st.floats(0.0, 0.9),
    expo=st.floats(0.0, 1.0),
)
values = st.floats(-1.0, 1.0)


def test_worked_examples() -> None:
    axis = AxisMap("leftx", dead_zone=0.12)
    assert shape_axis(0.56, axis) == pytest.approx(0.5)
    assert shape_axis(0.1, axis) == 0.0
    assert shape_axis(-1.0, axis) == -1.0
    assert shape_axis(0.5, AxisMap("leftx", dead_zone=0.0, expo=1.0)) == pytest.approx(0.125)
    assert shape_axis(0.5, AxisMap("leftx", invert=True, dead_zone=0.0)) == -0.5
    assert normalise_raw(-32768) == -1.0 and normalise_raw(32767) == 1.0


@property_settings(300)
@given(axes, values)
def test_shaping_is_odd_bounded_and_zero_in_the_dead_zone(axis: AxisMap, v: float) -> None:
    out = shape_axis(v, axis)
    assert -1.0 <= out <= 1.0
    assert shape_axis(-v, axis) == -out
    if abs(v) <= axis.dead_zone:
        assert out == 0.0
    else:
        assert math.copysign(1.0, out) == math.copysign(1.0, -v if axis.invert else v) or out == 0


@property_settings(300)
@given(axes, values, values)
def test_shaping_is_monotone_and_full_stick_is_full(axis: AxisMap, a: float, b: float) -> None:
    lo, hi = sorted((a, b))
    sign = -1.0 if axis.invert else 1.0
    assert sign * shape_axis(lo, axis) <= sign * shape_axis(hi, axis) + 1e-12
    assert shape_axis(sign * 1.0, axis) == 1.0


@property_settings(200)
@given(
    st.floats(0.0, 0.9),
    st.floats(0.0, 1.0),
    st.booleans(),
    st.floats(0.3, 5.0),
    st.sampled_from(["leftx", "righty", "lefttrigger"]),
    st.sampled_from(["a", "start", "dpup"]),
)
def test_toml_round_trips(
    dead_zone: float, expo: float, invert: bool, height: float, axis: str, button: str
) -> None:
    mapping = replace(
        DEFAULT_MAPPING,
        device='Pad "8BitDo"',
        yaw=AxisMap(axis, invert, dead_zone, expo),
        buttons={**DEFAULT_MAPPING.buttons, Button.KILL: button},
        flight=replace(
            FlightLimits(), max_height_m=max(height, 1.0), takeoff_height_m=min(height, 1.0)
        ),
    )
    assert parse_mapping(mapping_to_toml(mapping), source="f.toml") == mapping


def test_defaults_and_joystick_defaults() -> None:
    assert parse_mapping("", source="f") == DEFAULT_MAPPING
    joystick = parse_mapping('[gamepad]\napi = "joystick"\n', source="f")
    assert joystick == JOYSTICK_MAPPING and joystick.api is InputApi.JOYSTICK
    manual = parse_mapping('[flight]\nmode = "manual"\n', source="f")
    assert manual.flight.mode is FlightMode.MANUAL


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[axes.yaw]\ninput = 'a3'\n", "f.toml: axes.yaw.input = 'a3' is not an axis"),
        ("[axes.spin]\n", "unknown key axes.'spin'"),
        ("[axes.yaw]\ndead_zone = 0.95\n", "axes.yaw.dead_zone = 0.95 must be in [0, 0.9]"),
        ("[axes.yaw]\ninvert = 1\n", "axes.yaw.invert = 1 must be a bool"),
        ("[buttons]\nkill = 'b9'\n", "buttons.kill = 'b9' is not a button"),
        ("[flight]\nmax_speed_mps = -1\n", "flight.max_speed_mps = -1 must be a number > 0"),
        ("[flight]\nmax_speed_mps = true\n", "must be a number"),
        ("[flight]\ntakeoff_height_m = 5.0\n", "flight.takeoff_height_m = 5.0 must lie between"),
        ("[gamepad]\napi = 'xinput'\n", "gamepad.api = 'xinput'"),
        ("not toml = [", "f.toml: not valid TOML"),
        ("speed = 1\n", "unknown key 'speed'"),
    ],
)
def test_bad_files_say_which_key(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=None) as caught:
        parse_mapping(text, source="f.toml")
    assert message in str(caught.value)
    assert str(caught.value).startswith("f.toml: ")


def test_controls_from_a_pad_reading() -> None:
    raw = RawPad({"leftx": 0.56, "lefty": -1.0, "rightx": 0.0, "righty": -0.5}, frozenset({"b"}))
    controls = controls_from_pad(raw, DEFAULT_MAPPING)
    # yaw: stick right = turn right = negative (left positive)
    assert controls.yaw == pytest.approx(-(0.56 - 0.12) / 0.88 * 0.8 - 0.2 * ((0.44 / 0.88) ** 3))
    assert controls.thrust == 1.0  # stick up (SDL -1) = climb
    assert controls.pitch == pytest.approx((0.5 - 0.1) / 0.9)  # stick forward = forward
    assert controls.buttons == {Button.KILL}
    # a reading without the mapped inputs is neutral
    assert controls_from_pad(RawPad({}, frozenset()), DEFAULT_MAPPING).yaw == 0.0

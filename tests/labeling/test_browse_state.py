"""The browser's state logic, without a browser: listing, filters, frames, playback, edits."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from labeling.browse import state as bs
from schemas.acquisition import Characteristics, Light, Obstacles, PathKind, Scenario
from schemas.overrides import FrameEdit, Overrides


def _track(acq: str = "a", n: int = 5, *, collision: list[int] | None = None) -> bs.SequenceTrack:
    f = np.arange(n, dtype=np.float64)
    return bs.SequenceTrack(
        acquisition_id=acq,
        frame_seq=np.arange(10, 10 + n, dtype=np.int64),  # seq != index on purpose
        t_exposure_ns=np.arange(n, dtype=np.int64) * 100_000_000,
        timeline_ns=np.arange(n, dtype=np.int64) * 100_000_000,
        range_mm=1000.0 + 500.0 * f,
        range_status=np.zeros(n, dtype=np.int64),
        yaw_rate=np.zeros(n),
        yaw_rate_dps=np.zeros(n),
        collision=np.asarray(collision or [1, 1, 0, 0, 0][:n], dtype=np.int8),
        x_m=f,
        y_m=np.zeros(n),
        z_m=np.full(n, 0.5),
        yaw_deg=np.zeros(n),
    )


SEQUENCES = (
    bs.SequenceInfo("b-dark", Characteristics(light=Light.DARK, path=PathKind.TURNS), 5),
    bs.SequenceInfo("a-normal", Characteristics(), 5),
    bs.SequenceInfo(
        "c-out", Characteristics(scenario=Scenario.OUTDOOR, obstacles=Obstacles.PEDESTRIANS), 5
    ),
)


def _opened(acq: str = "a-normal", n: int = 5) -> bs.BrowseState:
    return bs.open_sequence(bs.initial_state(SEQUENCES), _track(acq, n), Overrides(acq))


def test_listing_is_sorted_and_the_first_visible_opens() -> None:
    state = bs.initial_state(SEQUENCES)
    assert [s.acquisition_id for s in state.visible()] == ["a-normal", "b-dark", "c-out"]
    assert state.current is None
    assert bs.first_visible(state) == "a-normal"


def test_filter_options_list_only_present_values() -> None:
    assert bs.filter_options(SEQUENCES, bs.FilterField.LIGHT) == ("any", "dark", "normal")
    assert bs.filter_options(SEQUENCES, bs.FilterField.SCENARIO) == ("any", "indoor", "outdoor")


def test_a_filter_that_excludes_the_open_sequence_closes_it() -> None:
    state = bs.set_filter(_opened(), bs.FilterField.LIGHT, "dark")
    assert [s.acquisition_id for s in state.visible()] == ["b-dark"]
    assert state.current is None and state.overrides is None
    assert bs.first_visible(state) == "b-dark"


def test_a_filter_that_keeps_the_open_sequence_keeps_the_frame() -> None:
    state = bs.seek(_opened(), 3)
    kept = bs.set_filter(state, bs.FilterField.SCENARIO, "indoor")
    assert kept.current == "a-normal" and kept.frame_index == 3


def test_filters_combine() -> None:
    state = bs.initial_state(SEQUENCES)
    state = bs.set_filter(state, bs.FilterField.SCENARIO, "indoor")
    state = bs.set_filter(state, bs.FilterField.PATH, "turns")
    assert [s.acquisition_id for s in state.visible()] == ["b-dark"]
    state = bs.set_filter(state, bs.FilterField.OBSTACLES, "pedestrians")
    assert state.visible() == ()
    assert bs.first_visible(state) is None


def test_open_rejects_overrides_of_another_acquisition() -> None:
    try:
        bs.open_sequence(bs.initial_state(SEQUENCES), _track("a"), Overrides("b"))
    except ValueError as err:
        assert "'b'" in str(err)
    else:
        raise AssertionError("expected ValueError")


@given(st.integers(-50, 50), st.integers(1, 20))
def test_seek_and_step_stay_in_range(target: int, n: int) -> None:
    state = _opened(n=n)
    assert 0 <= bs.seek(state, target).frame_index < n
    stepped = bs.step(bs.seek(state, n // 2), target)
    assert stepped.frame_index == min(max(n // 2 + target, 0), n - 1)
    assert not stepped.playing


def test_play_rewinds_at_the_end_and_needs_two_frames() -> None:
    state = bs.seek(_opened(), 4)
    playing = bs.set_playing(state, True)
    assert playing.playing and playing.frame_index == 0
    one = bs.open_sequence(
        bs.initial_state(SEQUENCES), _track("a-normal", 1), Overrides("a-normal")
    )
    assert not bs.set_playing(one, True).playing


def test_play_index_follows_recorded_times_including_gaps() -> None:
    t = np.array([0, 100, 200, 400, 500], dtype=np.int64)
    assert bs.play_index(t, 0, 0) == 0
    assert bs.play_index(t, 0, 99) == 0
    assert bs.play_index(t, 0, 100) == 1
    assert bs.play_index(t, 1, 150) == 2
    assert bs.play_index(t, 0, 399) == 2  # the gap: frame 2 stays up for 200 ns
    assert bs.play_index(t, 0, 10_000) == 4


def test_timeline_is_host_time_made_non_decreasing() -> None:
    host = np.array([0, 100, 100, 90, 300], dtype=np.int64)
    assert bs.timeline(host).tolist() == [0, 100, 100, 100, 300]
    assert bs.timeline(host[:0]).tolist() == []


@given(st.lists(st.integers(0, 10**12), max_size=30))
def test_timeline_is_monotonic(host: list[int]) -> None:
    out = bs.timeline(np.array(host, dtype=np.int64))
    assert np.all(np.diff(out) >= 0) and len(out) == len(host)


def test_play_tick_stops_on_the_last_frame() -> None:
    state = bs.set_playing(_opened(), True)
    t = _track("a-normal").timeline_ns
    middle = bs.play_tick(state, t, 0, 250_000_000)
    assert middle.frame_index == 2 and middle.playing
    end = bs.play_tick(state, t, 0, 10_000_000_000)
    assert end.frame_index == 4 and not end.playing
    assert bs.play_tick(bs.set_playing(state, False), t, 0, 10**9).frame_index == 0


def test_toggle_collision_forces_the_opposite_and_twice_leaves_no_trace() -> None:
    state = _opened()
    once = bs.toggle_collision(state, 10, rule_collision=1)
    assert once.overrides is not None
    assert once.overrides.frames == {10: FrameEdit(collision=0)}
    twice = bs.toggle_collision(once, 10, rule_collision=1)
    assert twice.overrides == Overrides("a-normal")


def test_toggle_collision_of_an_unknown_label_always_forces() -> None:
    state = bs.toggle_collision(_opened(), 12, rule_collision=-1)
    assert state.overrides is not None and state.overrides.frames[12].collision == 1
    state = bs.toggle_collision(state, 12, rule_collision=-1)
    assert state.overrides is not None and state.overrides.frames[12].collision == 0


def test_delete_and_undelete_keep_a_forced_label() -> None:
    state = bs.toggle_collision(_opened(), 11, rule_collision=1)
    deleted = bs.toggle_deleted(state, 11)
    assert deleted.overrides is not None
    assert deleted.overrides.frames[11] == FrameEdit(collision=0, deleted=True)
    restored = bs.toggle_deleted(deleted, 11)
    assert restored.overrides == state.overrides


def test_edits_without_an_open_sequence_do_nothing() -> None:
    state = bs.initial_state(SEQUENCES)
    assert bs.toggle_collision(state, 1, 1) == state
    assert bs.toggle_deleted(state, 1) == state


def test_effective_labels_and_deleted_mask_apply_the_overrides_by_frame_seq() -> None:
    track = _track("a-normal")
    overrides = Overrides(
        "a-normal",
        {10: FrameEdit(collision=0), 13: FrameEdit(collision=1, deleted=True), 99: FrameEdit(1)},
    )
    assert bs.effective_collision(track, overrides).tolist() == [0, 1, 0, 1, 0]
    assert bs.deleted_mask(track, overrides).tolist() == [False, False, False, True, False]
    assert bs.effective_collision(track, None).tolist() == [1, 1, 0, 0, 0]


def test_cursor_series_and_fixed_range_are_nan_safe() -> None:
    values = np.array([1.0, np.nan, 3.0])
    cursor = bs.cursor_series(values, 2)
    assert np.isnan(cursor[:2]).all() and cursor[2] == 3.0
    assert np.isnan(bs.cursor_series(values, 7)).all()
    lo, hi = bs.fixed_range(values, 0.0, 2.0)
    assert lo < 0.0 and hi > 3.0 and np.isfinite([lo, hi]).all()
    assert np.isfinite(bs.fixed_range(np.full(3, np.nan), 0.0, 1.0)).all()


def test_recorded_rate() -> None:
    assert bs.recorded_rate_hz(np.arange(5, dtype=np.int64) * 100_000_000) == 10.0
    assert bs.recorded_rate_hz(np.zeros(1, dtype=np.int64)) == 0.0


def test_camera_pose_looks_along_the_heading() -> None:
    for yaw_deg, heading in ((0.0, (1.0, 0.0, 0.0)), (90.0, (0.0, 1.0, 0.0))):
        wxyz, position = bs.camera_pose(1.0, 2.0, 0.5, yaw_deg)
        assert position == (1.0, 2.0, 0.5)
        w, x, y, z = wxyz
        assert abs(w * w + x * x + y * y + z * z - 1.0) < 1e-9
        # the camera's +Z axis (third column of R) must point along the heading
        forward = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
        assert np.allclose(forward, heading, atol=1e-9)
        down = (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x))
        assert np.allclose(down, (0.0, 0.0, -1.0), atol=1e-9)


def test_describe_frame_shows_labels_and_edits() -> None:
    state = bs.seek(_opened(), 1)
    text = bs.describe_frame(state, _track("a-normal"))
    assert "frame 1 / 4" in text and "seq 11" in text and "collision: 1" in text
    assert "1500 mm" in text
    edited = bs.toggle_deleted(bs.toggle_collision(state, 11, 1), 11)
    text = bs.describe_frame(edited, _track("a-normal"))
    assert "**0** (edited, rule 1)" in text and "DELETED" in text
    assert "no sequence" in bs.describe_frame(bs.initial_state(SEQUENCES), _track())

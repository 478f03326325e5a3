"""Pure. The browser's state (listed sequences, filters, open sequence, frame, playback, label
edits) and every GUI event as a function ``old state -> new state``; no file, socket or clock."""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from labeling.build.config import CollisionConfig
from schemas.acquisition import Characteristics
from schemas.overrides import FrameEdit, Overrides

ANY = "any"  # the filter value that matches every sequence
PLOT_NAN_PAD = 0.05  # fraction of the y range added above and below a fixed plot range


class FilterField(StrEnum):
    """The metadata a sequence list can be narrowed by (``schemas.acquisition`` vocabulary)."""

    SCENARIO = "scenario"
    LIGHT = "light"
    OBSTACLES = "obstacles"
    PATH = "path"


@dataclass(frozen=True, slots=True)
class SequenceInfo:
    """One acquisition as the sequence list shows it."""

    acquisition_id: str  # the MCAP file stem
    characteristics: Characteristics
    n_frames: int
    split: str = ""  # a dataset's split ("train"...), "" for a recording


@dataclass(frozen=True, slots=True)
class SequenceTrack:
    """Per-frame values of one acquisition, index ``i`` = the i-th frame in exposure order.

    Unmatched frames (no state sample within the sync gap) carry NaN in the float arrays and
    ``-1`` in ``range_status`` and ``collision``.
    """

    acquisition_id: str
    frame_seq: NDArray[np.int64]  # the camera's frame counter, the key of the overrides
    t_exposure_ns: NDArray[np.int64]  # device time of exposure, ns since tick 0 of the epoch
    timeline_ns: NDArray[np.int64]  # play/plot clock: host receive ns, see timeline()
    range_mm: NDArray[np.float64]  # front ToF at exposure
    range_status: NDArray[np.int64]  # VL53L1x status, 0 = valid, -1 = unmatched
    yaw_rate: NDArray[np.float64]  # the label, pilot command normalised to [-1, 1], left +
    yaw_rate_dps: NDArray[np.float64]  # the raw command, deg/s
    collision: NDArray[np.int8]  # the rule's label 0/1, -1 when the reading cannot say
    x_m: NDArray[np.float64]  # pose from the state estimate (NaN when unknown)
    y_m: NDArray[np.float64]
    z_m: NDArray[np.float64]
    yaw_deg: NDArray[np.float64]
    # the collision rule's range threshold the labels were made with, drawn on the range plot
    threshold_mm: float = CollisionConfig().threshold_mm

    def __len__(self) -> int:
        return int(self.frame_seq.shape[0])

    @property
    def has_pose(self) -> bool:
        return bool(np.isfinite(self.x_m).any())


@dataclass(frozen=True, slots=True)
class Filters:
    """Metadata filters; :data:`ANY` matches everything."""

    scenario: str = ANY
    light: str = ANY
    obstacles: str = ANY
    path: str = ANY

    def matches(self, characteristics: Characteristics) -> bool:
        return all(
            wanted in (ANY, str(getattr(characteristics, name)))
            for name, wanted in (
                ("scenario", self.scenario),
                ("light", self.light),
                ("obstacles", self.obstacles),
                ("path", self.path),
            )
        )

    def with_value(self, field: FilterField, value: str) -> Filters:
        return replace(self, **{field.value: value})


@dataclass(frozen=True, slots=True)
class BrowseState:
    """Everything the view shows. ``current`` is None when no sequence passes the filters."""

    sequences: tuple[SequenceInfo, ...]
    filters: Filters = Filters()
    current: str | None = None  # acquisition_id of the open sequence
    n_frames: int = 0  # frames of the open sequence
    frame_index: int = 0  # 0 <= frame_index < n_frames (0 when empty)
    playing: bool = False
    overrides: Overrides | None = None  # edits of the open sequence

    def visible(self) -> tuple[SequenceInfo, ...]:
        """The sequences that pass the filters, in listing order."""
        return tuple(s for s in self.sequences if self.filters.matches(s.characteristics))


# ---------------------------------------------------------------------------- time


def timeline(host_receive_ns: NDArray[np.int64]) -> NDArray[np.int64]:
    """The clock of playback and plots: host receive time, frames in arrival order.

    Not the exposure time: an unmatched frame's exposure estimate can be far off (seen in
    emulator recordings: +18 s before the clock model settles) and an STM32 reboot restarts the
    device clock, while the host clock spans both; its jitter (a few ms) does not show at
    10 frame/s. Made non-decreasing because searchsorted needs sorted times.
    """
    monotonic: NDArray[np.int64] = np.maximum.accumulate(np.asarray(host_receive_ns, np.int64))
    return monotonic


# ---------------------------------------------------------------------------- listing


def initial_state(sequences: tuple[SequenceInfo, ...]) -> BrowseState:
    """Sequences sorted by id; nothing open yet (the view opens ``first_visible``)."""
    return BrowseState(sequences=tuple(sorted(sequences, key=lambda s: s.acquisition_id)))


def first_visible(state: BrowseState) -> str | None:
    visible = state.visible()
    return visible[0].acquisition_id if visible else None


def filter_options(sequences: tuple[SequenceInfo, ...], field: FilterField) -> tuple[str, ...]:
    """``("any", <values present>...)``, e.g. ``("any", "dark", "normal")`` for light."""
    values = sorted({str(getattr(s.characteristics, field.value)) for s in sequences})
    return (ANY, *values)


def set_filter(state: BrowseState, field: FilterField, value: str) -> BrowseState:
    """New filters; if the open sequence no longer passes, nothing is open (the view then opens
    :func:`first_visible`)."""
    narrowed = replace(state, filters=state.filters.with_value(field, value))
    if narrowed.current is not None and narrowed.current not in _ids(narrowed.visible()):
        return close_sequence(narrowed)
    return narrowed


def open_sequence(state: BrowseState, track: SequenceTrack, overrides: Overrides) -> BrowseState:
    """Open ``track`` at its first frame, stopped, with its current edits."""
    if overrides.acquisition_id != track.acquisition_id:
        raise ValueError(
            f"overrides of {overrides.acquisition_id!r} opened with {track.acquisition_id!r}"
        )
    return replace(
        state,
        current=track.acquisition_id,
        n_frames=len(track),
        frame_index=0,
        playing=False,
        overrides=overrides,
    )


def close_sequence(state: BrowseState) -> BrowseState:
    return replace(state, current=None, n_frames=0, frame_index=0, playing=False, overrides=None)


def _ids(sequences: tuple[SequenceInfo, ...]) -> tuple[str, ...]:
    return tuple(s.acquisition_id for s in sequences)


# ---------------------------------------------------------------------------- frames


def seek(state: BrowseState, frame_index: int) -> BrowseState:
    """Go to a frame, clamped into ``[0, n_frames - 1]``."""
    last = max(state.n_frames - 1, 0)
    return replace(state, frame_index=min(max(int(frame_index), 0), last))


def step(state: BrowseState, delta: int) -> BrowseState:
    """``delta`` frames forward (negative: back), clamped; stepping stops playback."""
    return replace(seek(state, state.frame_index + delta), playing=False)


def set_playing(state: BrowseState, playing: bool) -> BrowseState:
    """Start or stop. Starting on the last frame rewinds to the first."""
    if playing and state.n_frames > 0 and state.frame_index >= state.n_frames - 1:
        state = seek(state, 0)
    return replace(state, playing=playing and state.n_frames > 1)


def play_index(timeline_ns: NDArray[np.int64], start_index: int, elapsed_ns: int) -> int:
    """The frame to show ``elapsed_ns`` after playback started at ``start_index``: the last frame
    exposed no later than ``t[start] + elapsed`` (so gaps and rate changes play as recorded).

    ``play_index([0, 100, 200, 400], 1, 150) == 2``.
    """
    target = int(timeline_ns[start_index]) + int(elapsed_ns)
    index = int(np.searchsorted(timeline_ns, target, side="right")) - 1
    return min(max(index, start_index), len(timeline_ns) - 1)


def play_tick(
    state: BrowseState, timeline_ns: NDArray[np.int64], start_index: int, elapsed_ns: int
) -> BrowseState:
    """Advance playback to the recorded time; stops on the last frame."""
    if not state.playing:
        return state
    index = play_index(timeline_ns, start_index, elapsed_ns)
    return replace(seek(state, index), playing=index < state.n_frames - 1)


# ---------------------------------------------------------------------------- edits


def frame_edit(state: BrowseState, frame_seq: int) -> FrameEdit:
    if state.overrides is None:
        return FrameEdit()
    return state.overrides.frames.get(frame_seq, FrameEdit())


def toggle_collision(state: BrowseState, frame_seq: int, rule_collision: int) -> BrowseState:
    """Flip the frame's effective collision label. Flipping back to the rule's value removes the
    forced label, so two toggles leave no trace. An unknown rule label (-1) counts as 0."""
    if state.overrides is None:
        return state
    edit = frame_edit(state, frame_seq)
    rule = 1 if rule_collision == 1 else 0
    effective = rule if edit.collision is None else edit.collision
    flipped = 1 - effective
    forced = None if flipped == rule and rule_collision != -1 else flipped
    overrides = state.overrides.with_edit(frame_seq, replace(edit, collision=forced))
    return replace(state, overrides=overrides)


def toggle_deleted(state: BrowseState, frame_seq: int) -> BrowseState:
    """Delete the frame from the dataset, or undelete it."""
    if state.overrides is None:
        return state
    edit = frame_edit(state, frame_seq)
    overrides = state.overrides.with_edit(frame_seq, replace(edit, deleted=not edit.deleted))
    return replace(state, overrides=overrides)


def effective_collision(track: SequenceTrack, overrides: Overrides | None) -> NDArray[np.int8]:
    """The collision labels the next build will use: the rule's, with forced labels applied."""
    labels = track.collision.copy()
    if overrides is None or not overrides.frames:
        return labels
    index_of = {int(seq): i for i, seq in enumerate(track.frame_seq)}
    for seq, edit in overrides.frames.items():
        i = index_of.get(seq)
        if i is not None and edit.collision is not None:
            labels[i] = edit.collision
    return labels


def deleted_mask(track: SequenceTrack, overrides: Overrides | None) -> NDArray[np.bool_]:
    deleted = np.zeros(len(track), dtype=np.bool_)
    if overrides is None:
        return deleted
    gone = [seq for seq, edit in overrides.frames.items() if edit.deleted]
    return np.isin(track.frame_seq, np.asarray(gone, dtype=np.int64))


# ---------------------------------------------------------------------------- rendering values


def cursor_series(values: NDArray[np.float64], index: int) -> NDArray[np.float64]:
    """NaN everywhere except ``values[index]``: the plots' "current frame" marker."""
    out = np.full(values.shape[0], np.nan)
    if 0 <= index < values.shape[0]:
        out[index] = values[index]
    return out


def fixed_range(values: NDArray[np.float64], lo: float, hi: float) -> tuple[float, float]:
    """A NaN-safe y range covering ``[lo, hi]`` and the finite values, padded by 5 %.

    uPlot's auto-range turns NaN-laden series into ``[NaN, NaN]`` and draws nothing, so every
    plot gets a fixed range from here.
    """
    finite = values[np.isfinite(values)]
    low = min(lo, float(finite.min())) if finite.size else lo
    high = max(hi, float(finite.max())) if finite.size else hi
    pad = (high - low) * PLOT_NAN_PAD or 1.0
    return (low - pad, high + pad)


def relative_seconds(t_exposure_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """Seconds since the first frame, for plot x axes only (integers stay the time of record)."""
    if t_exposure_ns.shape[0] == 0:
        return np.zeros(0)
    seconds: NDArray[np.float64] = (t_exposure_ns - t_exposure_ns[0]).astype(np.float64) / 1e9
    return seconds


def recorded_rate_hz(t_exposure_ns: NDArray[np.int64]) -> float:
    """Median frame rate, e.g. 10.0 for frames 100 ms apart; 0.0 for fewer than two frames."""
    if t_exposure_ns.shape[0] < 2:
        return 0.0
    median_ns = float(np.median(np.diff(t_exposure_ns)))
    return 1e9 / median_ns if median_ns > 0 else 0.0


def camera_pose(
    x_m: float, y_m: float, z_m: float, yaw_deg: float
) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
    """World pose of the forward camera as ``(wxyz, position)`` in viser's OpenCV convention.

    The camera looks along the drone's x axis (camera +Z = body +X, +X = body -Y, +Y = body -Z),
    the body is yawed by ``yaw_deg`` about world +Z (left turn positive).
    """
    yaw = np.deg2rad(yaw_deg)
    cos_yaw, sin_yaw = float(np.cos(yaw)), float(np.sin(yaw))
    rz = np.array([[cos_yaw, -sin_yaw, 0.0], [sin_yaw, cos_yaw, 0.0], [0.0, 0.0, 1.0]])
    body_from_camera = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return _quaternion_wxyz(rz @ body_from_camera), (float(x_m), float(y_m), float(z_m))


def _quaternion_wxyz(rot: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Unit quaternion of a rotation matrix (Shepperd's method, branch on the largest term)."""
    trace = float(np.trace(rot))
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        w, x = 0.25 * s, (rot[2, 1] - rot[1, 2]) / s
        y, z = (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s
    elif rot[0, 0] > rot[1, 1] and rot[0, 0] > rot[2, 2]:
        s = 2.0 * np.sqrt(1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2])
        w, x = (rot[2, 1] - rot[1, 2]) / s, 0.25 * s
        y, z = (rot[0, 1] + rot[1, 0]) / s, (rot[0, 2] + rot[2, 0]) / s
    elif rot[1, 1] > rot[2, 2]:
        s = 2.0 * np.sqrt(1.0 + rot[1, 1] - rot[0, 0] - rot[2, 2])
        w, x = (rot[0, 2] - rot[2, 0]) / s, (rot[0, 1] + rot[1, 0]) / s
        y, z = 0.25 * s, (rot[1, 2] + rot[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + rot[2, 2] - rot[0, 0] - rot[1, 1])
        w, x = (rot[1, 0] - rot[0, 1]) / s, (rot[0, 2] + rot[2, 0]) / s
        y, z = (rot[1, 2] + rot[2, 1]) / s, 0.25 * s
    return (float(w), float(x), float(y), float(z))


def describe_frame(state: BrowseState, track: SequenceTrack) -> str:
    """Markdown of the current frame: position, labels (rule -> effective) and raw values."""
    if state.current is None or len(track) == 0:
        return "**no sequence** — no acquisition passes the filters"
    i = state.frame_index
    seq = int(track.frame_seq[i])
    edit = frame_edit(state, seq)
    rule = int(track.collision[i])
    effective = rule if edit.collision is None else edit.collision
    rule_text = "?" if rule == -1 else str(rule)
    collision = (
        f"**{effective}** (edited, rule {rule_text})" if edit.collision is not None else rule_text
    )
    t_s = (int(track.timeline_ns[i]) - int(track.timeline_ns[0])) / 1e9
    lines = [
        f"**frame {i} / {len(track) - 1}** · seq {seq} · t = {t_s:.2f} s"
        + (" · **DELETED**" if edit.deleted else ""),
        f"collision: {collision} · yaw-rate: {_num(track.yaw_rate[i], '+.3f')}",
        (
            f"range: {_num(track.range_mm[i], '.0f')} mm (status {int(track.range_status[i])}) · "
            f"yaw cmd: {_num(track.yaw_rate_dps[i], '+.1f')} deg/s"
        ),
        (
            f"pose: x {_num(track.x_m[i], '.2f')} y {_num(track.y_m[i], '.2f')} "
            f"z {_num(track.z_m[i], '.2f')} m · yaw {_num(track.yaw_deg[i], '.1f')} deg"
        ),
    ]
    return "  \n".join(lines)


def _num(value: float, spec: str) -> str:
    return format(float(value), spec) if np.isfinite(value) else "n/a"

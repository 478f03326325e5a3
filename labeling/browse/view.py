"""Adapter. The viser app of ``dronet-collect browse``: one shared BrowseState, every transition
and sidecar write under one lock, recorded JPEG bytes sent to the page unchanged."""

from __future__ import annotations

import threading
import time
from typing import Any, cast

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from formats.jpeg import decode_gray
from labeling.browse import state as bs
from labeling.browse.layout import (
    FRUSTUM_SCALE_M,
    NO_SEQUENCE,
    PATH_COLOR,
    BrowseLayout,
    blank_image,
)
from labeling.browse.overrides import read_overrides, write_overrides
from labeling.browse.sources import SequenceSource
from labeling.errors import BrowseError
from schemas.overrides import Overrides

PLAY_POLL_S = 0.02  # the play thread's longest sleep; frames follow the recorded times
COLLISION_COLOR = (220, 40, 40)


def show_jpeg(handle: Any, jpeg: bytes, *, frustum: bool = False) -> bool:
    """Show recorded JPEG bytes; True when sent as they are.

    viser's public setter takes an array and re-encodes it, so the bytes go into the handle's
    fields directly (viser 1.1: ``_format`` and ``_data``, or ``_image_data`` on a frustum).
    A viser without those fields gets the decoded array through the public setter instead.
    """
    field = "_image_data" if frustum else "_data"
    if hasattr(handle, "_format") and hasattr(handle, field):
        handle._format = "jpeg"
        setattr(handle, field, jpeg)
        return True
    handle.image = display_image(jpeg)
    return False


def display_image(jpeg: bytes) -> NDArray[np.uint8]:
    """A recorded JPEG as an ``(H, W, 3)`` uint8 array (viser rejects 2-D grayscale); blank
    when it does not decode."""
    try:
        gray = decode_gray(jpeg)
    except ValueError:
        return blank_image()
    return np.repeat(gray[..., None], 3, axis=2)


class BrowseApp(BrowseLayout):
    """The running browser: a viser server on ``host:port`` over one :class:`SequenceSource`."""

    def __init__(self, source: SequenceSource, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self._source = source
        self._lock = threading.RLock()
        self._state = bs.initial_state(source.sequences())
        self._track: bs.SequenceTrack | None = None
        self._x_s = self._range_f32 = self._yaw_f32 = self._threshold = np.zeros(0, np.float32)
        self._edits_blocked: str | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._server = viser.ViserServer(host=host, port=port, label="dronet-collect browse")
        self._server.gui.configure_theme(
            show_share_button=False, show_logo=False, control_width="large"
        )
        self._build_gui()
        with self._lock:
            first = bs.first_visible(self._state)
            if first is not None:
                self._open(first)
            else:
                self._render_all()
        self._player = threading.Thread(target=self._play_loop, name="browse-play", daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ public

    @property
    def port(self) -> int:
        return int(self._server.get_port())

    @property
    def state(self) -> bs.BrowseState:
        with self._lock:
            return self._state

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._player.join(timeout=2.0)
        self._server.stop()

    # The same transitions the buttons and hotkeys run; the benchmark and tests call them.
    def seek(self, frame_index: int) -> None:
        with self._lock:
            self._apply(bs.seek(self._state, frame_index))

    def step(self, delta: int) -> None:
        with self._lock:
            self._apply(bs.step(self._state, delta))

    def select(self, acquisition_id: str) -> None:
        with self._lock:
            if acquisition_id != self._state.current:
                self._open(acquisition_id)

    def set_filter(self, field: bs.FilterField, value: str) -> None:
        with self._lock:
            new = bs.set_filter(self._state, field, value)
            if new.current is None and (first := bs.first_visible(new)) is not None:
                self._state = new
                self._open(first)
                return
            if new.current is None:
                self._track = None  # nothing passes: nothing to show or edit
            self._apply(new)

    def toggle_collision(self) -> None:
        with self._lock:
            track = self._track
            if track is None:
                return
            i = self._state.frame_index
            self._save(
                bs.toggle_collision(self._state, int(track.frame_seq[i]), int(track.collision[i]))
            )

    def toggle_deleted(self) -> None:
        with self._lock:
            track = self._track
            if track is None:
                return
            self._save(
                bs.toggle_deleted(self._state, int(track.frame_seq[self._state.frame_index]))
            )

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            self._apply(bs.set_playing(self._state, playing))
        self._wake.set()

    # ------------------------------------------------------------------ GUI

    def _on_sequence(self) -> None:
        value = str(self._sequence.value)
        if value != NO_SEQUENCE:
            self.select(value)

    # ------------------------------------------------------------------ transitions

    def _open(self, acquisition_id: str) -> None:
        track = self._source.track(acquisition_id)
        try:
            overrides = read_overrides(self._source.overrides_path(acquisition_id), acquisition_id)
            self._edits_blocked = None
        except BrowseError as err:
            # A sidecar we cannot parse holds someone's edits: show the sequence, but never
            # overwrite that file; say why edits are off.
            overrides, self._edits_blocked = Overrides(acquisition_id), str(err)
        self._track = track
        self._x_s = bs.relative_seconds(track.timeline_ns).astype(np.float32)
        self._range_f32 = track.range_mm.astype(np.float32)
        self._yaw_f32 = track.yaw_rate.astype(np.float32)
        self._threshold = np.full(len(track), track.threshold_mm, dtype=np.float32)
        self._state = bs.open_sequence(self._state, track, overrides)
        self._render_all()

    def _save(self, new: bs.BrowseState) -> None:
        if new.overrides is None or new.overrides == self._state.overrides:
            return
        if self._edits_blocked is not None:
            raise BrowseError(f"edits are off for this sequence: {self._edits_blocked}")
        path = self._source.overrides_path(new.overrides.acquisition_id)
        if path is None:
            raise BrowseError(
                "this dataset is read-only here: its recordings were not found; pass "
                "--sessions DIR to save edits beside the recordings"
            )
        write_overrides(path, new.overrides)
        self._apply(new)

    def _apply(self, new: bs.BrowseState) -> None:
        old, self._state = self._state, new
        with self._server.atomic():
            if new.filters != old.filters or new.current != old.current:
                self._render_listing()
            if new.current != old.current:
                self._render_sequence()
            if new.overrides != old.overrides:
                self._render_labels()
            if new.frame_index != old.frame_index or new.overrides != old.overrides:
                self._render_frame()
            if new.playing != old.playing:
                self._play.label = "❚❚ pause (space)" if new.playing else "▶ play (space)"

    # ------------------------------------------------------------------ rendering

    def _render_all(self) -> None:
        with self._server.atomic():
            self._render_listing()
            self._render_sequence()
            self._render_labels()
            self._render_frame()

    def _render_listing(self) -> None:
        state = self._state
        ids = tuple(s.acquisition_id for s in state.visible()) or (NO_SEQUENCE,)
        self._sequence.options = ids
        _set_value(self._sequence, state.current if state.current in ids else ids[0])

    def _render_sequence(self) -> None:
        """Everything that changes only when another sequence opens."""
        state, track = self._state, self._track
        empty = state.current is None or track is None or len(track) == 0
        for handle in (self._prev, self._next, self._play, self._collision, self._delete):
            handle.disabled = empty
        self._slider.disabled = empty
        self._image.visible = not empty
        if empty or track is None:
            _set_value(self._slider, 0)
            self._sequence_info.content = "no acquisition passes the filters"
            self._path.visible = self._frustum.visible = False
            return
        _set_value(self._slider, 0)  # value first: shrinking max does not clamp it
        self._slider.max = max(len(track) - 1, 1)
        info = next(s for s in state.sequences if s.acquisition_id == state.current)
        c = info.characteristics
        sidecar = self._source.overrides_path(track.acquisition_id)
        self._sequence_info.content = (
            f"**{track.acquisition_id}** · {c.scenario} · path {c.path} · obstacles "
            f"{c.obstacles} · light {c.light} · {c.height_m} m  \n"
            f"{len(track)} frames at {bs.recorded_rate_hz(track.timeline_ns):.1f} fps · "
            + (f"split {info.split} · " if info.split else "")
            + (
                f"**edits off**: {self._edits_blocked}"
                if self._edits_blocked is not None
                else f"edits → `{sidecar.name}`"
                if sidecar is not None
                else "read-only"
            )
        )
        lo, hi = bs.fixed_range(track.range_mm, 0.0, 4000.0)
        self._plot_range.scales = _y_scale(lo, hi)
        self._plot_yaw.scales = _y_scale(-1.1, 1.1)
        self._plot_collision.scales = _y_scale(-0.1, 1.1)
        self._render_path()

    def _render_path(self) -> None:
        track = self._track
        if track is None or not track.has_pose:
            self._path.visible = self._frustum.visible = False
            return
        points = np.stack([track.x_m, track.y_m, track.z_m], axis=1)
        finite: NDArray[np.bool_] = np.asarray(np.isfinite(points).all(axis=1))
        pairs = np.stack([points[:-1], points[1:]], axis=1)
        keep = finite[:-1] & finite[1:]
        if not keep.any():
            self._path.visible = self._frustum.visible = False
            return
        collision = bs.effective_collision(track, self._state.overrides)[:-1] == 1
        colors = np.where(collision[:, None], COLLISION_COLOR, PATH_COLOR).astype(np.uint8)
        self._path.points = pairs[keep].astype(np.float32)
        self._path.colors = np.repeat(colors[keep][:, None, :], 2, axis=1)
        self._path.visible = self._frustum.visible = True
        # Frame the whole path: look at its middle from a distance that grows with its size,
        # and size the frustum so it stays visible on a 10 m corridor as on a 1 m hop.
        lo, hi = points[finite].min(axis=0), points[finite].max(axis=0)
        center, extent_m = (lo + hi) / 2.0, float(np.max(hi - lo))
        distance_m = max(3.0, 0.9 * extent_m)
        self._frustum.scale = max(FRUSTUM_SCALE_M, extent_m / 30.0)
        self._server.initial_camera.look_at = (
            float(center[0]),
            float(center[1]),
            float(center[2]),
        )
        self._server.initial_camera.position = (
            float(center[0]) - 0.6 * distance_m,
            float(center[1]) - 0.6 * distance_m,
            float(center[2]) + 0.8 * distance_m,
        )

    def _render_labels(self) -> None:
        """Series that change with an edit (and with a new sequence)."""
        track = self._track
        if track is None:
            return
        labels = bs.effective_collision(track, self._state.overrides)
        # An unknown label (-1, no matched reading) is a gap in the plot, not a third value.
        self._collision_series = np.where(labels < 0, np.nan, labels).astype(np.float32)
        deleted = bs.deleted_mask(track, self._state.overrides)
        self._deleted_series = np.where(deleted, 0.5, np.nan).astype(np.float32)
        if track.has_pose:
            self._render_path()

    def _render_frame(self) -> None:
        state, track = self._state, self._track
        if state.current is None or track is None or len(track) == 0:
            self._info.content = "**no sequence** — no acquisition passes the filters"
            return
        i = state.frame_index
        jpeg = self._source.jpeg(track.acquisition_id, i)
        show_jpeg(self._image, jpeg)
        if track.has_pose and np.isfinite(track.x_m[i]):
            wxyz, position = bs.camera_pose(
                track.x_m[i], track.y_m[i], track.z_m[i], np.nan_to_num(track.yaw_deg[i])
            )
            self._frustum.wxyz = wxyz
            self._frustum.position = position
            show_jpeg(self._frustum, jpeg, frustum=True)
        _set_value(self._slider, i)
        self._info.content = bs.describe_frame(state, track)
        edit = bs.frame_edit(state, int(track.frame_seq[i]))
        self._delete.label = "undelete frame (X)" if edit.deleted else "delete frame (X)"
        x, range_mm, yaw = self._x_s, self._range_f32, self._yaw_f32
        self._plot_range.data = _plot_data(x, range_mm, _cursor(range_mm, i), self._threshold)
        self._plot_yaw.data = _plot_data(x, yaw, _cursor(yaw, i))
        self._plot_collision.data = _plot_data(
            x, self._collision_series, _cursor(self._collision_series, i), self._deleted_series
        )

    # ------------------------------------------------------------------ playback

    def _play_loop(self) -> None:
        """Advance to the frame the recorded times say, until stopped or at the end.

        Playback is anchored at (frame, monotonic ns); any frame change not made here (a seek
        while playing) re-anchors, so playback continues from where the reviewer put it.
        """
        anchor: tuple[int, int] | None = None
        shown = -1  # the frame this loop showed last
        while not self._stop.is_set():
            with self._lock:
                state, track = self._state, self._track
                if not state.playing or track is None:
                    anchor = None
                elif anchor is None or state.frame_index != shown:
                    anchor = (state.frame_index, time.monotonic_ns())
                    shown = state.frame_index
                else:
                    elapsed = time.monotonic_ns() - anchor[1]
                    self._apply(bs.play_tick(state, track.timeline_ns, anchor[0], elapsed))
                    shown = self._state.frame_index
            if anchor is None:
                self._wake.wait(timeout=0.5)
                self._wake.clear()
            else:
                self._stop.wait(PLAY_POLL_S)


def _cursor(values: NDArray[np.float32], index: int) -> NDArray[np.float32]:
    out = np.full(values.shape[0], np.nan, dtype=np.float32)
    out[index] = values[index]
    return out


def _set_value(handle: Any, value: object) -> None:
    """Assign a GUI input's value (fires its callbacks in this thread; they see the new state)."""
    handle.value = value


def _plot_data(*arrays: NDArray[np.floating[Any]]) -> tuple[NDArray[np.float64], ...]:
    """float32 on the wire halves the bytes per frame step; viser's annotation says float64 but
    it sends any dtype (the client builds the typed array from the dtype tag)."""
    return cast(tuple[NDArray[np.float64], ...], tuple(arrays))


def _y_scale(lo: float, hi: float) -> dict[str, uplot.Scale]:
    return {"x": uplot.Scale(time=False), "y": uplot.Scale(auto=False, range=(lo, hi))}

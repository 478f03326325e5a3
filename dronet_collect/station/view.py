"""Adapter. The viser page of ``dronet-collect collect``: one shared GUI (every tab and a reload
show the same state), the live frame as received (JPEG bytes unchanged), uPlot plots, the 3-D
path, the acquisition form, list and summary, fly controls (texts: ``cards``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from dronet_collect.station.cards import Summary, acquisitions_html, summary_html, sync_markdown
from dronet_collect.station.page_keys import held_keys, install_keys_script
from dronet_collect.station.session import Entry
from labeling.browse.state import camera_pose
from labeling.browse.view import show_jpeg
from schemas.acquisition import (
    FLIGHT_HEIGHTS_M,
    Behaviour,
    Characteristics,
    Light,
    Obstacles,
    PathKind,
    Scenario,
)
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH

PATH_COLOR = (30, 110, 230)
COLLISION_COLOR = (220, 40, 40)
FRUSTUM_FOV_V_DEG = 60.0


@dataclass
class Callbacks:
    record: Callable[[], None]
    stop: Callable[[], None]
    keep: Callable[[], None]
    discard: Callable[[], None]
    kill: Callable[[], None]
    arm: Callable[[], None]
    take_off: Callable[[], None]
    land: Callable[[], None]
    keys: Callable[[Sequence[str]], None]  # the held page keys (canonical names); () = none
    form_changed: Callable[[], None]


class ConsoleView:
    """The page; every ``render_*`` may be called from any thread."""

    def __init__(
        self,
        server: viser.ViserServer,
        callbacks: Callbacks,
        threshold_mm: float,
        window_s: float,
    ) -> None:
        self.server = server
        self.window_s = window_s
        self._cb = callbacks
        self.threshold_mm = threshold_mm
        server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="large")
        self._build()

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        gui = self.server.gui
        cb = self._cb
        self.status = gui.add_markdown("**connecting…**")
        self.kill = gui.add_button("KILL (K) — motors off now", color="red")
        self.kill_note = gui.add_markdown(
            "Kill: **K**, **space** or the red button, any time. Closing or reloading this tab "
            "is **not** a kill: the recording and the setpoints go on (a drone flown from this "
            "page lands when no tab is back within 2 s)."
        )
        self.image = gui.add_image(
            np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH, 3), np.uint8), label="camera", format="jpeg"
        )
        self.caption = gui.add_markdown("no frame yet")
        self.label_info = gui.add_markdown("")
        self.record = gui.add_button("● Record", color="red")
        self.stop = gui.add_button("■ Stop", color="gray", disabled=True)
        self.summary = gui.add_html("")
        self.keep = gui.add_button("Keep", color="green", visible=False)
        self.discard = gui.add_button(
            "Discard (moves to discarded/)", color="orange", visible=False
        )
        with gui.add_folder("fly"):
            self.fly_status = gui.add_markdown("")
            self.arm = gui.add_button("arm / disarm (M)")
            self.take_off = gui.add_button("take off (T)")
            self.land = gui.add_button("land (L)")
            gui.add_markdown(
                "`--pilot keyboard` (hold): **W/S** forward/back, **A/D** yaw left/right, "
                "**Q/E** sideways, **R/F** up/down, **Shift** full stick. Releasing every key = "
                "zero rates (hover)."
            )
            self.keys = gui.add_text("held keys", "", visible=False)
        with gui.add_folder("characteristics (next acquisition)"):
            self.f_scenario = gui.add_dropdown("scenario", [s.value for s in Scenario])
            self.f_path = gui.add_dropdown("path", [p.value for p in PathKind])
            self.f_obstacles = gui.add_dropdown("obstacles", [o.value for o in Obstacles])
            self.f_behaviour = gui.add_dropdown("behaviour", [b.value for b in Behaviour])
            self.f_light = gui.add_dropdown("light", [v.value for v in Light])
            self.f_height = gui.add_dropdown("height_m", [str(h) for h in FLIGHT_HEIGHTS_M])
            self.f_place = gui.add_text("place_id", "")
            self.f_date = gui.add_text("date", "", hint="YYYY-MM-DD; empty = today (UTC)")
            self.f_pilot = gui.add_text("pilot", "")
            self.f_notes = gui.add_text("notes", "")
        with gui.add_folder("session"):
            self.acquisitions = gui.add_html("")
            self.log = gui.add_markdown("")
        plots = gui.add_panel()
        with plots.add_tab("live plots"):
            tof_hi = max(4200.0, self.threshold_mm * 1.1)
            self.p_tof = self._plot(
                "ToF [mm]", (0.0, tof_hi), ("range.front", "#ff7f0e"), ("threshold", "#999999")
            )
            self.p_yaw = self._plot(
                "yaw-rate command [deg/s]", (-100.0, 100.0), ("ctrltarget.yaw", "#1f77b4")
            )
            self.p_vbat = self._plot("battery [V]", (3.0, 4.3), ("pm.vbat", "#2ca02c"))
            self.p_link = self._plot(
                "link [% of expected]",
                (0.0, 130.0),
                ("log packets", "#9467bd"),
                ("camera frames", "#8c564b"),
            )
            self.sync = gui.add_markdown("")
            self.p_labels = self.server.gui.add_uplot(
                data=tuple(np.zeros(2, dtype=np.float32) for _ in range(3)),
                series=(
                    uplot.Series(label="frame"),
                    uplot.Series(label="collision", stroke="#d62728", width=1.5),
                    uplot.Series(label="yaw_rate", stroke="#1f77b4", width=1.5),
                ),
                scales={
                    "x": uplot.Scale(time=False),
                    "y": uplot.Scale(auto=False, range=(-1.1, 1.1)),
                },
                title="labels of the acquisition, as build gives them (by frame)",
                aspect=3.0,
            )
        plots.dock_left()

        self.record.on_click(lambda _e: cb.record())
        self.stop.on_click(lambda _e: cb.stop())
        self.keep.on_click(lambda _e: cb.keep())
        self.discard.on_click(lambda _e: cb.discard())
        self.kill.on_click(lambda _e: cb.kill())
        self.arm.on_click(lambda _e: cb.arm())
        self.take_off.on_click(lambda _e: cb.take_off())
        self.land.on_click(lambda _e: cb.land())
        for key, label, action in (
            ("K", "kill", cb.kill),
            ("M", "arm / disarm", cb.arm),
            ("T", "take off", cb.take_off),
            ("L", "land", cb.land),
        ):
            gui.add_command(label, hotkey=cast(Any, key)).on_trigger(_ignore_event(action))
        self.keys.on_update(lambda _e: cb.keys(held_keys(str(self.keys.value))))
        for handle in self._form_handles():
            handle.on_update(lambda _e: cb.form_changed())
        install_keys_script(self.server, self.keys)

        scene = self.server.scene
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(cast_shadow=False)
        scene.add_grid("/grid", width=20.0, height=20.0, cell_size=1.0)
        self.path = scene.add_line_segments(
            "/path",
            np.zeros((1, 2, 3), np.float32),
            colors=PATH_COLOR,
            thickness=3.0,
            thickness_units="screen",
        )
        self.frustum = scene.add_camera_frustum(
            "/camera",
            fov=float(np.deg2rad(FRUSTUM_FOV_V_DEG)),
            aspect=IMAGE_WIDTH / IMAGE_HEIGHT,
            scale=0.3,
            thickness=2.0,
            thickness_units="screen",
            color=(20, 20, 20),
            image=np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH, 3), np.uint8),
            format="jpeg",
            cast_shadow=False,
            receive_shadow=False,
        )

    def _plot(
        self, title: str, y: tuple[float, float], *lines: tuple[str, str]
    ) -> viser.GuiUplotHandle:
        series = [uplot.Series(label="t [s]")]
        series += [uplot.Series(label=name, stroke=color, width=1.5) for name, color in lines]
        empty = np.zeros(2, dtype=np.float32)
        return self.server.gui.add_uplot(
            data=tuple(empty for _ in series),
            series=tuple(series),
            scales=_scales(*y, -self.window_s),
            title=title,
            aspect=3.0,
        )

    def _form_handles(self) -> Sequence[Any]:
        return (
            self.f_scenario,
            self.f_path,
            self.f_obstacles,
            self.f_behaviour,
            self.f_light,
            self.f_height,
            self.f_place,
            self.f_date,
            self.f_pilot,
            self.f_notes,
        )

    # ------------------------------------------------------------------ form
    def form_values(self) -> dict[str, str]:
        return {
            "scenario": str(self.f_scenario.value),
            "path": str(self.f_path.value),
            "obstacles": str(self.f_obstacles.value),
            "behaviour": str(self.f_behaviour.value),
            "light": str(self.f_light.value),
            "height_m": str(self.f_height.value),
            "place_id": str(self.f_place.value),
            "date": str(self.f_date.value),
            "pilot": str(self.f_pilot.value),
            "notes": str(self.f_notes.value),
        }

    def set_form(self, c: Characteristics) -> None:
        height = str(c.height_m)
        if height not in self.f_height.options:
            self.f_height.options = (*self.f_height.options, height)
        for handle, value in (
            (self.f_scenario, c.scenario.value),
            (self.f_path, c.path.value),
            (self.f_obstacles, c.obstacles.value),
            (self.f_behaviour, c.behaviour.value),
            (self.f_light, c.light.value),
            (self.f_height, height),
            (self.f_place, c.place_id),
            (self.f_pilot, c.pilot),
            (self.f_notes, c.notes),
        ):
            _set_value(handle, value)

    def set_form_enabled(self, enabled: bool) -> None:
        for handle in self._form_handles():
            handle.disabled = not enabled

    # ------------------------------------------------------------------ rendering
    def render_frame(self, seq: int, jpeg: bytes, caption: str) -> None:
        with self.server.atomic():
            show_jpeg(self.image, jpeg)
            self.caption.content = caption

    def render_frustum(self, pose: tuple[float, float, float, float] | None, jpeg: bytes) -> None:
        if pose is None:
            return
        wxyz, position = camera_pose(*pose)
        with self.server.atomic():
            self.frustum.wxyz = wxyz
            self.frustum.position = position
            if jpeg:
                show_jpeg(self.frustum, jpeg, frustum=True)

    def render_path(self, xyz: NDArray[np.float32], collision: NDArray[np.int8]) -> None:
        if xyz.shape[0] < 2:
            return
        pairs = np.stack([xyz[:-1], xyz[1:]], axis=1)
        colors = np.where((collision[:-1] == 1)[:, None], COLLISION_COLOR, PATH_COLOR)
        with self.server.atomic():
            self.path.points = pairs.astype(np.float32)
            self.path.colors = np.repeat(colors.astype(np.uint8)[:, None, :], 2, axis=1)
        # New tabs look at the whole path from a distance that grows with its size.
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
        center, extent = (lo + hi) / 2.0, float(np.max(hi - lo))
        distance = max(3.0, 0.9 * extent)
        camera = self.server.initial_camera
        camera.look_at = (float(center[0]), float(center[1]), float(center[2]))
        camera.position = (
            float(center[0]) - 0.6 * distance,
            float(center[1]) - 0.6 * distance,
            float(center[2]) + 0.8 * distance,
        )

    def render_plots(self, w: dict[str, NDArray[np.float32]]) -> None:
        thr = np.full(w["tof_x"].shape[0], self.threshold_mm, dtype=np.float32)
        with self.server.atomic():
            _update(self.p_tof, (w["tof_x"], w["tof_0"], thr))
            _update(self.p_yaw, (w["yaw_x"], w["yaw_0"]))
            _update(self.p_vbat, (w["vbat_x"], w["vbat_0"]))
            _update(self.p_link, (w["link_x"], w["link_0"], w["link_1"]))

    def render_labels(
        self, seq: NDArray[np.float32], collision: NDArray[np.float32], yaw: NDArray[np.float32]
    ) -> None:
        """The acquisition's labels by frame seq (NaN: a frame the build drops)."""
        _update(self.p_labels, (seq, collision, yaw))

    def render_markdown(self, handle: Any, content: str) -> None:
        if handle.content != content:
            handle.content = content

    def render_sync(self, s: dict[str, float]) -> None:
        self.render_markdown(self.sync, sync_markdown(s))

    def render_summary(self, summary: Summary | None, pending: bool) -> None:
        with self.server.atomic():
            self.keep.visible = self.discard.visible = pending
            if summary is None:
                self.summary.content = ""
                return
            self.summary.content = summary_html(summary)

    def render_acquisitions(self, entries: Sequence[Entry], notes: dict[str, str]) -> None:
        content = acquisitions_html(
            [(e.acquisition_id, e.status.value, notes.get(e.acquisition_id, "")) for e in entries]
        )
        if self.acquisitions.content != content:
            self.acquisitions.content = content

    def set_recording(self, recording: bool) -> None:
        with self.server.atomic():
            self.record.disabled = recording
            self.stop.disabled = not recording
            self.stop.color = "red" if recording else "gray"
            self.set_form_enabled(not recording)


def _set_value(handle: Any, value: object) -> None:
    """Assign a GUI input's value (viser's stub types ``value`` as read-only)."""
    handle.value = value


def _ignore_event(action: Callable[[], None]) -> Callable[[Any], None]:
    return lambda _event: action()


def _scales(lo: float, hi: float, x_lo: float = -20.0) -> dict[str, uplot.Scale]:
    return {
        "x": uplot.Scale(time=False, auto=False, range=(x_lo, 0.0)),
        "y": uplot.Scale(auto=False, range=(lo, hi)),
    }


def _update(handle: viser.GuiUplotHandle, data: tuple[NDArray[np.float32], ...]) -> None:
    """New data on fixed scales (a scale change rebuilds the chart; NaN blanks auto ranges)."""
    if data[0].shape[0] >= 2:
        handle.data = cast(tuple[NDArray[np.float64], ...], data)

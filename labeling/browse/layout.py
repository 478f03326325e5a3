"""Adapter. The browser page: viser widgets, plots and the 3-D scene, wired to the app's actions."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray
from viser._messages import HotkeyKey

from labeling.browse import state as bs
from labeling.errors import BrowseError
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH

NO_SEQUENCE = "(none)"


FRUSTUM_FOV_V_DEG = 60.0  # display only: roughly the AI-deck Himax lens, vertical


FRUSTUM_SCALE_M = 0.25


PATH_COLOR = (30, 110, 230)


_HOTKEYS: tuple[tuple[str, HotkeyKey, str], ...] = (
    ("previous frame", "A", "prev"),
    ("next frame", "D", "next"),
    ("back 10 frames", "Q", "back10"),
    ("forward 10 frames", "E", "fwd10"),
    ("play / pause", "space", "play"),
    ("toggle collision", "C", "collision"),
    ("delete / undelete frame", "X", "delete"),
)


def blank_image() -> NDArray[np.uint8]:
    return np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)


def _ignore_event(action: Callable[[], None]) -> Callable[[Any], None]:
    return lambda _event: action()


class BrowseLayout:
    """The widgets of :class:`~labeling.browse.view.BrowseApp`, built once, and their wiring."""

    _server: viser.ViserServer
    _state: bs.BrowseState

    @property
    def state(self) -> bs.BrowseState:
        raise NotImplementedError

    def seek(self, frame_index: int) -> None:
        raise NotImplementedError

    def step(self, delta: int) -> None:
        raise NotImplementedError

    def set_filter(self, field: bs.FilterField, value: str) -> None:
        raise NotImplementedError

    def set_playing(self, playing: bool) -> None:
        raise NotImplementedError

    def toggle_collision(self) -> None:
        raise NotImplementedError

    def toggle_deleted(self) -> None:
        raise NotImplementedError

    def _on_sequence(self) -> None:
        raise NotImplementedError

    def _build_gui(self) -> None:
        gui = self._server.gui
        sequences = self._state.sequences
        with gui.add_folder("sequences"):
            self._filters = {
                field: gui.add_dropdown(field.value, bs.filter_options(sequences, field))
                for field in bs.FilterField
            }
            self._sequence = gui.add_dropdown("sequence", (NO_SEQUENCE,))
            self._sequence_info = gui.add_markdown("")
        self._image = gui.add_image(blank_image(), label="camera", format="jpeg")
        self._info = gui.add_markdown("")
        self._slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
        self._prev = gui.add_button("◀ prev (A)", hint="previous frame")
        self._play = gui.add_button("▶ play (space)", hint="play at the recorded rate")
        self._next = gui.add_button("next ▶ (D)", hint="next frame")
        self._collision = gui.add_button("toggle collision (C)", color="red")
        self._delete = gui.add_button("delete frame (X)", color="gray")
        # The plots get their own window docked left, so frame and plots are seen together.
        plots = gui.add_panel()
        with plots.add_tab("plots over the sequence"):
            self._plot_range = self._add_plot("range (ToF) [mm]", ("range_mm", "#ff7f0e"), True)
            self._plot_yaw = self._add_plot("yaw-rate [-1, 1]", ("yaw_rate", "#1f77b4"))
            self._plot_collision = self._add_plot(
                "collision", ("collision", "#d62728"), deleted=True
            )
        plots.dock_left()

        for field, handle in self._filters.items():
            handle.on_update(self._guard(self._filter_callback(field, handle)))
        self._sequence.on_update(self._guard(lambda _ev: self._on_sequence()))
        self._slider.on_update(self._guard(lambda _ev: self.seek(int(self._slider.value))))
        self._prev.on_click(self._guard(lambda _ev: self.step(-1)))
        self._next.on_click(self._guard(lambda _ev: self.step(+1)))
        self._play.on_click(self._guard(lambda _ev: self.set_playing(not self.state.playing)))
        self._collision.on_click(self._guard(lambda _ev: self.toggle_collision()))
        self._delete.on_click(self._guard(lambda _ev: self.toggle_deleted()))
        actions: dict[str, Callable[[], None]] = {
            "prev": lambda: self.step(-1),
            "next": lambda: self.step(+1),
            "back10": lambda: self.step(-10),
            "fwd10": lambda: self.step(+10),
            "play": lambda: self.set_playing(not self.state.playing),
            "collision": self.toggle_collision,
            "delete": self.toggle_deleted,
        }
        for label, key, action in _HOTKEYS:
            command = gui.add_command(label, hotkey=key)
            command.on_trigger(self._guard(_ignore_event(actions[action])))

        scene = self._server.scene
        # Lines and a frustum need no HDRI lighting or shadows; without them software WebGL
        # (headless Chromium, GPU-less laptops) stays responsive.
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(cast_shadow=False)
        scene.add_grid("/grid", width=20.0, height=20.0, cell_size=1.0)
        self._path = scene.add_line_segments(
            "/trajectory",
            np.zeros((1, 2, 3), dtype=np.float32),
            colors=PATH_COLOR,
            thickness=3.0,
            thickness_units="screen",
        )
        self._frustum = scene.add_camera_frustum(
            "/camera",
            fov=float(np.deg2rad(FRUSTUM_FOV_V_DEG)),
            aspect=IMAGE_WIDTH / IMAGE_HEIGHT,
            scale=FRUSTUM_SCALE_M,
            thickness=2.0,
            thickness_units="screen",
            color=(20, 20, 20),
            image=blank_image(),
            format="jpeg",
            cast_shadow=False,
            receive_shadow=False,
        )

    def _add_plot(
        self, title: str, main: tuple[str, str], thresh: bool = False, *, deleted: bool = False
    ) -> viser.GuiUplotHandle:
        name, color = main
        series = [
            uplot.Series(label="t [s]"),
            uplot.Series(label=name, stroke=color, width=1.5),
            uplot.Series(
                label="now",
                stroke="black",
                width=0,
                points={"show": True, "size": 9, "fill": "black"},
            ),
        ]
        if thresh:
            series.append(
                uplot.Series(label="threshold", stroke="#999999", width=1, dash=(4.0, 4.0))
            )
        if deleted:
            series.append(
                uplot.Series(
                    label="deleted", stroke="#555555", width=0, points={"show": True, "size": 5}
                )
            )
        empty = np.zeros(2, dtype=np.float32)
        return self._server.gui.add_uplot(
            data=tuple(empty for _ in series),
            series=tuple(series),
            scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=False, range=(0.0, 1.0))},
            title=title,
            aspect=2.5,
        )

    def _filter_callback(self, field: bs.FilterField, handle: Any) -> Callable[[Any], None]:
        return lambda _event: self.set_filter(field, str(handle.value))

    def _guard(self, action: Callable[[Any], None]) -> Callable[[Any], None]:
        """A callback that reports our errors in the page instead of losing them in a thread."""

        def callback(event: Any) -> None:
            try:
                action(event)
            except BrowseError as err:
                client = getattr(event, "client", None)
                if client is not None:
                    client.add_notification("not saved", str(err), color="red")

        return callback

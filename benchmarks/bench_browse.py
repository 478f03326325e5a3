"""Server-side time per frame step of `dronet-collect browse` on a 5-minute acquisition.

A 3000-frame acquisition at 10 frame/s (the fixture factory's contract MCAP) is opened in a real
:class:`labeling.browse.view.BrowseApp` (viser server on an ephemeral loopback port). We time
``step(+1)`` over every frame (state transition, frame lookup, image, frustum, labels and the
three uPlot series queued for the browser) and compare it with a baseline that does what viser's
public setters do: decode the JPEG and re-encode it for the image and the frustum, and send the
plots as float64.

    .venv/bin/python benchmarks/bench_browse.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from labeling.browse import state as bs  # noqa: E402
from labeling.browse.sources import open_source  # noqa: E402
from labeling.browse.view import BrowseApp, display_image  # noqa: E402
from tests.fixtures.mcap_factory import write_acquisition  # noqa: E402

N_FRAMES = 3000  # 5 minutes at 10 frame/s


class BaselineApp(BrowseApp):
    """The same GUI fed through viser's public setters (decode + re-encode, float64 plots)."""

    def _render_frame(self) -> None:
        state, track = self._state, self._track
        assert track is not None
        i = state.frame_index
        image = display_image(self._source.jpeg(track.acquisition_id, i))
        self._image.image = image
        self._frustum.image = image
        wxyz, position = bs.camera_pose(track.x_m[i], track.y_m[i], track.z_m[i], track.yaw_deg[i])
        self._frustum.wxyz, self._frustum.position = wxyz, position
        self._slider.value = i  # type: ignore[misc]  # settable at run time (viser 1.1)
        self._info.content = bs.describe_frame(state, track)
        x = self._x_s.astype(np.float64)
        self._plot_range.data = (
            x,
            track.range_mm,
            bs.cursor_series(track.range_mm, i),
            np.full(x.shape[0], 2000.0),
        )
        self._plot_yaw.data = (x, track.yaw_rate, bs.cursor_series(track.yaw_rate, i))
        collision = self._collision_series.astype(np.float64)
        self._plot_collision.data = (
            x,
            collision,
            bs.cursor_series(collision, i),
            self._deleted_series.astype(np.float64),
        )


def time_steps(app: BrowseApp) -> np.ndarray[Any, np.dtype[np.float64]]:
    app.seek(0)
    times = np.empty(N_FRAMES - 1)
    for k in range(N_FRAMES - 1):
        start = time.perf_counter_ns()
        app.step(+1)
        times[k] = (time.perf_counter_ns() - start) / 1e6
    assert app.state.frame_index == N_FRAMES - 1
    return times


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        acq = write_acquisition(Path(tmp), "five_minutes", n_frames=N_FRAMES, seed=7)
        write_s = time.perf_counter() - start
        size_mib = acq.path.stat().st_size / 2**20

        start = time.perf_counter()
        app = BrowseApp(open_source(Path(tmp)), port=0)
        open_s = time.perf_counter() - start
        try:
            ours = time_steps(app)
        finally:
            app.close()
        baseline_app = BaselineApp(open_source(Path(tmp)), port=0)
        try:
            baseline = time_steps(baseline_app)
        finally:
            baseline_app.close()

    print(
        f"acquisition: {N_FRAMES} frames (5 min at 10 fps), {size_mib:.1f} MiB MCAP, "
        f"written by the fixture factory in {write_s:.1f} s"
    )
    print(f"open (frame tables, all JPEGs into memory, first render): {open_s:.2f} s")
    print()
    print(f"{'server-side time per frame step':<44}{'p50 ms':>9}{'p95 ms':>9}{'max ms':>9}")
    for name, t in (
        ("browse (JPEG as recorded, float32 plots)", ours),
        ("baseline (decode + re-encode, float64)", baseline),
    ):
        print(f"{name:<44}{np.percentile(t, 50):>9.3f}{np.percentile(t, 95):>9.3f}{t.max():>9.2f}")
    speedup = np.percentile(baseline, 50) / np.percentile(ours, 50)
    print()
    print(
        f"median speed-up over the baseline: {speedup:.1f}x; "
        f"steps/s sustainable server-side: {1000 / np.percentile(ours, 50):.0f} "
        f"(recorded rate: 10)"
    )


if __name__ == "__main__":
    main()

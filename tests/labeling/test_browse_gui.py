"""`dronet-collect browse` in a real headless Chromium (Debian's, driven by Playwright).

The server is the real command in a subprocess over real MCAP files; the browser is
``/usr/bin/chromium`` (no browser download). Without Chromium these tests skip on a developer
machine and FAIL under CI (``CI=true``), so CI can never pass them by not running them.
"""

from __future__ import annotations

import base64
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest

from schemas.overrides import FrameEdit, parse_overrides
from tests.fixtures.mcap_factory import FixtureAcquisition, render_frame, write_session

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # software WebGL for the 3-D scene, stated explicitly
    "--use-angle=swiftshader",
]
N_FRAMES = 40
READY = "browse ready url="

pytestmark = pytest.mark.slow


def _require_chromium() -> None:
    if CHROMIUM.exists() or shutil.which("chromium"):
        return
    message = f"Chromium not found at {str(CHROMIUM)!r}; install it with `make system-deps`"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message)
    pytest.skip(message)


class Server:
    """``dronet-collect browse DIR --port 0`` in a subprocess; ``url`` once it is ready."""

    def __init__(self, directory: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dronet_collect", "browse", str(directory), "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=ROOT,
        )
        assert self.proc.stdout is not None
        lines = []
        for line in self.proc.stdout:
            lines.append(line)
            if line.startswith(READY):
                self.url = line.removeprefix(READY).strip()
                break
        else:
            raise AssertionError("browse exited before it was ready:\n" + "".join(lines))
        assert urlparse(self.url).hostname == "127.0.0.1"

    def stop(self) -> None:
        self.proc.terminate()
        try:
            assert self.proc.wait(timeout=30) == 0
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> list[FixtureAcquisition]:
    return write_session(tmp_path_factory.mktemp("sessions"), 2, n_frames=N_FRAMES, seed=5)


@pytest.fixture(scope="module")
def browser_context(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    _require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 1400, "height": 900},
        )
        yield context
        context.close()


class Page:
    """A connected page, with every request URL it made."""

    def __init__(self, context: Any, url: str) -> None:
        self.requests: list[str] = []
        self.page = context.new_page()
        self.page.on("request", lambda request: self.requests.append(request.url))
        self.page.goto(url)
        self.page.wait_for_function(
            "() => document.body && document.body.innerText.includes('frame ') "
            "&& !document.body.innerText.includes('Connecting...')",
            timeout=30_000,
        )

    def wait_text(self, text: str, timeout_ms: int = 20_000) -> None:
        self.page.wait_for_function(
            "t => document.body.innerText.includes(t)", arg=text, timeout=timeout_ms
        )

    def frame_jpeg(self) -> bytes:
        """The bytes of the camera image the page shows (the GUI ``<img>`` is a blob URL)."""
        encoded = self.page.evaluate(
            """async () => {
                const img = document.querySelector('img[src^="blob:"]');
                const buf = await (await fetch(img.src)).arrayBuffer();
                let s = ''; const b = new Uint8Array(buf);
                for (let i = 0; i < b.length; i++) s += String.fromCharCode(b[i]);
                return btoa(s);
            }"""
        )
        return base64.b64decode(encoded)

    def wait_frame(self, expected: bytes) -> None:
        deadline = time.monotonic() + 20.0
        while self.frame_jpeg() != expected:
            assert time.monotonic() < deadline, "the page never showed the expected frame"
            time.sleep(0.1)

    def slider_input(self) -> Any:
        return (
            self.page.locator("label", has_text="frame")
            .locator("xpath=ancestor::div[contains(@class,'Flex-root')][1]")
            .locator("input:not([type='hidden'])")
            .first
        )

    def uplots(self) -> list[dict[str, Any]]:
        return list(
            self.page.evaluate(
                """() => Object.values(window.__viserTestpoints.uplots).map(u => ({
                    n: u.chart.data[0].length,
                    labels: u.chart.series.slice(1).map(s => s.label),
                    series: u.chart.data.slice(1).map(s => Array.from(s)),
                    ymin: u.chart.scales.y.min, ymax: u.chart.scales.y.max,
                }))"""
            )
        )

    def external_requests(self) -> list[str]:
        local = ("http://127.0.0.1:", "ws://127.0.0.1:", "data:", "blob:")
        return [url for url in self.requests if not url.startswith(local)]


def test_page_shows_recorded_frames_plots_and_stays_local(
    session: list[FixtureAcquisition], browser_context: Any
) -> None:
    acq = session[0]
    server = Server(acq.path.parent)
    try:
        page = Page(browser_context, server.url)
        page.wait_text("acq00")
        # The frame as recorded: the page's image bytes are the JPEG in the MCAP file.
        page.wait_frame(render_frame(0, acq.frames[0]))

        slider = page.slider_input()
        slider.fill("17")
        slider.press("Enter")
        page.wait_text(f"frame 17 / {N_FRAMES - 1}")
        page.wait_frame(render_frame(17, acq.frames[17]))

        # Keyboard: D = next frame (a viser command hotkey), with focus outside the inputs.
        page.page.locator("body").click(position={"x": 600, "y": 450})
        page.page.keyboard.press("d")
        page.wait_text(f"frame 18 / {N_FRAMES - 1}")

        plots = page.uplots()
        assert len(plots) == 3
        range_plot = _plot(plots, "range_mm")
        assert range_plot["n"] == N_FRAMES
        assert range_plot["series"][0] == pytest.approx([f.range_mm for f in acq.frames])
        cursor = range_plot["series"][1]
        assert [i for i, v in enumerate(cursor) if v == v] == [18]  # NaN elsewhere
        for plot in plots:
            assert plot["ymin"] is not None and plot["ymax"] > plot["ymin"]

        ARTIFACTS.mkdir(exist_ok=True)
        page.page.wait_for_timeout(1500)  # let the 3-D scene settle for the picture
        # Hide the "software WebGL" toast of headless Chromium: it covers the picture.
        page.page.evaluate(
            "() => document.querySelectorAll('[role=alert]').forEach(e => e.remove())"
        )
        page.page.screenshot(path=str(ARTIFACTS / "browse.png"))
        # A metadata filter narrows the list and opens the first sequence that passes.
        dark = next(a for a in session if str(a.characteristics.light) == "dark")
        _choose(page, "light", "dark")
        page.wait_text(f"{dark.acquisition_id} · ")
        page.wait_text(f"frame 0 / {N_FRAMES - 1}")
        page.wait_frame(render_frame(0, dark.frames[0]))
        _choose(page, "light", "any")
        other = next(a for a in session if a is not dark)
        _choose_sequence(page, other.acquisition_id)
        page.wait_frame(render_frame(0, other.frames[0]))

        # Play runs at the recorded rate (~4 s here) and stops on the last frame.
        page.page.get_by_role("button", name="▶ play (space)").click()
        page.wait_text("pause (space)")
        page.wait_text(f"frame {N_FRAMES - 1} / {N_FRAMES - 1}", timeout_ms=60_000)
        page.wait_text("▶ play (space)")
        page.wait_frame(render_frame(N_FRAMES - 1, other.frames[-1]))

        assert page.external_requests() == []
        page.page.close()
    finally:
        server.stop()


def test_collision_toggle_is_saved_and_survives_a_restart(
    session: list[FixtureAcquisition], browser_context: Any, tmp_path: Path
) -> None:
    # One acquisition in its own directory: it opens first, no selecting needed.
    directory = tmp_path / "one"
    directory.mkdir()
    acq = session[1]
    shutil.copy(acq.path, directory / acq.path.name)
    sidecar = directory / f"{acq.acquisition_id}.overrides.json"
    frame = next(i for i, f in enumerate(acq.frames) if f.range_status == 0 and f.range_mm < 2000)
    server = Server(directory)
    try:
        page = Page(browser_context, server.url)
        slider = page.slider_input()
        slider.fill(str(frame))
        slider.press("Enter")
        page.wait_text(f"frame {frame} / ")
        page.page.get_by_role("button", name="toggle collision (C)").click()
        page.wait_text("(edited, rule 1)")
        page.page.get_by_role("button", name="delete frame (X)").click()
        page.wait_text("DELETED")
        edits = parse_overrides(sidecar.read_text(), source=str(sidecar))
        assert edits.frames == {frame: FrameEdit(collision=0, deleted=True)}
        page.page.close()
    finally:
        server.stop()

    server = Server(directory)
    try:
        page = Page(browser_context, server.url)
        slider = page.slider_input()
        slider.fill(str(frame))
        slider.press("Enter")
        page.wait_text(f"frame {frame} / ")
        page.wait_text("(edited, rule 1)")
        page.wait_text("DELETED")
        collision_plot = _plot(page.uplots(), "collision")
        assert collision_plot["series"][0][frame] == 0
        assert collision_plot["series"][2][frame] == 0.5  # the "deleted" marker
        page.page.get_by_role("button", name="undelete frame (X)").click()
        page.page.wait_for_function(
            "() => !document.body.innerText.includes('DELETED')", timeout=20_000
        )
        edits = parse_overrides(sidecar.read_text(), source=str(sidecar))
        assert edits.frames == {frame: FrameEdit(collision=0, deleted=False)}
        assert page.external_requests() == []
        page.page.close()
    finally:
        server.stop()


def _plot(plots: list[dict[str, Any]], series_label: str) -> dict[str, Any]:
    (found,) = [p for p in plots if p["labels"][0] == series_label]
    return found


def _choose(page: Page, label: str, option: str) -> None:
    """Pick an option of a dropdown (a Mantine select: click it, then the option)."""
    select = (
        page.page.locator("label", has_text=label)
        .locator("xpath=ancestor::div[contains(@class,'Flex-root')][1]")
        .locator("input:not([type='hidden'])")
        .first
    )
    select.click()
    page.page.get_by_role("option", name=option, exact=True).click()


def _choose_sequence(page: Page, acquisition_id: str) -> None:
    _choose(page, "sequence", acquisition_id)
    page.wait_text(f"{acquisition_id} · ")

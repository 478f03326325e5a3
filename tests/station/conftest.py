"""Fixtures of the station tests: a real emulator, ``dronet-collect collect`` as a process, and
Debian's headless Chromium driven by Playwright (no browser download)."""

from __future__ import annotations

import base64
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest

from dronet_collect import flights as emulated
from dronet_collect.flights import EmulatorProcess

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[2]
READY = "collect ready url="
FOXGLOVE_READY = "foxglove ready url="
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
]


def require_chromium() -> None:
    if CHROMIUM.exists() or shutil.which("chromium"):
        return
    message = f"Chromium not found at {str(CHROMIUM)!r}; install it with `make system-deps`"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message)
    pytest.skip(message)


def start_emulator(tmp_path: Path, *args: str) -> EmulatorProcess:
    """``emulate --start-on-connect`` (its time starts with the station's connect, so a slow
    station start-up on a busy machine does not leave the emulator behind its schedule)."""
    try:
        return emulated.start_emulator(
            ["--start-on-connect", *args], tmp_path / "truth", tmp_path / "emulator.log"
        )
    except emulated.EmulatedFlightError as error:
        pytest.fail(str(error))


class Station:
    """``dronet-collect collect --out OUT --port 0 ...`` against an emulator."""

    def __init__(self, emulator: EmulatorProcess, out: Path, *args: str) -> None:
        self.out = out
        self.log = out.with_name(out.name + ".collect.log")
        command = [*emulated.dronet_command(), "collect", "--out", str(out), "--port", "0"]
        command += ["--radio", emulator.radio_uri, "--camera", emulator.camera_uri]
        command += ["--connect-timeout", "30", *args]
        self.proc = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT
        )
        assert self.proc.stdout is not None
        lines: list[str] = []
        self.foxglove_url = ""
        self._log = self.log.open("w")
        for line in self.proc.stdout:
            lines.append(line)
            self._log.write(line)
            if line.startswith(FOXGLOVE_READY):
                self.foxglove_url = line.removeprefix(FOXGLOVE_READY).strip()
            if line.startswith(READY):
                self.url = line.removeprefix(READY).split()[0]
                break
        else:
            raise AssertionError("collect exited before it was ready:\n" + "".join(lines))
        assert urlparse(self.url).hostname == "127.0.0.1"
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()

    def stop(self) -> str:
        """SIGTERM (the station finishes a running acquisition), its remaining output."""
        self.proc.terminate()
        try:
            code = self.proc.wait(timeout=60)
            assert code == 0, self.log.read_text()[-3000:]
            return self.log.read_text()
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


@pytest.fixture(scope="module")
def browser_context(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    require_chromium()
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
    """A connected console page."""

    def __init__(self, context: Any, url: str) -> None:
        self.requests: list[str] = []
        self.page = context.new_page()
        self.page.on("request", lambda request: self.requests.append(request.url))
        self.page.goto(url)
        self.page.wait_for_function(
            "() => document.body && document.body.innerText.includes('frame ') "
            "&& !document.body.innerText.includes('Connecting...')",
            timeout=60_000,
        )

    def text(self) -> str:
        return str(self.page.evaluate("() => document.body.innerText"))

    def wait_text(self, text: str, timeout_ms: int = 30_000) -> None:
        self.page.wait_for_function(
            "t => document.body.innerText.includes(t)", arg=text, timeout=timeout_ms
        )

    def click(self, name: str) -> None:
        self.page.get_by_role("button", name=name).click()

    def frame_jpeg(self) -> bytes:
        """The bytes of the camera image shown now (b"" while it is being replaced)."""
        for _ in range(20):
            try:
                return self._frame_jpeg()
            except Exception as err:
                if "fetch" not in str(err):
                    raise
        return b""

    def _frame_jpeg(self) -> bytes:
        encoded = self.page.evaluate(
            """async () => {
                const img = document.querySelector('img[src^="blob:"]');
                if (!img) return '';
                const buf = await (await fetch(img.src)).arrayBuffer();
                let s = ''; const b = new Uint8Array(buf);
                for (let i = 0; i < b.length; i++) s += String.fromCharCode(b[i]);
                return btoa(s);
            }"""
        )
        return base64.b64decode(encoded)

    def uplots(self) -> list[dict[str, Any]]:
        return list(
            self.page.evaluate(
                """() => Object.values(window.__viserTestpoints.uplots).map(u => ({
                    n: u.chart.data[0].length,
                    labels: u.chart.series.slice(1).map(s => s.label),
                    series: u.chart.data.map(s => Array.from(s)),
                }))"""
            )
        )

    def input(self, label: str) -> Any:
        return (
            self.page.locator("label", has_text=label)
            .locator("xpath=ancestor::div[contains(@class,'Flex-root')][1]")
            .locator("input:not([type='hidden'])")
            .first
        )

    def choose(self, label: str, option: str) -> None:
        self.input(label).click()
        self.page.get_by_role("option", name=option, exact=True).click()

    def type_into(self, label: str, value: str) -> None:
        box = self.input(label)
        box.fill(value)
        box.press("Enter")

    def value(self, label: str) -> str:
        return str(self.input(label).input_value())

    def external_requests(self) -> list[str]:
        local = ("http://127.0.0.1:", "ws://127.0.0.1:", "data:", "blob:")
        return [url for url in self.requests if not url.startswith(local)]


def wait_for(predicate: Any, timeout_s: float, what: str, step_s: float = 0.2) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(step_s)


def run_cli(args: Sequence[str], timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dronet_collect", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        cwd=ROOT,
    )

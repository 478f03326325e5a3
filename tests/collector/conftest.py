"""Fixtures of the recording tests: a real emulator process, a real recorder process, node."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

DRONET = str(Path(sys.executable).with_name("dronet-collect"))
NODE_DIR = Path(__file__).with_name("node")
READY_PREFIX = "emulator ready "
# The emulator's executable; another build of it can be tested by pointing this elsewhere.
EMULATE_BIN = os.environ.get("DRONET_EMULATE_BIN", DRONET)


@dataclass
class Emulator:
    proc: subprocess.Popen[str]
    radio_uri: str
    camera_uri: str
    started_s: float  # time.monotonic() when the ready line arrived (sim time started before)
    started_wall_ns: int  # time.time_ns() at the same moment
    truth: Path

    def stop(self, timeout_s: float = 30) -> None:
        """SIGINT (writes the truth) unless it already exited; wait for exit 0."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        assert self.proc.wait(timeout_s) == 0, self.proc.stderr.read() if self.proc.stderr else ""


def start_emulator(tmp_path: Path, *args: str) -> Emulator:
    truth = tmp_path / "truth"
    proc = subprocess.Popen(
        [
            EMULATE_BIN,
            "emulate",
            "--radio-port",
            "0",
            "--camera-port",
            "0",
            "--truth",
            str(truth),
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()  # blocks until ready (or the process dies: "")
    started_s, started_wall_ns = time.monotonic(), time.time_ns()
    if not line.startswith(READY_PREFIX):
        proc.kill()
        pytest.fail(f"emulator did not start: {line!r} {proc.stderr.read() if proc.stderr else ''}")
    fields = dict(part.split("=", 1) for part in line[len(READY_PREFIX) :].split())
    return Emulator(proc, fields["radio"], fields["camera"], started_s, started_wall_ns, truth)


def start_recorder(emulator: Emulator, out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            DRONET,
            "record",
            "--radio",
            emulator.radio_uri,
            "--camera",
            emulator.camera_uri,
            "--out",
            str(out),
            "--connect-timeout",
            "20",
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "COLUMNS": "120"},
    )


def wait_until_recording(
    recorder: subprocess.Popen[str], part: Path, timeout_s: float = 60
) -> None:
    """The recorder creates its ``.mcap.part`` once both links are up."""
    deadline = time.monotonic() + timeout_s
    while not part.exists():
        assert recorder.poll() is None, recorder.stderr.read() if recorder.stderr else ""
        assert time.monotonic() < deadline, f"{part} did not appear within {timeout_s} s"
        time.sleep(0.05)


@pytest.fixture
def emulator_factory(tmp_path: Path) -> Iterator[list[Emulator]]:
    """Started emulators are killed at teardown if a test left them running."""
    started: list[Emulator] = []
    yield started
    for emulator in started:
        if emulator.proc.poll() is None:
            emulator.proc.kill()
            emulator.proc.wait(10)


@pytest.fixture(scope="session")
def node_reader() -> list[str]:
    """``node read_mcap.mjs`` with @mcap/core installed (npm ci into tests/collector/node).

    Without node or npm the test skips, except in CI (CI=true), where it fails.
    """
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        message = "node and npm are needed for the second MCAP reader (@mcap/core)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message + "; CI must have them")
        pytest.skip(message)
    with (NODE_DIR / ".install.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (NODE_DIR / "node_modules" / "@mcap" / "core").exists():
            subprocess.run(
                [npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"],
                cwd=NODE_DIR,
                check=True,
                timeout=600,
            )
    return [node, str(NODE_DIR / "read_mcap.mjs")]


def read_with_node(node_reader: list[str], path: Path) -> dict[str, object]:
    proc = subprocess.run(
        [*node_reader, str(path)], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    doc: dict[str, object] = json.loads(proc.stdout)
    return doc

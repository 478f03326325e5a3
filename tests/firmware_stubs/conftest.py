"""Shared fixtures: start the real ``dronet-collect emulate`` process on ephemeral ports."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

READY = re.compile(
    r"^emulator ready radio=(udp://127\.0\.0\.1:(\d+)) camera=(tcp://127\.0\.0\.1:(\d+))$"
)
SCRIPT = Path(sys.executable).with_name("dronet-collect")


@dataclass
class RunningEmulator:
    proc: subprocess.Popen[str]
    radio_uri: str
    camera_port: int
    truth: Path

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGTERM, wait; the emulator writes its truth and exits 0."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout_s)


def start_emulator(tmp_path: Path, *args: str, via_root: bool = False) -> RunningEmulator:
    """``python -m firmware_stubs`` (fast start), or the real ``dronet-collect emulate``."""
    truth = tmp_path / "truth"
    command = [str(SCRIPT), "emulate"] if via_root else [sys.executable, "-m", "firmware_stubs"]
    proc = subprocess.Popen(
        [*command, "--radio-port", "0", "--camera-port", "0", "--truth", str(truth), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    match = READY.match(line)
    if match is None:
        proc.kill()
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"no readiness line, got {line!r}; stderr: {err}")
    return RunningEmulator(proc, match.group(1), int(match.group(4)), truth)


@pytest.fixture
def emulator_factory(tmp_path: Path) -> Iterator[object]:
    started: list[RunningEmulator] = []

    def factory(*args: str, via_root: bool = False) -> RunningEmulator:
        emu = start_emulator(tmp_path / f"run{len(started)}", *args, via_root=via_root)
        started.append(emu)
        return emu

    yield factory
    for emu in started:
        if emu.proc.poll() is None:
            emu.proc.kill()
            emu.proc.wait(timeout=10)

"""Shared fixtures: start the real ``dronet-collect emulate`` process on ephemeral ports."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dronet_collect import flights as emulated
from dronet_collect.flights import EmulatorProcess

SCRIPT = Path(sys.executable).with_name("dronet-collect")
RunningEmulator = EmulatorProcess


def start_emulator(tmp_path: Path, *args: str, via_root: bool = False) -> RunningEmulator:
    """``python -m firmware_stubs`` (fast start), or the real ``dronet-collect emulate``."""
    command = [str(SCRIPT), "emulate"] if via_root else [sys.executable, "-m", "firmware_stubs"]
    return emulated.start_emulator(
        args, tmp_path / "truth", tmp_path / "emulator.log", program=command
    )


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

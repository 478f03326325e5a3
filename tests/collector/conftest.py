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
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from dronet_collect import flights as emulated
from dronet_collect.flights import EmulatorProcess

DRONET = str(Path(sys.executable).with_name("dronet-collect"))
NODE_DIR = Path(__file__).with_name("node")
# The emulator's executable; another build of it can be tested by pointing this elsewhere.
EMULATE_BIN = os.environ.get("DRONET_EMULATE_BIN")

Emulator = EmulatorProcess


def start_emulator(tmp_path: Path, *args: str) -> Emulator:
    """``emulate`` with its truth in ``tmp_path/truth`` and its log beside it."""
    program = [EMULATE_BIN, "emulate"] if EMULATE_BIN else None
    try:
        return emulated.start_emulator(
            args, tmp_path / "truth", tmp_path / "emulator.log", program=program
        )
    except emulated.EmulatedFlightError as error:
        pytest.fail(str(error))


def start_recorder(emulator: Emulator, out: Path, *args: str) -> subprocess.Popen[str]:
    """``record`` against ``emulator``, its output on pipes (``communicate`` reads them)."""
    return emulated.start_recorder(emulator, out, args, connect_timeout_s=20)


def wait_until_recording(
    recorder: subprocess.Popen[str], part: Path, timeout_s: float = 60
) -> None:
    try:
        emulated.wait_until_recording(recorder, part, timeout_s)
    except emulated.EmulatedFlightError as error:
        err = recorder.stderr.read() if recorder.stderr and recorder.poll() is not None else ""
        pytest.fail(f"{error}: {err[-800:]}")


def land(
    emulator: Emulator, recorder: subprocess.Popen[str], grace_s: float = 0.5
) -> tuple[str, str]:
    """End a flight: stop the emulator (it writes its truth), give the recorder ``grace_s`` to
    drain its sockets, SIGINT it (it finishes the file); the recorder's (stdout, stderr)."""
    assert emulator.stop() == 0, emulator.log_tail()
    time.sleep(grace_s)
    recorder.send_signal(signal.SIGINT)
    return recorder.communicate(timeout=60)


def inspect_json(path: Path) -> dict[str, Any]:
    """What ``dronet-collect inspect PATH --json`` prints, parsed (the command must succeed)."""
    proc = subprocess.run(
        [DRONET, "inspect", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


@contextmanager
def flying(emulator: Emulator, recorder: subprocess.Popen[str]) -> Iterator[None]:
    """Whatever happens in the block, neither process outlives it."""
    try:
        yield
    finally:
        emulated.kill_all(recorder, emulator.proc)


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
        modules = NODE_DIR / "node_modules"
        if not all((modules / name).exists() for name in ("@mcap/core", "fzstd", "protobufjs")):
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


def read_as_foxglove(node_reader: list[str], path: Path) -> dict[str, dict[str, Any]]:
    """Per topic, what ``foxglove_check.mjs`` found: the channel parsed by Foxglove's rules
    (``parsed``, ``error``), messages ``decoded`` / ``failed``, ``inexactMessages`` (a JSON
    number the decode changed) with examples in ``inexact``."""
    proc = subprocess.run(
        [node_reader[0], str(NODE_DIR / "foxglove_check.mjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    topics: dict[str, dict[str, Any]] = json.loads(proc.stdout)["topics"]
    return topics


def assert_foxglove_reads_everything(
    topics: dict[str, dict[str, Any]], counts: dict[str, int]
) -> None:
    """Every channel parses, every message decodes, no number differs from its bytes."""
    assert set(topics) >= set(counts), set(counts) - set(topics)
    for topic, found in topics.items():
        assert found["parsed"] and found["error"] is None, (topic, found["error"])
        assert found["decoded"] == counts.get(topic, 0) and found["failed"] == 0, (topic, found)
        assert found.get("inexactMessages", 0) == 0, (topic, found["inexact"])

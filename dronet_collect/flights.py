"""Adapter. An emulated drone and a recorder as processes, started, watched and stopped the way
a user runs them; the one definition the demo, the end-to-end tests and the benchmarks use."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from collector.errors import RecordingError

READY_PREFIX = "emulator ready "
START_TIMEOUT_S = 90.0  # starting is the CPU-heavy part; a loaded 2-core box needs margin
LOG_TAIL_CHARS = 800


class EmulatedFlightError(RecordingError):
    """The emulator or the recorder of an emulated flight did not start."""


def dronet_command() -> list[str]:
    """This very dronet-collect, whichever way it was installed."""
    return [sys.executable, "-m", "dronet_collect"]


@dataclass
class EmulatorProcess:
    """A running ``emulate`` process and the URIs of its readiness line."""

    proc: subprocess.Popen[str]
    radio_uri: str
    camera_uri: str
    truth: Path
    log: Path
    started_s: float  # time.monotonic() when the ready line arrived (sim time began before)
    started_wall_ns: int  # time.time_ns() at that moment

    @property
    def camera_port(self) -> int:
        return int(self.camera_uri.rsplit(":", 1)[1])

    def stop(self, timeout_s: float = 60.0) -> int:
        """SIGINT (the emulator then writes its truth) unless it exited; its exit code."""
        return stop_process(self.proc, timeout_s)

    def log_tail(self) -> str:
        return _tail(self.log)


def _tail(path: Path) -> str:
    try:
        return path.read_text(errors="replace")[-LOG_TAIL_CHARS:]
    except OSError:
        return ""


def _pump(stream: IO[str], log: IO[str], lines: queue.Queue[str]) -> None:
    for line in stream:
        log.write(line)
        log.flush()
        lines.put(line)


def start_emulator(
    args: Sequence[str],
    truth: Path,
    log: Path,
    *,
    program: Sequence[str] | None = None,
    timeout_s: float = START_TIMEOUT_S,
) -> EmulatorProcess:
    """Start ``emulate --radio-port 0 --camera-port 0 --truth TRUTH ARGS`` (stdout and stderr
    to ``log``) and return once its readiness line names both servers. ``program`` replaces
    ``dronet-collect emulate`` (e.g. another build of the emulator)."""
    command = [*(program or [*dronet_command(), "emulate"])]
    command += ["--radio-port", "0", "--camera-port", "0", "--truth", str(truth), *args]
    log.parent.mkdir(parents=True, exist_ok=True)
    log_file = log.open("w")
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=log_file, text=True)
    assert proc.stdout is not None
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_pump, args=(proc.stdout, log_file, lines), daemon=True).start()
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                proc.wait(10)
                raise EmulatedFlightError(
                    f"the emulator did not start within {timeout_s:g} s; see {str(log)!r}: "
                    + _tail(log).strip().replace("\n", " | ")[-300:]
                ) from None
            continue
        if line.startswith(READY_PREFIX):
            fields = dict(part.split("=", 1) for part in line[len(READY_PREFIX) :].split())
            return EmulatorProcess(
                proc,
                fields["radio"],
                fields["camera"],
                truth,
                log,
                time.monotonic(),
                time.time_ns(),
            )


def start_recorder(
    emulator: EmulatorProcess,
    out: Path,
    args: Sequence[str],
    log: Path | None = None,
    *,
    connect_timeout_s: float = 30.0,
) -> subprocess.Popen[str]:
    """Start ``record --radio R --camera C --out OUT ARGS`` against ``emulator``. Its output
    goes to ``log``, or to pipes (read them with ``communicate``) when ``log`` is None."""
    command = [*dronet_command(), "record", "--radio", emulator.radio_uri]
    command += ["--camera", emulator.camera_uri, "--out", str(out)]
    command += ["--connect-timeout", f"{connect_timeout_s:g}", *args]
    env = {**os.environ, "COLUMNS": "120"}
    if log is None:
        return subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as log_file:  # the child keeps its own descriptor
        return subprocess.Popen(
            command, stdout=log_file, stderr=subprocess.STDOUT, text=True, env=env
        )


def wait_until_recording(
    recorder: subprocess.Popen[str], part: Path, timeout_s: float = START_TIMEOUT_S
) -> None:
    """Return once the recorder has both links up: it creates its ``.mcap.part`` then."""
    deadline = time.monotonic() + timeout_s
    while not part.exists():
        if recorder.poll() is not None:
            raise EmulatedFlightError(
                f"the recorder exited with {recorder.returncode} before {str(part)!r} appeared"
            )
        if time.monotonic() > deadline:
            raise EmulatedFlightError(f"{str(part)!r} did not appear within {timeout_s:g} s")
        time.sleep(0.02)


def stop_process(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> int:
    """SIGINT unless it exited, wait ``timeout_s``, then kill; the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(10)


def kill_all(*procs: subprocess.Popen[str]) -> None:
    """Kill whatever is still running (a teardown's safety net)."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)

"""`dronet-collect record` failing fast and cleanly when nothing answers."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

DRONET = str(Path(sys.executable).with_name("dronet-collect"))


def free_port(kind: int) -> int:
    """A loopback port nobody listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@pytest.mark.slow
def test_nothing_listening_exits_2_within_the_timeout_naming_the_uri(tmp_path: Path) -> None:
    radio = f"udp://127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    camera = f"tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    out = tmp_path / "sessions"
    start = time.monotonic()  # the interpreter's start-up on this (maybe loaded) box, as baseline
    subprocess.run([DRONET, "--version"], capture_output=True, timeout=120, check=True)
    startup_s = time.monotonic() - start
    start = time.monotonic()
    proc = subprocess.run(
        [
            DRONET,
            "record",
            "--radio",
            radio,
            "--camera",
            camera,
            "--out",
            str(out),
            "--connect-timeout",
            "2",
            "--duration",
            "600",  # a recorder without its own timeout would still be waiting at 60 s
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    elapsed = time.monotonic() - start
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and radio in lines[0], proc.stderr
    # the timeout + start-up (record imports cflib, heavier than --version) + slack for a loaded box
    assert elapsed < 2 + 3 * startup_s + 8, (elapsed, startup_s)
    assert not out.exists() or not list(out.iterdir())  # nothing partial


@pytest.mark.slow
def test_a_camera_uri_that_is_not_tcp_is_refused(tmp_path: Path) -> None:
    proc = subprocess.run(
        [DRONET, "record", "--camera", "http://127.0.0.1:5000", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "http://127.0.0.1:5000" in proc.stderr and proc.stderr.count("\n") == 1

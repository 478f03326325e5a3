"""Pure. The emulator's settings: everything ``dronet-collect emulate`` takes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from firmware_stubs.faults import Faults
from schemas.wire import CameraProtocol


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """Everything ``dronet-collect emulate`` takes."""

    scenario: str
    seed: int = 0
    time_scale: float = 1.0
    fps: float = 10.0
    radio_port: int = 19850
    camera_port: int = 5000
    duration_s: float | None = None  # simulated seconds since process start
    truth_dir: Path | None = None
    faults: Faults = field(default_factory=Faults)
    # Simulated time stands still at 0 until the first client (a UDP datagram or a TCP
    # connection) arrives, then runs: timed faults (``*_s``) and ``duration_s`` count from the
    # recorder's connect, not from a process start a loaded box may have delayed by seconds.
    # Off by default: a real drone's clock runs from power-on whoever listens.
    start_on_connect: bool = False
    # "scripted": the built-in pilot flies and setpoints are ignored; "remote": the drone sits
    # on the floor until armed and flown through the link (cflib's commander), like a real one
    pilot: str = "scripted"
    # which AI-deck firmware streams the camera: pulp-dronet's (GPIO tick) or Bitcraze's CPX
    camera_protocol: CameraProtocol = CameraProtocol.PULP

"""Adapter. ``dronet-collect`` sub-commands of the emulated hardware (``emulate``)."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from firmware_stubs.faults import check_protocol, describe_faults, parse_faults
from firmware_stubs.world.scenarios import DEFAULT_SCENARIO, SCENARIOS
from schemas.wire import DEFAULT_CAMERA_PORT, DEFAULT_RADIO_PORT, NOMINAL_FPS
from schemas.wire import camera_protocol as camera_protocol_of

app = typer.Typer()


def _print_ready(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


@app.command()
def emulate(
    scenario: Annotated[
        str, typer.Option(help="Floor plan and flight; see --list-scenarios.")
    ] = DEFAULT_SCENARIO,
    seed: Annotated[
        int, typer.Option(min=0, help="Same (scenario, seed) = byte-identical frames.")
    ] = 0,
    time_scale: Annotated[
        float,
        typer.Option(
            min=0.01, max=1000.0, help="Run the simulated world K times faster than the wall clock."
        ),
    ] = 1.0,
    fps: Annotated[
        float, typer.Option(min=0.1, max=1000.0, help="Camera frames per second (simulated).")
    ] = NOMINAL_FPS,
    radio_port: Annotated[
        int,
        typer.Option(
            min=0, max=65535, help="UDP port of the STM32 on 127.0.0.1 (0 = any free port)."
        ),
    ] = DEFAULT_RADIO_PORT,
    camera_port: Annotated[
        int,
        typer.Option(
            min=0, max=65535, help="TCP port of the AI-deck stream on 127.0.0.1 (0 = any free)."
        ),
    ] = DEFAULT_CAMERA_PORT,
    duration: Annotated[
        float | None, typer.Option(min=0.1, help="Stop after this many simulated seconds.")
    ] = None,
    truth: Annotated[
        Path | None,
        typer.Option(file_okay=False, help="Write frames.parquet and samples.parquet here."),
    ] = None,
    fault: Annotated[
        list[str] | None, typer.Option(help="NAME=VALUE, repeatable; see --list-faults.")
    ] = None,
    start_on_connect: Annotated[
        bool,
        typer.Option(
            help="Hold simulated time at 0 until the first client (radio or camera) connects: "
            "timed faults and --duration then count from the recorder's connect. Default: from "
            "the process start, like a drone's clock from power-on."
        ),
    ] = False,
    pilot: Annotated[
        str,
        typer.Option(
            help="scripted: the built-in pilot flies (setpoints are ignored); remote: the drone "
            "waits on the floor until armed and flown through the link (cflib's commander)."
        ),
    ] = "scripted",
    camera_protocol: Annotated[
        str,
        typer.Option(
            help="pulp: the pulp-dronet frame streamer (GPIO tick in every frame); cpx: "
            "Bitcraze's stock wifi-img-streamer (CPX packets, no tick)."
        ),
    ] = "pulp",
    list_scenarios: Annotated[
        bool, typer.Option("--list-scenarios", help="Print the scenarios and exit.")
    ] = False,
    list_faults: Annotated[
        bool, typer.Option("--list-faults", help="Print the fault switches and exit.")
    ] = False,
) -> None:
    """Emulate a Crazyflie 2.1 + AI-deck: the STM32 over CRTP/UDP for cflib, the GAP8 JPEG
    stream over TCP, one simulated world.

    Prints `emulator ready radio=udp://127.0.0.1:P camera=tcp://127.0.0.1:P` once both listen.
    """
    if list_scenarios:
        for spec in SCENARIOS.values():
            ch = spec.characteristics
            typer.echo(
                f"{spec.name:22s} {ch.scenario}/{ch.path}/{ch.obstacles}/{ch.behaviour}/"
                f"{ch.light}/{ch.height_m} m  {spec.summary}"
            )
        return
    if list_faults:
        for name, default, text in describe_faults():
            typer.echo(f"{name:18s} default {default:8s} {text}")
        return
    protocol = camera_protocol_of(camera_protocol)
    faults = parse_faults(fault or [])
    check_protocol(faults, protocol)
    from firmware_stubs.config import EmulatorConfig
    from firmware_stubs.server import Emulator  # cv2, pyarrow: when emulating

    config = EmulatorConfig(
        scenario=scenario,
        seed=seed,
        time_scale=time_scale,
        fps=fps,
        radio_port=radio_port,
        camera_port=camera_port,
        duration_s=duration,
        truth_dir=truth,
        faults=faults,
        start_on_connect=start_on_connect,
        pilot=pilot,
        camera_protocol=protocol,
    )
    emulator = Emulator(config)

    def _stop(signum: int, frame: object) -> None:
        emulator.request_stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    emulator.serve(on_ready=_print_ready)

"""Adapter. The ``dronet-collect demo`` command (a shell over :func:`dronet_collect.demo.run_demo`,
imported when the command runs so other commands start fast)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer()


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (replaced if a demo's).")
    ] = Path("demo-output"),
    acquisitions: Annotated[int, typer.Option(min=1, help="Emulated flights to record.")] = 6,
    duration: Annotated[float, typer.Option(min=1.0, help="Simulated seconds per flight.")] = 30.0,
    time_scale: Annotated[
        float, typer.Option(min=0.1, help="Simulated time runs K x faster.")
    ] = 2.0,
    parallel: Annotated[int, typer.Option(min=1, help="Flights recorded at the same time.")] = 2,
    seed: Annotated[int, typer.Option(help="Seed of the flights and of the build.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Build worker processes.")] = 2,
    pilot: Annotated[
        str,
        typer.Option(
            help="autopilot: the recorder flies each emulated drone (emulate --pilot remote); "
            "scripted: the emulator's own pilot flies and the recorder only listens."
        ),
    ] = "scripted",
) -> None:
    """Emulate several flights across scenarios, record them through the real sockets with the
    real recorder, build the dataset, export the PULP-Dronet layout, print a summary."""
    from dronet_collect.demo import DemoError, DemoSettings, run_demo

    if pilot not in ("autopilot", "scripted"):
        raise DemoError(f"unknown --pilot {pilot!r}; choose autopilot or scripted")
    run_demo(DemoSettings(out, acquisitions, duration, time_scale, parallel, seed, workers, pilot))

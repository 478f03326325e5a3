"""Adapter. ``dronet-collect collect``: the collection station's web console on one live link."""

from __future__ import annotations

import datetime as dt
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from schemas.wire import DEFAULT_CAMERA_URI, DEFAULT_RADIO_URI, REAL_CAMERA_URI, REAL_RADIO_URI

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 8090

app = typer.Typer()


@app.command("collect")
def collect_command(
    out: Annotated[Path, typer.Option("--out", help="The session folder (created if absent).")],
    radio: Annotated[
        str,
        typer.Option(
            help=f"cflib URI of the STM32: {DEFAULT_RADIO_URI} (emulator), {REAL_RADIO_URI}."
        ),
    ] = DEFAULT_RADIO_URI,
    camera: Annotated[
        str,
        typer.Option(help=f"AI-deck stream: {DEFAULT_CAMERA_URI} (emulator), {REAL_CAMERA_URI}."),
    ] = DEFAULT_CAMERA_URI,
    config: Annotated[
        Path | None,
        typer.Option(
            exists=True,
            dir_okay=False,
            help="The TOML build config whose labelling rule the console shows (default: the "
            "build's defaults).",
        ),
    ] = None,
    meta: Annotated[
        list[str] | None,
        typer.Option(
            help="KEY=VALUE: the form's first characteristics (light=dark); record.key=VALUE: "
            "a metadata record of every acquisition (emulator.time_scale=4). Repeatable.",
        ),
    ] = None,
    host: Annotated[
        str, typer.Option(help="Address to bind; loopback unless you mean to share.")
    ] = LOOPBACK,
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="Port (0 = any free port).")
    ] = DEFAULT_PORT,
    foxglove: Annotated[
        bool,
        typer.Option(
            "--foxglove",
            help="Also serve the live topics to the Foxglove app (WebSocket, foxglove-sdk).",
        ),
    ] = False,
    foxglove_port: Annotated[
        int, typer.Option(min=0, max=65535, help="The Foxglove WebSocket port (0 = any).")
    ] = 8765,
    connect_timeout: Annotated[
        float, typer.Option(min=0.1, help="Seconds to wait for each link to answer.")
    ] = 10.0,
    pilot: Annotated[
        str,
        typer.Option(
            help="Who flies: none (someone else, e.g. cfclient), keyboard (this page's keys), "
            "gamepad (SDL2), autopilot (from the ToF and camera; a test mode on a real drone). "
            "Kill: the red button or K / space on the page, the pad's kill button, or a second "
            "Ctrl-C (the first one lands, then stops)."
        ),
    ] = "none",
    pilot_config: Annotated[
        Path | None,
        typer.Option(
            exists=True, dir_okay=False, help="Gamepad mapping TOML (`map-controls` writes one)."
        ),
    ] = None,
) -> None:
    """Fly, watch and record a session's acquisitions in one web page (Record / Stop, then
    Keep / Discard). Closing the page is not a kill: K or the red button is."""
    from collector.metadata import build_metadata
    from collector.pilot.run import AUTOPILOT_ON_A_DRONE, PilotKind, pilot_settings
    from dronet_collect.station.app import Station, StationConfig  # viser, cflib: only here
    from dronet_collect.station.fly import station_kind
    from formats.address import check_listen_address
    from labeling.cli import load_config
    from schemas import topics
    from schemas.acquisition import Characteristics

    check_listen_address(host, port)
    if foxglove:
        check_listen_address(host, foxglove_port, option="--host (Foxglove)")
    records = build_metadata(meta or [], None, source="--meta", today="")
    form = {k: v for k, v in records.pop(topics.META_ACQUISITION, {}).items() if v}
    build = load_config(config, None)
    settings = pilot_settings(
        station_kind(pilot),
        mapping_toml=pilot_config.read_text() if pilot_config is not None else None,
        mapping_source=str(pilot_config),
        metadata={**records, topics.META_ACQUISITION: form},
    )
    on_a_drone = not radio.startswith("udp://")
    if settings is not None and settings.kind is PilotKind.AUTOPILOT and on_a_drone:
        typer.echo(f"dronet-collect: warning: {AUTOPILOT_ON_A_DRONE}", err=True)
    if host != LOOPBACK:
        typer.echo(f"warning: serving on {host!r}, reachable from other machines", err=True)
    stop = threading.Event()
    station: Station | None = None

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        if stop.is_set() and station is not None and station.pilot is not None:
            station.pilot.request_kill(f"a second {signal.Signals(signum).name}")
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    station = Station(
        StationConfig(
            out=out,
            radio_uri=radio,
            camera_uri=camera,
            build=build,
            records=records,
            host=host,
            port=port,
            connect_timeout_s=connect_timeout,
            pilot=settings,
        )
    )
    try:
        if form:  # --meta KEY=VALUE over the remembered characteristics
            station.view.set_form(Characteristics.from_metadata(station.form_values() | form))
        station.connect(cancel=stop)
        bridge = None
        if foxglove:
            from dronet_collect.station.foxglove_live import FoxgloveBridge

            bridge = FoxgloveBridge(station.link, host=host, port=foxglove_port)
            sys.stdout.write(f"foxglove ready url=ws://{host}:{bridge.port}/\n")
        sys.stdout.write(f"collect ready url=http://{host}:{station.port}/ out={out}\n")
        sys.stdout.flush()
        while not stop.wait(0.5):
            pass
        if bridge is not None:
            bridge.close()
    finally:
        station.close(f"station stop ({'signal' if stop.is_set() else 'error'})")
    typer.echo(f"session {out}: {dt.datetime.now(dt.UTC):%H:%M:%S} stopped")

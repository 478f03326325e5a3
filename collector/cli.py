"""Adapter. ``dronet-collect`` sub-commands of the recording stage (``record``, ``inspect``,
``recover``)."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated

import typer

from collector.errors import RecordingError
from collector.metadata import build_metadata
from schemas import topics
from schemas.wire import (
    DEFAULT_CAMERA_URI,
    DEFAULT_RADIO_URI,
    REAL_CAMERA_URI,
    REAL_RADIO_URI,
    CameraProtocol,
)
from schemas.wire import camera_protocol as camera_protocol_of

EXIT_LOST = 3

MAX_NAME_BYTES = 200  # NAME.mcap.part and NAME.overrides.json stay under the usual 255


app = typer.Typer()


def check_name(stem: str) -> None:
    """An acquisition id is a plain, printable file stem of at most MAX_NAME_BYTES bytes."""
    if (
        not stem
        or "/" in stem
        or "\\" in stem
        or stem.startswith(".")
        or not stem.isprintable()
        or len(stem.encode()) > MAX_NAME_BYTES
    ):
        raise RecordingError(
            f"bad --name {stem[:40]!r}{'...' if len(stem) > 40 else ''}; use a plain, printable "
            f"file stem of at most {MAX_NAME_BYTES} bytes like 'corridor-01'"
        )


def read_text_file(path: Path, option: str) -> str:
    """A small UTF-8 text file an option names (a TOML), or one line saying why not."""
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise RecordingError(
            f"{option} {str(path)!r} is not UTF-8 text (byte {err.start}); give a TOML file"
        ) from err
    except OSError as err:
        raise RecordingError(f"cannot read {option} {str(path)!r}: {err.strerror or err}") from err


@app.command("record")
def record_command(
    out: Annotated[Path, typer.Option("--out", help="Directory of the recordings.")],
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
    duration: Annotated[
        float | None,
        typer.Option(min=0.1, help="Seconds to record; default: until Ctrl-C / SIGTERM."),
    ] = None,
    name: Annotated[
        str | None,
        typer.Option(help="File stem = acquisition id; default acq-<UTC date-time>."),
    ] = None,
    meta: Annotated[
        list[str] | None,
        typer.Option(
            help="KEY=VALUE acquisition characteristic (light=dark), or record.key=VALUE "
            "for another metadata record (emulator.seed=7). Repeatable."
        ),
    ] = None,
    meta_file: Annotated[
        Path | None,
        typer.Option(exists=True, dir_okay=False, help="TOML: characteristics, [record] tables."),
    ] = None,
    connect_timeout: Annotated[
        float, typer.Option(min=0.1, help="Seconds to wait for each link to answer.")
    ] = 10.0,
    pilot: Annotated[
        str,
        typer.Option(
            help="Who flies: none (someone else, e.g. cfclient), gamepad (SDL2), keyboard (this "
            "terminal), autopilot (from the ToF and camera; a test mode on a real drone). "
            "Kill: the kill button / space, or Ctrl-C."
        ),
    ] = "none",
    pilot_config: Annotated[
        Path | None,
        typer.Option(
            exists=True, dir_okay=False, help="Gamepad mapping TOML (`map-controls` writes one)."
        ),
    ] = None,
    camera_protocol: Annotated[
        str,
        typer.Option(
            help="pulp: the pulp-dronet frame streamer (GPIO tick in every frame); cpx: "
            "Bitcraze's stock wifi-img-streamer (CPX packets, no tick)."
        ),
    ] = "pulp",
) -> None:
    """Record one acquisition from the drone (or `emulate`) into OUT/NAME.mcap."""
    from collector.pilot.run import AUTOPILOT_ON_A_DRONE, PilotKind, pilot_settings
    from collector.recorder import record
    from collector.session import RecordConfig  # cflib, mcap: only when recording
    from collector.sync.online import recorder_matcher

    protocol = camera_protocol_of(camera_protocol)
    now = dt.datetime.now(dt.UTC)
    stem = name or f"acq-{now:%Y%m%dT%H%M%SZ}"
    check_name(stem)
    toml_text = read_text_file(meta_file, "--meta-file") if meta_file is not None else None
    metadata = build_metadata(
        meta or [], toml_text, source=str(meta_file), today=now.date().isoformat()
    )
    settings = pilot_settings(
        pilot,
        mapping_toml=read_text_file(pilot_config, "--pilot-config") if pilot_config else None,
        mapping_source=str(pilot_config),
        metadata=metadata,
    )
    if settings is not None and settings.kind is PilotKind.AUTOPILOT:
        if not radio.startswith("udp://"):
            typer.echo(f"dronet-collect: warning: {AUTOPILOT_ON_A_DRONE}", err=True)
        acquisition = metadata.get(topics.META_ACQUISITION, {})
        if not acquisition.get("pilot"):
            metadata = {**metadata, topics.META_ACQUISITION: {**acquisition, "pilot": "autopilot"}}
    config = RecordConfig(
        radio_uri=radio,
        camera_uri=camera,
        out_dir=out,
        name=stem,
        duration_s=duration,
        connect_timeout_s=connect_timeout,
        metadata=metadata,
        pilot=settings,
        camera_protocol=protocol,
    )
    matcher = None  # the tick engine has no tick to match a CPX frame on
    if protocol is CameraProtocol.PULP:
        matcher = recorder_matcher(config.blocks, config.metadata)
    result = record(config, matcher=matcher)
    typer.echo(result.summary_line())


@app.command("inspect")
def inspect_command(
    file: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="Any MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of text.")] = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the sync residual histogram (PNG) here.")
    ] = None,
) -> None:
    """Duration, messages and rates per topic, gaps, anomalies and metadata of an MCAP file,
    and its sync quality (drift, latency, residual percentiles, unmatched frames)."""
    from collector.inspect import DAMAGED_CHUNK, format_inspection, inspect_file
    from collector.sync.quality import format_sync_quality, sync_quality
    from collector.sync.recording_io import read_matches

    checked = None
    if plot is not None:
        from collector.sync.plot import is_plot
        from formats.outputs import check_output

        checked = check_output(
            plot,
            [file],
            option="--plot",
            overwrite=True,
            kind="a plot written by `dronet-collect inspect --plot`",
            ours=is_plot,
        )
    result = inspect_file(file)
    matches, sync_metadata = read_matches(file)
    quality = sync_quality(matches, sync_metadata)
    if plot is not None:
        from collector.sync.plot import write_residual_histogram  # matplotlib

        write_residual_histogram(plot, matches, quality, file.name)
        if checked is not None and checked.replaced_line() is not None:
            typer.echo(checked.replaced_line(), err=True)
    if as_json:
        typer.echo(json.dumps({**json.loads(result.to_json()), "sync": quality.to_dict()}))
    else:
        typer.echo("\n".join([*format_inspection(result), *format_sync_quality(quality)]))
    damaged = result.anomalies.get(DAMAGED_CHUNK, 0)
    if damaged:  # the last line says it: the counts above include suspect messages
        typer.echo(
            f"damaged: {damaged} chunks of {file} fail their CRC or do not decompress; their "
            f"messages are counted above but may be wrong: `dronet-collect recover {file} -o "
            "OUT.mcap` keeps the intact chunks",
            err=as_json,
        )


@app.command("recover")
def recover_command(
    source: Annotated[
        Path, typer.Argument(exists=True, dir_okay=False, help="Truncated or damaged MCAP.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="The complete MCAP to write.")],
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by an earlier recover.")
    ] = False,
) -> None:
    """Salvage a crashed recording (e.g. NAME.mcap.part) into a complete MCAP file.

    Exit 0 when nothing was lost, 3 when something was (the kept part is written anyway).
    """
    from collector.recover import recover_file
    from collector.sync.cli import check_mcap_output

    checked = check_mcap_output(out, source, "recover", overwrite=overwrite)
    report = recover_file(source, out)
    if checked.replaced_line() is not None:
        typer.echo(checked.replaced_line())
    typer.echo(f"wrote {out}")
    typer.echo("\n".join(report.summary_lines()))
    if report.lost_anything:
        raise typer.Exit(EXIT_LOST)


@app.command("map-controls")
def map_controls_command(
    out: Annotated[Path, typer.Option("--out", help="The mapping TOML to write.")],
    device: Annotated[
        str, typer.Option(help="Part of the gamepad's name (default: the first one SDL sees).")
    ] = "",
    joystick: Annotated[
        bool,
        typer.Option(
            "--joystick", help="Map raw joystick indices even if SDL knows the pad's layout."
        ),
    ] = False,
    timeout: Annotated[float, typer.Option(min=1.0, help="Seconds to wait at each prompt.")] = 30.0,
) -> None:
    """Map a new gamepad: move each stick and press each button when asked; writes OUT, for
    `record --pilot gamepad --pilot-config OUT`."""
    from collector.pilot.map_controls import map_controls, write_mapping
    from formats.outputs import check_output

    def is_mapping(path: Path) -> bool:  # what write_mapping writes first
        try:
            with path.open("rb") as stream:
                return stream.read(30) == b"# dronet-collect pilot mapping"
        except OSError:
            return False

    check_output(  # before the questions: an answer never goes over someone's file
        out,
        [],
        option="--out",
        overwrite=True,
        kind="a mapping map-controls wrote",
        ours=is_mapping,
    )
    mapping = map_controls(
        device=device, joystick=joystick, prompt=lambda text: typer.echo(text), timeout_s=timeout
    )
    write_mapping(out, mapping)
    typer.echo(f"wrote {out}")

"""Adapter. ``dronet-collect resync``: recompute a recording's ``/sync/match`` into a new file."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from collector.errors import SyncError
from collector.sync import RANGE_VAR, SyncConfig, synchronise
from collector.sync.match import SyncMatch
from collector.sync.quality import (
    format_sync_quality,
    implausible_epochs,
    measured_time_scale,
    sync_quality,
    time_scale_problem,
)
from collector.sync.recording_io import config_for, read_recording, write_resynced, written_by
from formats.outputs import OutputCheck, check_output

app = typer.Typer()


def default_out(path: Path) -> Path:
    """``flight.mcap`` → ``flight.resync.mcap`` beside it."""
    return path.with_name(f"{path.stem}.resync{path.suffix}")


@app.command("resync")
def resync_command(
    file: Annotated[
        Path, typer.Argument(exists=True, dir_okay=False, help="A recording (NAME.mcap).")
    ],
    out: Annotated[
        Path | None,
        typer.Option("-o", "--out", help="The new file (default: NAME.resync.mcap beside it)."),
    ] = None,
    latency_ms: Annotated[
        float | None,
        typer.Option(help="Image latency of a calibrated drone; default: estimated."),
    ] = None,
    max_gap_ms: Annotated[
        float, typer.Option(help="Frames with no state this close are unmatched.")
    ] = 30.0,
    image_motion: Annotated[
        bool,
        typer.Option(
            help="Decode the JPEGs to estimate the latency from image motion; "
            "--no-image-motion reproduces a recorder that did not pass images to its matcher."
        ),
    ] = True,
    time_scale: Annotated[
        float | None,
        typer.Option(help="Emulator --time-scale (default: from the emulator metadata, else 1)."),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by an earlier resync.")
    ] = False,
) -> None:
    """Match every frame to the state stream again and write the recording with the new
    /sync/match channel and sync metadata (the source file is not touched)."""
    checked = check_mcap_output(out or default_out(file), file, "resync", overwrite=overwrite)
    target = checked.path
    if not math.isfinite(max_gap_ms) or max_gap_ms <= 0:
        raise SyncError(f"--max-gap-ms {max_gap_ms!r} must be a number > 0 (milliseconds)")
    if latency_ms is not None and (not math.isfinite(latency_ms) or latency_ms < 0):
        raise SyncError(f"--latency-ms {latency_ms!r} must be a number >= 0 (milliseconds)")
    if time_scale is not None and (not math.isfinite(time_scale) or time_scale <= 0):
        raise SyncError(f"--time-scale {time_scale!r} must be a number > 0")
    with Progress(transient=True) as progress:
        task = progress.add_task("reading", total=None)
        base = SyncConfig(
            max_gap_ns=round(max_gap_ms * 1e6),
            latency_ns=None if latency_ms is None else round(latency_ms * 1e6),
        )
        if time_scale is not None:
            base = replace(base, time_scale=time_scale)
        matches, metadata = resync_file(
            file,
            target,
            base,
            image_motion=image_motion,
            progress=lambda what, n: progress.update(task, description=what, advance=n),
        )
    if checked.replaced_line() is not None:
        typer.echo(checked.replaced_line())
    typer.echo(f"wrote {target}")
    typer.echo("\n".join(format_sync_quality(sync_quality(matches, metadata))))


def check_mcap_output(out: Path, source: Path, command: str, *, overwrite: bool) -> OutputCheck:
    """The output rule for a file ``command`` writes: never ``source``, and an existing file
    only with ``overwrite`` when ``command`` wrote it."""
    return check_output(
        out,
        [source],
        option="--out",
        overwrite=overwrite,
        kind=f"an MCAP file written by `dronet-collect {command}`",
        ours=lambda path: path.is_file() and written_by(path) == command,
    )


def resync_file(
    file: Path,
    target: Path,
    base: SyncConfig,
    *,
    image_motion: bool = True,
    progress: Callable[[str, int], None] | None = None,
    command: str = "resync",
) -> tuple[tuple[SyncMatch, ...], dict[str, str]]:
    """Match ``file`` again into ``target`` (may be ``file``: written atomically); its matches
    and ``sync`` record. Raises SyncError when the ticks or the time scale are implausible."""
    say = progress or (lambda _what, _n: None)
    recording = read_recording(file, lambda n: say("reading", n), image_motion=image_motion)
    config = config_for(recording, base)
    say("matching", 0)
    result = synchronise(recording.frames, recording.states, config)
    problem = implausible_epochs(
        result.summary.state_epochs, result.summary.camera_epochs, recording.duration_ns()
    )
    if problem is not None:
        raise SyncError(
            f"{str(file)!r}: {problem}; the ticks are corrupt: pass the original recording"
        )
    primary = next((t for t in recording.states if RANGE_VAR in t.values), None)
    if primary is not None:
        measured = measured_time_scale(primary.tick_raw, primary.host_ns, config.nominal_tick_ns)
        problem = time_scale_problem(measured, config.time_scale)
        if problem is not None:
            raise SyncError(f"{str(file)!r}: {problem}")
    say("writing", 0)
    metadata = result.summary.to_metadata()
    write_resynced(file, target, result.matches, metadata, command=command)
    return result.matches, metadata

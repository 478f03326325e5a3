"""Adapter. ``dronet-collect browse``: the viser web GUI over recordings or a built dataset."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from labeling.cli import load_config

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 8080

app = typer.Typer()


@app.command()
def browse(
    path: Annotated[
        Path,
        typer.Argument(
            exists=True,
            file_okay=False,
            help="A directory of recordings (*.mcap) or a built dataset (Parquet by split).",
        ),
    ],
    host: Annotated[
        str, typer.Option(help="Address to bind; loopback unless you mean to share.")
    ] = LOOPBACK,
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="Port (0 = any free port).")
    ] = DEFAULT_PORT,
    sessions: Annotated[
        Path | None,
        typer.Option(
            exists=True,
            file_okay=False,
            help="For a dataset: the recordings directory its edits are saved beside "
            "(default: the one its manifest.json names).",
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            exists=True,
            dir_okay=False,
            help="The TOML build config whose labelling rule to show for recordings "
            "(default: the build's defaults).",
        ),
    ] = None,
) -> None:
    """Browse sequences frame by frame in a web page; fix labels (saved to <acq>.overrides.json).

    Keys: A/D previous/next, Q/E -/+10 frames, space play/pause, C toggle collision,
    X delete/undelete (Ctrl+K lists them).
    """
    from formats.address import check_listen_address

    check_listen_address(host, port)
    from labeling.browse.sources import open_source  # viser and pyarrow: only when browsing
    from labeling.browse.view import BrowseApp

    source = open_source(path, sessions, load_config(config, None), show_progress=True)
    if host != LOOPBACK:
        typer.echo(f"warning: serving on {host!r}, reachable from other machines", err=True)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    viewer = BrowseApp(source, host=host, port=port)
    try:
        # One parsable line, as `emulate` prints: tests and scripts wait for it.
        sys.stdout.write(f"browse ready url=http://{host}:{viewer.port}/\n")
        sys.stdout.flush()
        while not stop.wait(0.5):
            pass
    finally:
        viewer.close()

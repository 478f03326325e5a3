"""Adapter. The root of the ``dronet-collect`` command, one sub-app per package: a
:class:`~schemas.errors.DronetError` is one stderr line and exit 2; anything else keeps its
traceback."""

from __future__ import annotations

from typing import Annotated, Any

import typer
import typer.core

from collector import __version__
from collector import cli as collector_cli
from collector.sync import cli as sync_cli
from dronet_collect import demo_cli
from dronet_collect.station import cli as station_cli
from firmware_stubs import cli as firmware_cli
from labeling import cli as labeling_cli
from labeling.browse import cli as browse_cli
from schemas.errors import DronetError

EXIT_BAD_INPUT = 2


class DronetGroup(typer.core.TyperGroup):
    """Turns our errors into one line on stderr and exit code 2, whichever command raised."""

    # ctx is typed Any: typer >= 0.29 vendors click, older typers use click itself.
    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except DronetError as err:
            typer.echo(f"dronet-collect: error: {err}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None


app = typer.Typer(
    name="dronet-collect",
    cls=DronetGroup,
    no_args_is_help=True,
    pretty_exceptions_enable=False,  # a bug keeps its plain traceback
    add_completion=False,
    help="Record, synchronise, label and export nano-drone visual-navigation datasets "
    "(Crazyflie 2.1 + AI-deck, PULP-Dronet v3 style). Works with no drone: `emulate` plays one.",
)
for sub_app in (
    firmware_cli.app,
    collector_cli.app,
    labeling_cli.app,
    browse_cli.app,
    sync_cli.app,
    demo_cli.app,
    station_cli.app,
):
    app.add_typer(sub_app)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"dronet-collect {__version__}")
        raise typer.Exit


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Record, synchronise, label and export nano-drone visual-navigation datasets."""


def main() -> None:
    """Console-script entry point."""
    app()

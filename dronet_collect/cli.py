"""Adapter. The root of the ``dronet-collect`` command, one sub-app per package: a
:class:`~schemas.errors.DronetError` is one stderr line and exit 2; anything else keeps its
traceback."""

from __future__ import annotations

import math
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


# click's error base, vendored by typer >= 0.29 (typer.BadParameter derives from it either way)
CLICK_ERROR: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"
)


def usage_error_line(err: Exception, command: str) -> str:
    """A click/typer parameter error as our one line: ``dronet-collect: error: ...``."""
    context = getattr(err, "ctx", None)
    path = getattr(context, "command_path", None) or command
    text = " ".join(str(getattr(err, "format_message", err.__str__)()).split())
    return f"dronet-collect: error: {text} (usage: {path} --help)"


def _is_help(err: Exception) -> bool:
    return type(err).__name__ == "NoArgsIsHelpError"  # `dronet-collect` alone: the help


def _finite_and_not_negative(ctx: Any, param: Any, value: Any) -> Any:
    """No option of ours takes a negative, NaN or infinite number (seeds, ports, durations,
    rates, latencies, counts): refused at parse time, naming the option."""
    values = value if isinstance(value, list | tuple) else [value]
    for item in values:
        number = isinstance(item, int | float) and not isinstance(item, bool)
        if number and (not math.isfinite(item) or item < 0):
            raise typer.BadParameter(f"{item!r} is not a finite number >= 0", param=param)
    return value


def _guard_numbers(command: Any) -> None:
    for sub in getattr(command, "commands", {}).values():
        _guard_numbers(sub)
    for param in getattr(command, "params", ()):
        if param.callback is None and not getattr(param, "is_flag", False):
            param.callback = _finite_and_not_negative


class DronetGroup(typer.core.TyperGroup):
    """Turns our errors and typer's parameter errors into one line on stderr and exit code 2,
    whichever command raised; every number an option takes is finite and >= 0."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _guard_numbers(self)

    # ctx is typed Any: typer >= 0.29 vendors click, older typers use click itself.
    def make_context(self, info_name: Any, args: Any, parent: Any = None, **extra: Any) -> Any:
        try:
            return super().make_context(info_name, args, parent, **extra)
        except CLICK_ERROR as err:
            if _is_help(err):
                raise
            typer.echo(usage_error_line(err, str(info_name)), err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except DronetError as err:
            typer.echo(f"dronet-collect: error: {err}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except CLICK_ERROR as err:
            if _is_help(err):
                raise
            typer.echo(usage_error_line(err, ctx.command_path), err=True)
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

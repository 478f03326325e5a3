"""The root command: help, version and the error convention (exit 2, one line, no traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import typer
from typer.testing import CliRunner

from collector import __version__
from dronet_collect.cli import DronetGroup, app
from schemas.errors import DronetError

runner = CliRunner()


def test_version_prints_the_package_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"dronet-collect {__version__}"


def test_help_lists_every_registered_command() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    names = list(app.registered_commands) + [
        c
        for g in app.registered_groups
        if g.typer_instance is not None
        for c in g.typer_instance.registered_commands
    ]
    for command in names:
        assert command.callback is not None
        name = command.name or command.callback.__name__.replace("_", "-")
        assert name in result.output


def _app_raising(exc: Exception) -> typer.Typer:
    probe = typer.Typer(cls=DronetGroup)

    @probe.command()
    def fail() -> None:
        raise exc

    @probe.command()
    def ok() -> None:  # a second command, so "fail" is a sub-command as in the real app
        pass

    return probe


def test_our_error_is_one_line_and_exit_2() -> None:
    result = runner.invoke(_app_raising(DronetError("cannot read 'x.mcap': bad magic")), ["fail"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "dronet-collect: error: cannot read 'x.mcap': bad magic"
    ]


def test_a_bug_keeps_its_exception() -> None:
    result = runner.invoke(_app_raising(ZeroDivisionError("bug")), ["fail"])
    assert result.exit_code == 1
    assert isinstance(result.exception, ZeroDivisionError)


def test_console_script_is_installed() -> None:
    script = Path(sys.executable).with_name("dronet-collect")
    proc = subprocess.run([str(script), "--version"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"dronet-collect {__version__}"


def test_runs_as_a_module() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "dronet_collect", "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Record, synchronise, label and export" in proc.stdout


def test_the_command_root_imports_no_heavy_stage_library() -> None:
    # Every end-to-end test and every user pays the CLI's start-up: the heavy stage libraries
    # (viser, matplotlib, pyarrow, cflib: seconds on a busy box) are imported inside the
    # commands that need them.
    code = (
        "import sys, dronet_collect.cli; "
        "print(' '.join(m for m in ('viser', 'matplotlib', 'pyarrow', 'cflib') "
        "if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == ""

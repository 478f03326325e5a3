"""Adapter. ``dronet-collect`` sub-commands of the emulated hardware (``emulate``)."""

from __future__ import annotations

import typer

app = typer.Typer()

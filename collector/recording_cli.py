"""Adapter. ``dronet-collect`` sub-commands of the recording stage (``record``, ``inspect``,
``recover``, ``resync``)."""

from __future__ import annotations

import typer

app = typer.Typer()

"""Adapter. ``dronet-collect`` sub-commands of the dataset stage (``build``, ``export``,
``browse``)."""

from __future__ import annotations

import typer

app = typer.Typer()

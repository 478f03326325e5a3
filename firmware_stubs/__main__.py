"""Adapter. ``python -m firmware_stubs [OPTIONS]``: the ``emulate`` command alone, same options and
output as ``dronet-collect emulate`` without importing the other stages' commands."""

from __future__ import annotations

import sys

from firmware_stubs.cli import app
from schemas.errors import DronetError


def main() -> None:
    try:
        app(prog_name="python -m firmware_stubs")
    except DronetError as err:
        print(f"dronet-collect: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()

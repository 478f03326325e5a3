"""Adapter. ``python -m firmware_stubs [OPTIONS]``: the ``emulate`` command alone, same options and
output as ``dronet-collect emulate`` without importing the other stages' commands."""

from __future__ import annotations

import sys

import typer

from firmware_stubs.cli import app
from schemas.errors import DronetError

# click's error base, vendored by typer >= 0.29 (typer.BadParameter derives from it either way)
_CLICK_ERROR: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"
)


def main() -> None:
    try:
        code = app(prog_name="python -m firmware_stubs", standalone_mode=False)
    except DronetError as err:
        print(f"dronet-collect: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except _CLICK_ERROR as err:  # typer's parameter errors, as one line too
        text = " ".join(str(getattr(err, "format_message", err.__str__)()).split())
        print(f"dronet-collect: error: {text} (usage: --help)", file=sys.stderr)
        raise SystemExit(2) from None
    raise SystemExit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()

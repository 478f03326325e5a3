"""``dronet-collect`` with constants of the station's console module set, for the station
benchmark's variant study (which part of the page costs the browser its frames).

    .venv/bin/python benchmarks/_station_variant.py NAME=VALUE[,NAME=VALUE...] collect ...

``NAME`` is a float constant of ``dronet_collect.station.console`` (``inf`` = never again after
the first time); the rest of the command line goes to ``dronet-collect`` unchanged.
"""

from __future__ import annotations

import sys

from dronet_collect.cli import main
from dronet_collect.station import console


def apply(spec: str) -> None:
    for item in filter(None, spec.split(",")):
        name, _, value = item.partition("=")
        if not isinstance(getattr(console, name, None), float):
            raise SystemExit(f"_station_variant: {name!r} is not a float constant of the console")
        setattr(console, name, float(value))


if __name__ == "__main__":
    apply(sys.argv[1])
    sys.argv = [sys.argv[0], *sys.argv[2:]]
    main()

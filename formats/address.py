"""Adapter. Can this machine listen on ``host:port``? Checked before a server starts, so a
wrong ``--host`` (an address of another machine) is one line instead of a hang."""

from __future__ import annotations

import socket

from formats.errors import OutputError


def check_listen_address(host: str, port: int, *, option: str = "--host") -> None:
    """Bind and release ``host:port`` (TCP); OutputError naming ``option`` when it cannot."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as err:
        raise OutputError(f"{option} {host!r} is not an address of this machine ({err})") from err
    family, kind, proto, _name, address = infos[0]
    with socket.socket(family, kind, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(address)
        except OSError as err:
            raise OutputError(
                f"cannot listen on {option} {host!r} port {port}: {err.strerror or err}; give an "
                "address of this machine (127.0.0.1, 0.0.0.0) and a free port (--port 0: any)"
            ) from err

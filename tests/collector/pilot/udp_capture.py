"""A UDP relay between cflib and the emulator that timestamps every datagram the client sends,
and a decoder of the setpoint path's CRTP packets (the wire truth of what the pilot sent).

CRTP over UDP: one packet per datagram, header byte ``port << 4 | 0x0C | channel``.
"""

from __future__ import annotations

import selectors
import socket
import struct
import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Datagram:
    t_ns: int  # time.monotonic_ns() at the relay's receive
    data: bytes

    @property
    def port(self) -> int:
        return self.data[0] >> 4 if self.data else -1

    @property
    def channel(self) -> int:
        return self.data[0] & 0x03 if self.data else -1


@dataclass(frozen=True, slots=True)
class WireCommand:
    t_ns: int
    kind: str  # hover, rpyt, stop, notify_stop, arm, disarm
    values: tuple[float, ...]


def decode(d: Datagram) -> WireCommand | None:
    """The setpoint-path command a datagram carries (cflib 0.1.34, protocol version 12)."""
    payload = d.data[1:]
    if d.port == 3 and len(payload) == 14:
        roll, neg_pitch, yaw, thrust = struct.unpack("<fffH", payload)
        return WireCommand(d.t_ns, "rpyt", (roll, -neg_pitch, yaw, thrust))
    if d.port == 7 and d.channel == 0 and payload[:1] == b"\x0a" and len(payload) == 17:
        return WireCommand(d.t_ns, "hover", struct.unpack("<ffff", payload[1:]))
    if d.port == 7 and d.channel == 0 and payload == b"\x00":
        return WireCommand(d.t_ns, "stop", ())
    if d.port == 7 and d.channel == 1 and payload[:1] == b"\x00":
        return WireCommand(d.t_ns, "notify_stop", struct.unpack("<I", payload[1:5]))
    if d.port == 9 and d.channel == 1 and payload[:1] == b"\x01":
        return WireCommand(d.t_ns, "arm" if payload[1] else "disarm", ())
    return None


class UdpCapture:
    """Listens on an ephemeral loopback port and relays to ``target`` (one client)."""

    def __init__(self, target: tuple[str, int]) -> None:
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.connect(target)
        for sock in (self._front, self._back):  # log packets at 40x the paper's rate
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self._client: tuple[str, int] | None = None
        self._lock = threading.Lock()
        self._sent: list[Datagram] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-capture", daemon=True)
        self._thread.start()

    @property
    def uri(self) -> str:
        return f"udp://127.0.0.1:{self._front.getsockname()[1]}"

    def datagrams(self) -> list[Datagram]:
        with self._lock:
            return list(self._sent)

    def commands(self) -> list[WireCommand]:
        return [c for c in (decode(d) for d in self.datagrams()) if c is not None]

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._front, selectors.EVENT_READ)
        sel.register(self._back, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.05):
                try:
                    if key.fileobj is self._front:
                        data, addr = self._front.recvfrom(2048)
                        now = time.monotonic_ns()
                        self._client = addr
                        with self._lock:
                            self._sent.append(Datagram(now, data))
                        self._back.send(data)
                    else:
                        data = self._back.recv(2048)
                        if self._client is not None:
                            self._front.sendto(data, self._client)
                except OSError:
                    continue  # the emulator went away (ICMP refused): cflib sees the same

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._front.close()
        self._back.close()

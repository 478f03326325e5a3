"""A plain TCP client for the pulp-dronet stream, written from aideck-stream.md §1.4 only.

The stream is ``E_0 ... | FF D9 | E_final | TS | HDR | E ...`` (order A) or
``... | E_final | TS | FF D9 | HDR | ...`` (order B). Frames are delimited by the header's
``FF D8 FF DB`` (entropy data is byte-stuffed, so ``FF D8`` cannot occur inside it; the 8-byte
tick could, at tick 0x..D8FF, which these tests never reach). The first frame after connect has
no header in front and is skipped.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

HEADER_MAGIC = b"\xff\xd8\xff\xdb"
EOI = b"\xff\xd9"


@dataclass(frozen=True)
class Frame:
    jpeg: bytes
    tick: int
    host_ns: int


def reassemble(header_and_body: bytes, order: str) -> tuple[bytes, int]:
    """One segment ``HDR + body`` -> (valid JPEG, tick)."""
    if order == "A":
        tick = struct.unpack("<Q", header_and_body[-8:])[0]
        rest = header_and_body[:-8]
        cut = rest.find(EOI)  # NINA A's footer sits before the final chunk
        assert cut > 0, "order A: no FF D9 footer before the final chunk"
        return rest[:cut] + rest[cut + 2 :] + EOI, tick
    assert header_and_body[-2:] == EOI, "order B: the segment must end with FF D9"
    tick = struct.unpack("<Q", header_and_body[-10:-2])[0]
    return header_and_body[:-10] + EOI, tick


def receive_frames(
    port: int, order: str, *, seconds: float, max_frames: int = 10_000
) -> list[Frame]:
    """Connect to 127.0.0.1:port, read for ``seconds``, return the complete frames in order."""
    frames: list[Frame] = []
    buf = bytearray()
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.settimeout(0.2)
        deadline = time.monotonic() + seconds
        start: int | None = None
        while time.monotonic() < deadline and len(frames) < max_frames:
            try:
                data = sock.recv(512)  # small reads, as the pulp receiver does
            except TimeoutError:
                continue
            if not data:
                break
            now = time.monotonic_ns()
            buf += data
            # carry-over buffer: search the whole buffer, never one recv alone
            while True:
                first = buf.find(HEADER_MAGIC) if start is None else start
                if first < 0:
                    break
                start = first
                nxt = buf.find(HEADER_MAGIC, start + 4)
                if nxt < 0:
                    break
                jpeg, tick = reassemble(bytes(buf[start:nxt]), order)
                frames.append(Frame(jpeg, tick, now))
                del buf[:nxt]
                start = 0
    return frames


def robust_rate(ticks: Sequence[int], host_ns: Sequence[int]) -> float:
    """Ticks per host second, from the least-delayed deliveries at both ends of the record.

    A process starved by a busy machine delivers late and then catches up; late deliveries
    only ever add delay, so the on-time ones are those with the smallest arrival-minus-tick
    offset. Take the least-delayed delivery in the first and in the last fifth and measure the
    slope between them (the offsets are computed against a rough first slope, which only
    picks the points; the result is measured).
    """
    t = np.asarray(ticks, dtype=np.float64)
    h = np.asarray(host_ns, dtype=np.float64) * 1e-9
    rough = (t[-1] - t[0]) / (h[-1] - h[0])
    offset = h - t / rough
    fifth = max(1, len(t) // 5)
    a = int(np.argmin(offset[:fifth]))
    b = len(t) - fifth + int(np.argmin(offset[-fifth:]))
    return float((t[b] - t[a]) / (h[b] - h[a]))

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
    """Ticks per host second: the median slope over pairs half the record apart (one late
    delivery on a busy machine moves a least-squares fit; it barely moves this)."""
    t = np.asarray(ticks, dtype=np.float64)
    h = np.asarray(host_ns, dtype=np.float64) * 1e-9
    half = len(t) // 2
    return float(np.median((t[half:] - t[: len(t) - half]) / (h[half:] - h[: len(t) - half])))

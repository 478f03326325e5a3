"""Adapter. The NINA's TCP side of the emulator: one client at a time, GAP8 writes as NINA sends."""

from __future__ import annotations

import contextlib
import selectors
import socket
import time
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from firmware_stubs.config import EmulatorConfig
from firmware_stubs.gap8 import FrameTruth, Write
from firmware_stubs.truth import Truth
from schemas.wire import JPEG_EOI

MAX_CLIENT_BACKLOG_BYTES = 8 << 20  # a client this far behind is considered gone


STRADDLE_PAUSE_S = 0.004  # soi_straddle: wall pause between FF and D8 (the reader wakes up)


BAD_HEADER_BYTES = 306  # a restarted NINA stores the first packet it gets as the header


@dataclass(slots=True)
class NinaClient:
    sock: socket.socket
    backlog: bytearray = field(default_factory=bytearray)
    seen_header: bool = False
    receiving_seq: int | None = None
    frame_has_header: bool = False
    hung: bool = False  # tcp_hang_connects: accepted, then served nothing
    silenced_seq: int | None = None  # tcp_silent_s: a frame NINA did not send


class NinaLink:
    """The camera half of :class:`~firmware_stubs.server.Emulator`: its TCP client and writes."""

    config: EmulatorConfig
    truth: Truth
    injected: Counter[str]
    _client: NinaClient | None
    _listener: socket.socket
    _selector: selectors.BaseSelector
    _hang_left: int
    _dropped_at_ns: int
    _link_rng: np.random.Generator
    _bad_header: bytes | None
    _silent: bool

    def now_t_ns(self) -> int:
        raise NotImplementedError

    def _client_arrived(self) -> None:
        raise NotImplementedError

    def _accept(self) -> None:
        try:
            sock, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        self._client_arrived()
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = NinaClient(sock)
        if self._hang_left > 0:  # a leaked NINA connection slot: accepted, then nothing
            self._hang_left -= 1
            self._client.hung = True
            self.injected["tcp_hung_connects"] += 1
        # one client at a time: stop accepting until this one goes (backlog 1 queues the next)
        self._selector.unregister(self._listener)
        self._selector.register(sock, selectors.EVENT_READ, "client")

    def _drop_client(self) -> None:
        client = self._client
        if client is None:
            return
        self._client = None
        self._dropped_at_ns = self.now_t_ns()
        with contextlib.suppress(KeyError, ValueError):
            self._selector.unregister(client.sock)
        client.sock.close()
        if self._listener.fileno() >= 0:  # not while refusing (tcp_refuse_ms)
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._selector.register(self._listener, selectors.EVENT_READ, "listen")

    def _client_event(self) -> None:
        client = self._client
        if client is None:
            return
        try:
            data = client.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            data = b"?"
        except OSError:
            data = b""
        if not data:
            self._drop_client()
            return
        self._flush(client)

    def _flush(self, client: NinaClient) -> bool:
        while client.backlog:
            try:
                sent = client.sock.send(client.backlog)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop_client()
                return False
            del client.backlog[:sent]
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.backlog else 0)
        with contextlib.suppress(KeyError, ValueError):
            self._selector.modify(client.sock, events, "client")
        return True

    def _pieces(self, data: bytes) -> list[bytes]:
        rate = self.config.faults.tcp_split
        if rate > 0 and self._link_rng.random() < rate:
            return _split(data, self._link_rng)
        return [data]

    def _nina_data(self, write: Write) -> bytes:
        """What NINA sends for this write: after a restart without the GAP8 its header and
        footer are the first packets it got after the restart (§4 row 8)."""
        if self._bad_header is None:
            return write.data
        if not self._bad_header:
            self._bad_header = write.data[:BAD_HEADER_BYTES].ljust(BAD_HEADER_BYTES, b"\0")
        if write.is_header:
            return self._bad_header
        if write.data == JPEG_EOI:
            return self._bad_header[:2]
        return write.data

    def _deliver(self, write: Write) -> None:
        client = self._client
        if client is None:
            return  # NINA discards data while nobody is connected; the GAP8 keeps going
        if client.hung:
            return
        if write.t_ns < self._dropped_at_ns:
            # due before the last client went (an emulator behind its schedule catching up):
            # it belonged to that connection, so it never reaches this one
            return
        if write.first:
            if self._silent:  # NINA hangs between frames: the connection stays, no byte
                client.silenced_seq = write.seq
                self.injected["tcp_silent_frames"] += 1
                return
            client.receiving_seq = write.seq
            client.frame_has_header = client.seen_header
        if client.silenced_seq == write.seq:
            return
        data = self._nina_data(write)
        pieces = self._pieces(data)
        if write.straddle and data[:1] == b"\xff" and len(pieces) == 1:
            pieces = [data[:1], data[1:]]
        for i, piece in enumerate(pieces):
            if i == 1 and write.straddle:
                time.sleep(STRADDLE_PAUSE_S)  # the reader takes the FF alone
            if client.backlog:
                client.backlog += piece
                continue
            try:
                sent = client.sock.send(piece)  # one send() per NINA write
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError:
                self._drop_client()
                return
            client.backlog += piece[sent:]
        if len(client.backlog) > MAX_CLIENT_BACKLOG_BYTES:
            self._drop_client()
            return
        if not self._flush(client):
            return
        if write.is_header:
            client.seen_header = True
        if not write.last or client.receiving_seq != write.seq:
            return
        if write.straddle:
            self.injected["soi_straddles"] += 1
        if write.dropped_footer:
            self.injected["frames_without_footer"] += 1
        if self._bad_header is not None:
            self.injected["frames_bad_header"] += 1  # no receiver can frame it
        elif write.damage:
            self.injected[f"frames_{write.damage}"] += 1
        elif write.truth is not None:
            self.truth.frames.append(_frame_row(write.truth, client.frame_has_header))


def _split(data: bytes, rng: np.random.Generator) -> list[bytes]:
    """Cut one write into 2-4 pieces at random offsets (the tcp_split fault)."""
    n = int(rng.integers(2, 5))
    if len(data) < n:
        return [data]
    cuts = sorted({int(c) for c in rng.integers(1, len(data), n - 1)})
    return [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]


def _frame_row(truth: FrameTruth, has_header: bool) -> dict[str, object]:
    row: dict[str, object] = asdict(truth)
    row["has_header"] = has_header
    return row

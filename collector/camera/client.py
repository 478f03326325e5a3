"""Adapter. The AI-deck's frame stream over TCP (``tcp://HOST:PORT``) into one stream decoder per
acquisition: a receiving thread stamps each ``recv``, a decoding thread decodes; reconnects."""

from __future__ import annotations

import contextlib
import queue
import socket
import threading
import time
from collections.abc import Callable
from urllib.parse import urlsplit

from collector.camera.cpx import CpxDecoder
from collector.camera.frame import DecodedFrame, DecoderCounters
from collector.camera.stream import StreamDecoder
from collector.errors import RecordingError

RECV_BYTES = 65536
BACKOFF_START_S = 0.2
BACKOFF_MAX_S = 2.0
EventSink = Callable[[str, str], None]  # (level "info"/"warning"/"error", text)
# what the receiving thread hands the decoding one: bytes and their host time, the end of a
# connection (host time, deliberate), or None (stop)
_Chunk = tuple[bytes, int] | tuple[int, bool] | None


def parse_camera_uri(uri: str) -> tuple[str, int]:
    """``"tcp://127.0.0.1:5000"`` -> ``("127.0.0.1", 5000)``."""
    parts = urlsplit(uri)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise RecordingError(
            f"bad camera URI {uri!r}; expected tcp://HOST:PORT, e.g. tcp://192.168.4.1:5000"
        )
    return parts.hostname, port


class CameraClient:
    def __init__(
        self,
        uri: str,
        *,
        on_frame: Callable[[DecodedFrame], None],
        on_event: EventSink,
        connect_timeout_s: float = 10.0,
        stall_timeout_s: float = 2.0,
        decoder: StreamDecoder | CpxDecoder | None = None,
    ) -> None:
        self.uri = uri
        self._address = parse_camera_uri(uri)
        self._on_frame = on_frame
        self._on_event = on_event
        self._connect_timeout_s = connect_timeout_s
        self._stall_timeout_s = stall_timeout_s
        self.decoder: StreamDecoder | CpxDecoder = decoder or StreamDecoder()
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._decode_thread: threading.Thread | None = None
        self._chunks: queue.SimpleQueue[_Chunk] = queue.SimpleQueue()
        self.connects = 0
        self.losses = 0
        self._reported = DecoderCounters()

    def connect(self, cancel: threading.Event | None = None) -> None:
        """Connect within the timeout (retrying refusals), or raise RecordingError."""
        cancel = cancel or self._stop
        deadline = time.monotonic() + self._connect_timeout_s
        while True:
            if cancel.is_set():
                raise RecordingError(f"interrupted while connecting to camera {self.uri!r}")
            try:
                self._sock = self._open(max(0.05, deadline - time.monotonic()))
                break
            except OSError as err:
                if time.monotonic() >= deadline:
                    raise RecordingError(
                        f"cannot connect to camera {self.uri!r} within "
                        f"{self._connect_timeout_s:g} s ({err.strerror or err}); start the "
                        f"AI-deck or `dronet-collect emulate`, or check --camera"
                    ) from err
                cancel.wait(min(BACKOFF_START_S, max(0.0, deadline - time.monotonic())))
        self._decode_thread = threading.Thread(
            target=self._decode, name="camera-decode", daemon=True
        )
        self._decode_thread.start()
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        sock = self._sock
        if sock is not None:
            with contextlib.suppress(OSError):  # already closed by the peer
                sock.shutdown(socket.SHUT_RDWR)
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._chunks.put(None)
        if self._decode_thread is not None:
            self._decode_thread.join(timeout=30)  # what was received is decoded

    def _decode(self) -> None:
        while True:
            item = self._chunks.get()
            if item is None:
                return
            first, second = item
            if isinstance(first, bytes):
                frames = self.decoder.feed(first, second)
            else:
                frames = self.decoder.end_of_connection(first, deliberate=bool(second))
            for frame in frames:
                self._on_frame(frame)
            self._report_counters()

    def _open(self, timeout_s: float) -> socket.socket:
        sock = socket.create_connection(self._address, timeout=timeout_s)
        sock.settimeout(min(self._stall_timeout_s, 0.25))
        self.connects += 1
        self._on_event("info", f"connect: camera {self.uri}")
        return sock

    def _run(self) -> None:
        backoff = BACKOFF_START_S
        while not self._stop.is_set():
            sock = self._sock
            if sock is None:
                try:
                    sock = self._sock = self._open(self._connect_timeout_s)
                    backoff = BACKOFF_START_S
                except OSError as err:
                    if self._stop.wait(backoff):
                        return
                    backoff = min(backoff * 2, BACKOFF_MAX_S)
                    self._on_event("warning", f"reconnect: camera {self.uri} failed ({err})")
                    continue
            why = self._pump(sock)
            sock.close()
            self._sock = None
            self._chunks.put((time.time_ns(), self._stop.is_set()))
            if self._stop.is_set():
                return
            self.losses += 1
            self._on_event("warning", f"disconnect: camera {self.uri} lost ({why})")
            if self._stop.wait(backoff):
                return

    def _pump(self, sock: socket.socket) -> str:
        """Read until the connection ends; return why it ended."""
        last_byte_s = time.monotonic()
        while not self._stop.is_set():
            try:
                data = sock.recv(RECV_BYTES)
            except TimeoutError:
                if time.monotonic() - last_byte_s > self._stall_timeout_s:
                    return f"no byte for {self._stall_timeout_s:g} s"
                continue
            except OSError as err:
                return str(err)
            if not data:
                return "closed by the peer"
            self._chunks.put((data, time.time_ns()))
            last_byte_s = time.monotonic()
        return "stopped"

    def _report_counters(self) -> None:
        now, before = self.decoder.counters, self._reported
        if now.no_footer == before.no_footer and now.no_header == before.no_header:
            return
        self._reported = now
        for n in range(before.no_footer + 1, now.no_footer + 1):
            self._on_event(
                "warning", f"footer: a frame without FF D9 (NINA lost the write), rebuilt ({n})"
            )
        if now.no_header > before.no_header:
            dropped = now.discarded_bytes - before.discarded_bytes
            self._on_event(
                "warning",
                f"anomaly: {dropped} bytes without a JPEG header discarded ({now.no_header} so "
                "far): not a pulp-dronet stream, or the NINA restarted without its GAP8 "
                "(restart the AI-deck)",
            )

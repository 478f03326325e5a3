"""Adapter. The STM32 side: real cflib over any URI (``udp://`` emulator, ``radio://``) with its own
connect deadline, one ``LogConfig`` per log block, link supervision and reconnect with backoff."""

from __future__ import annotations

import contextlib
import logging
import re
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import CHAN_LOGDATA, LogConfig, LogTocElement
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from collector.errors import RecordingError
from schemas.wire import LogBlockSpec

BACKOFF_START_S = 0.2
BACKOFF_MAX_S = 2.0
UDP_RECEIVE_BUFFER_BYTES = 4 << 20  # asked for; the kernel grants up to rmem_max
HANDSHAKE_STALL_S = 3.0  # no packet for this long during the TOC download: start over
ZERO_TICK_WARN_S = 3.0  # log ticks all 0 this long: the GPIO sync has not happened
BAD_PACKET_LINES = 50  # bad log packets reported one by one; after that every 100th
LOGDATA_HEADER_BYTES = 4  # block id + 24-bit tick
_CAUSE = re.compile(r"Exception:\s*(.+)")
_drivers_ready = threading.Lock()

# cflib logs every link error with its traceback through `logging`; the recorder reports link
# events itself (one line, and on /collector/log), so cflib's records stay out of the terminal.
logging.getLogger("cflib").addHandler(logging.NullHandler())
logging.getLogger("cflib").propagate = False
_drivers_initialised = False


@dataclass(frozen=True, slots=True)
class RadioSample:
    """One log packet: block name, the 24-bit tick as received, values by full TOC name."""

    block: str
    tick_raw: int
    values: Mapping[str, float | int]
    host_receive_ns: int


EventSink = Callable[[str, str], None]  # (level "info"/"warning"/"error", text)


def check_log_packet(data: bytes, blocks: Mapping[int, tuple[str, int]]) -> str | None:
    """Why cflib could not decode this LOGDATA payload, or None when it can.

    ``blocks`` maps a started block id to (name, payload bytes). A payload longer than its block
    decodes (cflib ignores the tail), so only short packets and unknown ids are bad.
    """
    if len(data) < LOGDATA_HEADER_BYTES:
        return f"of {len(data)} B, shorter than its {LOGDATA_HEADER_BYTES}-B header"
    known = blocks.get(data[0])
    if known is None:
        return f"for unknown block id {data[0]!r} ({len(data)} B)"
    name, size = known
    if len(data) - LOGDATA_HEADER_BYTES < size:
        return f"of block {name!r} cut short: {len(data) - LOGDATA_HEADER_BYTES} of {size} B"
    return None


def _payload_bytes(config: LogConfig) -> int:
    return sum(LogTocElement.get_size_from_id(var.fetch_as) for var in config.variables)


def _init_drivers() -> None:
    global _drivers_initialised
    with _drivers_ready:
        if not _drivers_initialised:
            cflib.crtp.init_drivers()  # without it there is no udp:// driver at all
            _drivers_initialised = True


def _widen_receive_buffer(link: object) -> None:
    """Ask for a larger receive buffer on a UDP link's socket (cflib keeps the kernel default,
    ~200 KB: 80 ms of log packets at 15x the paper's rate, so one GIL stall of the recorder
    dropped samples). The kernel caps it at net.core.rmem_max; radio links have no socket."""
    sock = getattr(link, "socket", None)
    if isinstance(sock, socket.socket):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)


def _cause(message: str) -> str:
    """The useful line of a cflib link error ("[Errno 111] Connection refused")."""
    found = _CAUSE.search(message)
    if found:
        return found.group(1).strip()
    lines = message.strip().splitlines()
    return lines[0] if lines else "link error"


class _Link:
    """One cflib connection attempt and its lifetime."""

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.cf = Crazyflie(rw_cache=None)
        self.connected = threading.Event()
        self.ended = threading.Event()
        self.error = ""
        self.cf.connected.add_callback(lambda _uri: self.connected.set())
        self.cf.connection_failed.add_callback(self._failed)
        self.cf.connection_lost.add_callback(self._failed)
        self.packets = 0
        self.cf.packet_received.add_callback(self._packet)
        self._last_packet_s = time.monotonic()

    def _packet(self, _packet: object) -> None:
        self.packets += 1
        self._last_packet_s = time.monotonic()

    def _failed(self, _uri: str, message: str) -> None:
        self.error = _cause(str(message))
        self.ended.set()

    def open(self, timeout_s: float, stop: threading.Event) -> bool:
        """True once connected; False on failure, on ``stop``, when ``timeout_s`` passes, or
        when the handshake stalls for HANDSHAKE_STALL_S (cflib never resends over UDP: one lost
        reply would hang it for ever, so a fresh attempt is the only way on)."""
        self._last_packet_s = time.monotonic()
        self.cf.open_link(self.uri)
        _widen_receive_buffer(self.cf.link)
        deadline = time.monotonic() + timeout_s
        while not self.connected.is_set() and not self.ended.is_set():
            now = time.monotonic()
            if now >= deadline or stop.is_set():
                self.error = self.error or "no answer"
                return False
            if now - self._last_packet_s > HANDSHAKE_STALL_S:
                self.error = f"handshake stalled after {self.packets} packets"
                return False
            self.connected.wait(min(deadline - now, 0.05))
        return self.connected.is_set() and not self.ended.is_set()

    def close(self) -> None:
        self.cf.close_link()


class RadioClient:
    """Connects, logs, survives link loss. ``close()`` always ends every cflib thread."""

    def __init__(
        self,
        uri: str,
        blocks: Sequence[LogBlockSpec],
        *,
        on_sample: Callable[[RadioSample], None],
        on_event: EventSink,
        connect_timeout_s: float = 10.0,
        stall_timeout_s: float = 2.0,
    ) -> None:
        self.uri = uri
        self.blocks = tuple(blocks)
        self._on_sample = on_sample
        self._on_event = on_event
        self._connect_timeout_s = connect_timeout_s
        self._stall_timeout_s = stall_timeout_s
        self._link: _Link | None = None
        self._last_packet_s = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connects = 0
        self.losses = 0
        self.samples = 0
        self.bad_packets = 0  # LOGDATA packets cflib cannot decode (see check_log_packet)
        self._block_sizes: dict[int, tuple[str, int]] = {}
        self._zero_tick_since_s: float | None = None
        self._zero_tick_warned = False

    # ------------------------------------------------------------------------------ lifetime
    def connect(self, cancel: threading.Event | None = None) -> None:
        """Connect within the timeout and start logging, or raise RecordingError.

        Setting ``cancel`` (SIGINT while connecting) gives up at once.
        """
        _init_drivers()
        cancel = cancel or self._stop
        started_s = time.monotonic()
        deadline = started_s + self._connect_timeout_s
        error = ""
        attempts = 0
        while True:
            if cancel.is_set():
                raise RecordingError(f"interrupted while connecting to radio {self.uri!r}")
            left = deadline - time.monotonic()
            if left <= 0:
                raise RecordingError(
                    f"no Crazyflie answered on radio {self.uri!r} within "
                    f"{self._connect_timeout_s:g} s ({error or 'no answer'}); start the drone or "
                    f"`dronet-collect emulate`, or check --radio"
                )
            link = _Link(self.uri)
            attempts += 1
            if link.open(left, cancel):
                break
            error = link.error
            link.close()
            cancel.wait(min(BACKOFF_START_S, max(0.0, deadline - time.monotonic())))
        took = (
            f" (connected in {time.monotonic() - started_s:.2f} s, {attempts} attempt(s), "
            f"{link.packets} packets)"
        )
        try:
            self._start_logging(link, took)
        except RecordingError:
            link.close()
            raise
        self._thread = threading.Thread(target=self._supervise, name="radio", daemon=True)
        self._thread.start()

    def commander_link(self) -> tuple[int, Crazyflie] | None:
        """The live link for sending setpoints: (connect count, its ``Crazyflie``), or None
        while there is none. The count changes on every reconnect, so a pilot can tell."""
        link = self._link
        if link is None or link.ended.is_set():
            return None
        return self.connects, link.cf

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        link, self._link = self._link, None
        if link is not None:
            link.close()

    # ------------------------------------------------------------------------------ internals
    def _start_logging(self, link: _Link, took: str = "") -> None:
        configs = []
        for spec in self.blocks:
            config = LogConfig(name=spec.name, period_in_ms=spec.period_ms)
            for name in spec.variables:
                config.add_variable(name)
            try:
                link.cf.log.add_config(config)
            except (KeyError, AttributeError) as err:
                raise RecordingError(
                    f"log block {spec.name!r} cannot start on {self.uri!r}: {err}; the drone's "
                    f"log TOC must hold {list(spec.variables)!r} (flash the dataset firmware)"
                ) from err
            config.data_received_cb.add_callback(self._received)
            configs.append(config)
        self._last_packet_s = time.monotonic()
        self._link = link
        self._block_sizes = {c.id: (c.name, _payload_bytes(c)) for c in configs}
        link.cf.add_port_callback(CRTPPort.LOGGING, self._raw_log_packet)
        for config in configs:
            config.start()
        self.connects += 1
        names = ", ".join(f"{s.name}@{1000 // s.period_ms} Hz" for s in self.blocks)
        self._on_event("info", f"connect: radio {self.uri} logging {names}{took}")

    def _raw_log_packet(self, packet: CRTPPacket) -> None:
        """Every LOGGING packet, before or after cflib's own decoder (cflib's thread)."""
        if packet.channel != CHAN_LOGDATA:
            return
        why = check_log_packet(bytes(packet.data), self._block_sizes)
        if why is None:
            return
        self.bad_packets += 1
        n = self.bad_packets
        if n <= BAD_PACKET_LINES or n % 100 == 0:
            self._on_event("warning", f"anomaly: log packet {why}, lost ({n} so far)")

    def _watch_zero_ticks(self, tick: int, now_s: float) -> None:
        """The firmware logs tick 0 until the GAP8 answered its reset pulse: say so once."""
        if tick != 0:
            self._zero_tick_since_s, self._zero_tick_warned = None, False
            return
        if self._zero_tick_since_s is None:
            self._zero_tick_since_s = now_s
        elif not self._zero_tick_warned and now_s - self._zero_tick_since_s > ZERO_TICK_WARN_S:
            self._zero_tick_warned = True
            self._on_event(
                "warning",
                f"sync: every STM32 log tick has been 0 for {ZERO_TICK_WARN_S:g} s: the AI-deck "
                "GPIO sync has not happened (the GAP8 is not running or missed the reset pulse; "
                "restart the AI-deck, then the Crazyflie)",
            )

    def _received(self, timestamp: int, data: dict[str, Any], config: LogConfig) -> None:
        now = self._last_packet_s = time.monotonic()
        self.samples += 1
        self._watch_zero_ticks(int(timestamp), now)
        self._on_sample(RadioSample(config.name, int(timestamp), data, time.time_ns()))

    def _supervise(self) -> None:
        backoff = BACKOFF_START_S
        while not self._stop.is_set():
            link = self._link
            if link is not None:
                stalled = time.monotonic() - self._last_packet_s > self._stall_timeout_s
                if not link.ended.is_set() and not stalled:
                    self._stop.wait(0.05)
                    continue
                why = (
                    link.error
                    if link.ended.is_set()
                    else f"no log packet for {self._stall_timeout_s:g} s"
                )
                self.losses += 1
                self._on_event("warning", f"disconnect: radio {self.uri} lost ({why})")
                self._link = None
                link.close()
            if self._stop.wait(backoff):
                return
            attempt = _Link(self.uri)
            if attempt.open(self._connect_timeout_s, self._stop) and not self._stop.is_set():
                try:
                    self._start_logging(attempt)
                    backoff = BACKOFF_START_S
                    continue
                except RecordingError as err:
                    self._on_event("error", f"reconnect: {err}")
            attempt.close()
            backoff = min(backoff * 2, BACKOFF_MAX_S)

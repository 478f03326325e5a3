"""Adapter. The STM32 side: real cflib over any URI it accepts (``udp://`` emulator, ``radio://``).

cflib has no connect timeout over UDP (``SyncCrazyflie.open_link`` waits for ever on a silent
peer, ``shared/protocols/crtp-udp.md`` §2, §6), so this client uses the asynchronous
``Crazyflie`` API and waits for ``connected`` with its own deadline, retrying refused attempts
until then. Once connected it starts one ``LogConfig`` per :data:`schemas.wire.LOG_BLOCKS`
entry and hands every packet to ``on_sample`` (on cflib's single callback thread: keep it
quick). A supervisor thread watches the link: cflib's ``connection_lost`` (ICMP refused,
detected within ~0.1 s thanks to the 10 Hz pings) or ``stall_timeout_s`` without any log packet
count as a loss; it then closes the link and reconnects with exponential backoff. Every link is
closed with ``close_link`` (cflib's ping thread is not a daemon: a forgotten link keeps the
process alive).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig

from collector.errors import RecordingError
from schemas.wire import LogBlockSpec

BACKOFF_START_S = 0.2
BACKOFF_MAX_S = 2.0
HANDSHAKE_STALL_S = 3.0  # no packet for this long during the TOC download: start over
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


def _init_drivers() -> None:
    global _drivers_initialised
    with _drivers_ready:
        if not _drivers_initialised:
            cflib.crtp.init_drivers()  # without it there is no udp:// driver at all
            _drivers_initialised = True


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

    # ------------------------------------------------------------------------------ lifetime
    def connect(self, cancel: threading.Event | None = None) -> None:
        """Connect within the timeout and start logging, or raise RecordingError.

        Setting ``cancel`` (SIGINT while connecting) gives up at once.
        """
        _init_drivers()
        cancel = cancel or self._stop
        deadline = time.monotonic() + self._connect_timeout_s
        error = ""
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
            if link.open(left, cancel):
                break
            error = link.error
            link.close()
            cancel.wait(min(BACKOFF_START_S, max(0.0, deadline - time.monotonic())))
        try:
            self._start_logging(link)
        except RecordingError:
            link.close()
            raise
        self._thread = threading.Thread(target=self._supervise, name="radio", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        link, self._link = self._link, None
        if link is not None:
            link.close()

    # ------------------------------------------------------------------------------ internals
    def _start_logging(self, link: _Link) -> None:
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
        for config in configs:
            config.start()
        self.connects += 1
        names = ", ".join(f"{s.name}@{1000 // s.period_ms} Hz" for s in self.blocks)
        self._on_event("info", f"connect: radio {self.uri} logging {names}")

    def _received(self, timestamp: int, data: dict[str, Any], config: LogConfig) -> None:
        self._last_packet_s = time.monotonic()
        self.samples += 1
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

"""Pure. The emulated STM32's CRTP responder without the socket: exactly one reply per request, and
LOGDATA packets each sampled at its own time (24-bit timestamp = the GPIO tick's low 24 bits)."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from firmware_stubs.commander import Receipt
from schemas.wire import (
    CRTP_PORT_LINKCTRL,
    CRTP_PORT_LOGGING,
    CRTP_PORT_MEM,
    CRTP_PORT_PARAM,
    CRTP_PORT_PLATFORM,
    LOG_BLOCK_MAX_PAYLOAD,
    LOG_TICK_MODULUS,
    LOG_TOC,
    LOG_TYPE_IDS,
    PLATFORM_PROTOCOL_VERSION,
    LogType,
)

ENOENT, E2BIG, ENOEXEC, ENOMEM, EEXIST = 2, 7, 8, 12, 17
MAX_BLOCKS = 16
MAX_OPS = 128
WATCHDOG_NS = 2_000_000_000  # wall time without any datagram before logging stops (fw log.c)

CMD_DELETE, CMD_START, CMD_STOP, CMD_RESET, CMD_CREATE_V2, CMD_APPEND_V2, CMD_START_V2 = (
    2, 3, 4, 5, 6, 7, 8,
)  # fmt: skip

# fetch-type nibble -> struct format (crtp-udp.md §4: values are sized by the fetch type)
FETCH_FORMATS: dict[int, str] = {1: "B", 2: "H", 3: "I", 4: "b", 5: "h", 6: "i", 7: "f", 8: "e"}
_INT_RANGES: dict[str, tuple[int, int]] = {
    "B": (0, 0xFF),
    "H": (0, 0xFFFF),
    "I": (0, 0xFFFF_FFFF),
    "b": (-0x80, 0x7F),
    "h": (-0x8000, 0x7FFF),
    "i": (-0x8000_0000, 0x7FFF_FFFF),
}
SOURCE_REPLY = b"\xf1" + b"Bitcraze Crazyflie".ljust(30, b"\0")
LEGACY_CONTROL = (b"\xf3", b"\xf4", b"\xff\x01\x01\x01", b"\xff\x01\x02\x02")


@dataclass(frozen=True, slots=True)
class Param:
    """A read-only parameter (so cflib's ``fully_connected`` fires, crtp-udp.md §5)."""

    group: str
    name: str
    type_byte: int  # low nibble = type, 0x40 read-only, 0x20 core
    value: bytes


PARAM_TOC: tuple[Param, ...] = (
    Param("deck", "bcAI", 0x68, b"\x01"),
    Param("deck", "bcMultiranger", 0x68, b"\x01"),
    Param("firmware", "revision0", 0x6A, struct.pack("<I", 0x2A0DC0DE)),
)


def toc_crc(items: list[tuple[int, str, str]]) -> int:
    """A CRC that changes whenever TOC content or order changes (cflib caches by it)."""
    crc = 0
    for type_byte, group, name in items:
        crc = zlib.crc32(bytes([type_byte]) + f"{group}.{name}".encode(), crc)
    return crc


LOG_CRC = toc_crc([(LOG_TYPE_IDS[v.log_type], v.group, v.name) for v in LOG_TOC])
PARAM_CRC = toc_crc([(p.type_byte, p.group, p.name) for p in PARAM_TOC])


class Commander(Protocol):
    """Takes the setpoint path's packets (ports 3, 7, 8, 9, 13/0) at their arrival time."""

    def receive(self, t_ns: int, port: int, channel: int, payload: bytes) -> Receipt | None: ...


SETPOINT_PATH_PORTS = frozenset({3, 7, 8, 9})


class StateSource(Protocol):
    """What the STM32 measures: log variable values and the GPIO tick at a simulated time."""

    def log_values(self, t_ns: int) -> Mapping[str, float]: ...

    def stm32_tick(self, t_ns: int) -> int: ...

    def stm32_epoch(self, t_ns: int) -> int: ...


@dataclass(slots=True)
class LogBlock:
    """One log block as the firmware keeps it."""

    block_id: int
    variables: list[tuple[int, int]] = field(default_factory=list)  # (toc id, fetch type)
    period_ns: int = 0
    next_due_ns: int | None = None  # None = stopped

    def payload_bytes(self) -> int:
        return sum(struct.calcsize(FETCH_FORMATS[f]) for _, f in self.variables)


@dataclass(frozen=True, slots=True)
class LogPacket:
    """A LOGDATA packet and what it carried (a row of samples.parquet)."""

    data: bytes
    block_id: int
    t_ns: int  # true sample time
    tick: int  # STM32 counter (full 32 bits); the wire carries the low 24
    epoch: int
    values: dict[str, float]  # as the host decodes them (after packing)


@dataclass(frozen=True, slots=True)
class Stm32Config:
    """Timing of the emulated STM32."""

    stm32_drift_ppm: float = -25.0  # its crystal vs true time (log schedule)


def _pack(fmt: str, value: float) -> bytes:
    if fmt in _INT_RANGES:
        lo, hi = _INT_RANGES[fmt]
        return struct.pack("<" + fmt, int(min(max(round(value), lo), hi)))
    return struct.pack("<" + fmt, value)


class Stm32:
    """The CRTP state machine; :class:`firmware_stubs.server` feeds it datagrams."""

    def __init__(
        self,
        source: StateSource,
        config: Stm32Config | None = None,
        commander: Commander | None = None,
    ) -> None:
        self._source = source
        self.commander = commander  # None: setpoints are ignored (the scripted pilot flies)
        self.config = config or Stm32Config()
        self.blocks: dict[int, LogBlock] = {}
        self.peer: tuple[str, int] | None = None
        self._last_rx_wall_ns: int | None = None
        self.rebooting_until_ns = -1  # no log packets while the STM32 reboots

    # ------------------------------------------------------------------- requests
    def handle(self, data: bytes, addr: tuple[str, int], t_ns: int, wall_ns: int) -> list[bytes]:
        """Replies to one datagram from ``addr`` at simulated ``t_ns`` / wall ``wall_ns``."""
        if data == b"\xff":
            return [b"\xff"]  # scan probe: answer, but do not adopt the prober as the peer
        if data in LEGACY_CONTROL or not data:
            return []
        self.peer = addr
        self._last_rx_wall_ns = wall_ns
        header, payload = data[0], data[1:]
        port, channel = header >> 4, header & 0x03
        if port == CRTP_PORT_LINKCTRL:
            if channel == 0:
                return [data]  # latency ping: echo verbatim
            if channel == 1:
                return [SOURCE_REPLY]
            return []
        commander = self.commander
        if commander is not None and (
            port in SETPOINT_PATH_PORTS or (port == CRTP_PORT_PLATFORM and channel == 0)
        ):
            receipt = commander.receive(t_ns, port, channel, payload)
            return [] if receipt is None else receipt.replies
        if port == CRTP_PORT_PLATFORM and channel == 1 and payload[:1] == b"\x00":
            return [b"\xd1\x00" + struct.pack("<i", PLATFORM_PROTOCOL_VERSION)]
        if port == CRTP_PORT_MEM and channel == 0 and payload[:1] == b"\x01":
            return [b"\x40\x01\x00"]
        if port == CRTP_PORT_LOGGING and channel == 0:
            return self._log_toc(payload)
        if port == CRTP_PORT_LOGGING and channel == 1:
            return [self._log_control(payload, t_ns)]
        if port == CRTP_PORT_PARAM:
            return self._param(channel, payload)
        return []  # commander setpoints, console, everything else: ignored

    def _log_toc(self, payload: bytes) -> list[bytes]:
        if payload[:1] == b"\x03":
            return [b"\x50\x03" + struct.pack("<HIBB", len(LOG_TOC), LOG_CRC, MAX_BLOCKS, MAX_OPS)]
        if payload[:1] == b"\x02" and len(payload) >= 3:
            (index,) = struct.unpack("<H", payload[1:3])
            if index >= len(LOG_TOC):
                return [b"\x50\x02"]
            v = LOG_TOC[index]
            naming = v.group.encode() + b"\0" + v.name.encode() + b"\0"
            return [b"\x50\x02" + payload[1:3] + bytes([LOG_TYPE_IDS[v.log_type]]) + naming]
        return []

    def _param(self, channel: int, payload: bytes) -> list[bytes]:
        if channel == 0 and payload[:1] == b"\x03":
            return [b"\x20\x03" + struct.pack("<HI", len(PARAM_TOC), PARAM_CRC)]
        if channel == 0 and payload[:1] == b"\x02" and len(payload) >= 3:
            (index,) = struct.unpack("<H", payload[1:3])
            if index >= len(PARAM_TOC):
                return [b"\x20\x02"]
            p = PARAM_TOC[index]
            naming = p.group.encode() + b"\0" + p.name.encode() + b"\0"
            return [b"\x20\x02" + payload[1:3] + bytes([p.type_byte]) + naming]
        if channel == 1 and len(payload) >= 2:
            (index,) = struct.unpack("<H", payload[:2])
            value = PARAM_TOC[index].value if index < len(PARAM_TOC) else b""
            return [b"\x21" + payload[:2] + b"\x00" + value]
        if channel == 2:
            return [b"\x22" + payload]  # writes are echoed (all ours are read-only anyway)
        return []

    def _log_control(self, payload: bytes, t_ns: int) -> bytes:
        cmd = payload[0] if payload else 0
        block_id = payload[1] if len(payload) > 1 else 0
        err = 0
        if cmd == CMD_RESET:
            self.blocks.clear()
        elif cmd in (CMD_CREATE_V2, CMD_APPEND_V2):
            err = self._create_or_append(cmd, block_id, payload[2:])
        elif cmd in (CMD_START, CMD_START_V2):
            err = self._start(block_id, payload, t_ns)
        elif cmd == CMD_STOP:
            block = self.blocks.get(block_id)
            if block is None:
                err = ENOENT
            else:
                block.next_due_ns = None
        elif cmd == CMD_DELETE:
            err = 0 if self.blocks.pop(block_id, None) is not None else ENOENT
        else:
            err = ENOEXEC
        return b"\x51" + bytes([cmd, block_id, err])

    def _create_or_append(self, cmd: int, block_id: int, spec: bytes) -> int:
        if cmd == CMD_CREATE_V2:
            if block_id in self.blocks:
                return EEXIST
            if len(self.blocks) >= MAX_BLOCKS:
                return ENOMEM
            block = LogBlock(block_id)
        else:
            existing = self.blocks.get(block_id)
            if existing is None:
                return ENOENT
            block = existing
        added = []
        for i in range(len(spec) // 3):  # a dangling type byte at the end is ignored
            ttype, var_id = spec[3 * i], struct.unpack("<H", spec[3 * i + 1 : 3 * i + 3])[0]
            fetch = ttype & 0x0F
            if var_id >= len(LOG_TOC) or fetch not in FETCH_FORMATS:
                return ENOENT
            added.append((var_id, fetch))
        trial = LogBlock(block_id, [*block.variables, *added])
        if trial.payload_bytes() > LOG_BLOCK_MAX_PAYLOAD:
            return E2BIG
        block.variables = trial.variables
        self.blocks[block_id] = block
        return 0

    def _start(self, block_id: int, payload: bytes, t_ns: int) -> int:
        block = self.blocks.get(block_id)
        if block is None:
            return ENOENT
        period_10ms = payload[2] if len(payload) > 2 else 0
        if period_10ms == 0:
            return ENOEXEC
        period_ns = round(period_10ms * 10_000_000 * (1.0 + self.config.stm32_drift_ppm * 1e-6))
        block.period_ns = period_ns
        block.next_due_ns = t_ns + period_ns
        return 0

    # ----------------------------------------------------------------- log stream
    def check_watchdog(self, wall_ns: int) -> None:
        """Stop all blocks after 2 s (wall) without a datagram, as the firmware does."""
        last = self._last_rx_wall_ns
        if last is not None and wall_ns - last > WATCHDOG_NS:
            for block in self.blocks.values():
                block.next_due_ns = None
            self._last_rx_wall_ns = None

    def next_due_ns(self) -> int | None:
        """When the next LOGDATA packet is due (simulated ns), None when no block runs."""
        dues = [b.next_due_ns for b in self.blocks.values() if b.next_due_ns is not None]
        return min(dues) if dues else None

    def due_log_packets(self, t_ns: int) -> list[LogPacket]:
        """Every LOGDATA packet due at or before ``t_ns``, oldest first."""
        out: list[LogPacket] = []
        while True:
            due = self.next_due_ns()
            if due is None or due > t_ns:
                break
            for block in sorted(self.blocks.values(), key=lambda b: b.block_id):
                if block.next_due_ns == due:
                    block.next_due_ns = due + block.period_ns
                    if due >= self.rebooting_until_ns:
                        out.append(self._sample(block, due))
        return out

    def _sample(self, block: LogBlock, t_ns: int) -> LogPacket:
        values = self._source.log_values(t_ns)
        tick = self._source.stm32_tick(t_ns)
        body = bytearray([0x52, block.block_id])
        body += struct.pack("<I", tick % LOG_TICK_MODULUS)[:3]
        decoded: dict[str, float] = {}
        for var_id, fetch in block.variables:
            var = LOG_TOC[var_id]
            fmt = FETCH_FORMATS[fetch]
            packed = _pack(fmt, float(values[var.full_name]))
            body += packed
            decoded[var.full_name] = struct.unpack("<" + fmt, packed)[0]
        return LogPacket(
            bytes(body), block.block_id, t_ns, tick, self._source.stm32_epoch(t_ns), decoded
        )


def stored_type(var_name: str) -> LogType:
    """The TOC type of a variable by full name (for tests and docs)."""
    for v in LOG_TOC:
        if v.full_name == var_name:
            return v.log_type
    raise KeyError(var_name)

"""The STM32 responder byte by byte (crtp-udp.md §3, §4), as annotated byte literals."""

from __future__ import annotations

import struct

import pytest

from firmware_stubs.stm32 import LOG_CRC, Stm32
from schemas.wire import LOG_TOC

PEER = ("127.0.0.1", 40000)


class FakeWorld:
    """A StateSource with fixed values (the STM32 is the unit under test, not the world)."""

    def log_values(self, t_ns: int) -> dict[str, float]:
        values = {v.full_name: 0.0 for v in LOG_TOC}
        values.update({"range.front": 1234, "mRange.rangeStatusFront": 0, "ctrltarget.yaw": 45.5})
        values["stateEstimate.x"] = t_ns * 1e-9
        return values

    def stm32_tick(self, t_ns: int) -> int:
        return 0x0123_4567 + t_ns // 15_000_000

    def stm32_epoch(self, t_ns: int) -> int:
        return 0


def stm32() -> Stm32:
    return Stm32(FakeWorld())


def test_connect_sequence_replies() -> None:
    s = stm32()
    peer_before = s.peer
    assert s.handle(b"\xff", PEER, 0, 0) == [b"\xff"] and peer_before is None  # scan probe
    # LINKCTRL source -> F1 + magic string padded to 30 bytes
    assert s.handle(b"\xfd\x00", PEER, 0, 0) == [b"\xf1Bitcraze Crazyflie" + b"\0" * 12]
    assert s.peer == PEER
    # PLATFORM VERSION_GET_PROTOCOL -> D1 00 + int32 12
    assert s.handle(b"\xdd\x00", PEER, 0, 0) == [b"\xd1\x00\x0c\x00\x00\x00"]
    # LOG RESET -> 51 05 <id> 00, three data bytes
    assert s.handle(b"\x5d\x05", PEER, 0, 0) == [b"\x51\x05\x00\x00"]
    # LOG TOC_INFO_V2 -> 50 03 <u16 count> <u32 crc> 10 80
    info = s.handle(b"\x5c\x03", PEER, 0, 0)[0]
    assert info == b"\x50\x03" + struct.pack("<HI", len(LOG_TOC), LOG_CRC) + b"\x10\x80"
    # TOC_ITEM_V2 id 0 -> 50 02 00 00 <u16 type 2> "range\0front\0"
    assert s.handle(b"\x5c\x02\x00\x00", PEER, 0, 0) == [b"\x50\x02\x00\x00\x02range\0front\0"]
    # MEM CMD_INFO_NBR -> 0 memories
    assert s.handle(b"\x4c\x01", PEER, 0, 0) == [b"\x40\x01\x00"]
    # PARAM TOC item 0: deck.bcAI, u8 | core | read-only; read -> value 1
    assert s.handle(b"\x2c\x02\x00\x00", PEER, 0, 0) == [b"\x20\x02\x00\x00\x68deck\0bcAI\0"]
    assert s.handle(b"\x2d\x00\x00", PEER, 0, 0) == [b"\x21\x00\x00\x00\x01"]
    # ping echo, verbatim
    ping = b"\xfc\x00" + struct.pack("<d", 1.5)
    assert s.handle(ping, PEER, 0, 0) == [ping]
    assert s.handle(b"\x3c" + bytes(14), PEER, 0, 0) == []  # setpoint: ignored


def test_log_block_create_start_and_data_carry_the_tick() -> None:
    s = stm32()
    # CREATE_V2 block 7: range.front (u16, id 0), ctrltarget.yaw (float, id 3)
    assert s.handle(b"\x5d\x06\x07\x22\x00\x00\x77\x03\x00", PEER, 0, 0) == [b"\x51\x06\x07\x00"]
    assert s.handle(b"\x5d\x06\x07\x22\x00\x00", PEER, 0, 0) == [b"\x51\x06\x07\x11"]  # EEXIST
    assert s.handle(b"\x5d\x03\x07\x01", PEER, 0, 0) == [b"\x51\x03\x07\x00"]  # START 10 ms
    assert s.due_log_packets(9_000_000) == []
    (packet,) = s.due_log_packets(10_000_000)
    tick = 0x0123_4567 + 10_000_000 // 15_000_000
    # 52 <blk> <tick & 0xFFFFFF, 3 B LE> <u16 1234> <float 45.5>
    assert packet.data == b"\x52\x07" + struct.pack("<I", tick)[:3] + struct.pack("<Hf", 1234, 45.5)
    assert packet.tick == tick and packet.values == {"range.front": 1234, "ctrltarget.yaw": 45.5}
    assert len(s.due_log_packets(50_000_000)) == 4
    assert s.handle(b"\x5d\x04\x07", PEER, 0, 0) == [b"\x51\x04\x07\x00"]  # STOP
    assert s.due_log_packets(100_000_000) == []
    assert s.handle(b"\x5d\x02\x07", PEER, 0, 0) == [b"\x51\x02\x07\x00"]  # DELETE
    assert s.handle(b"\x5d\x02\x07", PEER, 0, 0) == [b"\x51\x02\x07\x02"]  # ENOENT


@pytest.mark.parametrize(
    ("request_", "err"),
    [
        (b"\x5d\x06\x01\x22\xff\x00", 2),  # unknown variable -> ENOENT
        (b"\x5d\x06\x01" + b"\x77\x05\x00" * 7, 7),  # 28 bytes of floats -> E2BIG
        (b"\x5d\x07\x09\x22\x00\x00", 2),  # append to a missing block -> ENOENT
        (b"\x5d\x03\x09\x01", 2),  # start a missing block -> ENOENT
    ],
)
def test_log_errors_use_cflibs_codes(request_: bytes, err: int) -> None:
    (reply,) = stm32().handle(request_, PEER, 0, 0)
    assert reply[:3] == b"\x51" + request_[1:3] and reply[3] == err


def test_watchdog_stops_blocks_after_2_s_of_silence() -> None:
    s = stm32()
    s.handle(b"\x5d\x06\x01\x22\x00\x00", PEER, 0, 0)
    s.handle(b"\x5d\x03\x01\x01", PEER, 0, 0)
    s.check_watchdog(1_900_000_000)
    assert s.next_due_ns() is not None
    s.check_watchdog(2_100_000_000)
    assert s.next_due_ns() is None


def test_append_v2_extends_a_block_and_a_dangling_type_byte_is_ignored() -> None:
    s = stm32()
    # CREATE_V2 block 2 with range.front (u16), then APPEND_V2 ctrltarget.yaw (float) + a
    # dangling type byte, as cflib sends when a block has more than 9 variables
    assert s.handle(b"\x5d\x06\x02\x22\x00\x00", PEER, 0, 0) == [b"\x51\x06\x02\x00"]
    assert s.handle(b"\x5d\x07\x02\x77\x03\x00\x22", PEER, 0, 0) == [b"\x51\x07\x02\x00"]
    s.handle(b"\x5d\x03\x02\x02", PEER, 0, 0)  # START, 20 ms
    (packet,) = s.due_log_packets(20_000_000)
    assert packet.data[5:] == struct.pack("<Hf", 1234, 45.5)
    # RESET clears every block
    assert s.handle(b"\x5d\x05", PEER, 0, 0) == [b"\x51\x05\x00\x00"]
    assert s.next_due_ns() is None and s.blocks == {}

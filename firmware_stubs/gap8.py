"""Pure. The GAP8 frame loop and NINA's TCP writes as a schedule of timed writes (simulated ns):
capture, chunk-by-chunk encode and send, tick latched into the trailer after the last chunk."""

from __future__ import annotations

import struct
import zlib
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from firmware_stubs.cpx import cpx_frame
from firmware_stubs.jpeg import encode_gap8, split_chunks
from firmware_stubs.world.drone import Drone
from firmware_stubs.world.world import first_hit
from schemas.wire import (
    CPX_JPEG_BUFFER_BYTES,
    CPX_MAX_CHUNK,
    JPEG_EOI,
    NOMINAL_FPS,
    CameraProtocol,
    NinaOrder,
)

READOUT_NS = 8_000_000
CHUNK_NS = 3_200_000
NINA_WRITE_NS = 200_000
FIRST_CAPTURE_NS = 40_000_000  # after the reset pulse: the GAP8 starts capturing after sync
NEVER_NS = 1 << 62
BOOT_FOOTER_DELAY_NS = 1_000_000  # a reset GAP8 re-sends header and footer this soon
CPX_RESTART_NS = 200_000  # the CPX streamer's last send -> the camera started again


@dataclass(frozen=True, slots=True)
class FrameTruth:
    """Ground truth of one frame (a row of frames.parquet, minus what the link adds)."""

    seq: int  # GAP8 capture counter since boot (gaps = frames never sent)
    tick: int  # the u64 trailer value (-1: CPX, no tick)
    exposure_ns: int  # mid-exposure, ns since the reset pulse
    latch_ns: int  # when the trailer tick was latched (CPX: when encoding ended)
    range_true_mm: int  # geometric distance along the heading at mid-exposure
    ahead: str  # what that distance is to: "wall", "object", "pedestrian" or "none"
    yaw_rate_cmd: float  # the pilot's normalised yaw stick [-1, 1] at mid-exposure
    yaw_rate_cmd_dps: float
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    exposure_time_ns: int  # how long the shutter was open
    jpeg_bytes: int  # size of the reassembled JPEG (header + entropy + FF D9)
    jpeg_crc32: int  # of the reassembled JPEG, to compare with what a client rebuilt


@dataclass(frozen=True, slots=True)
class Write:
    """One NINA ``send()`` at simulated time ``t_ns``."""

    t_ns: int
    data: bytes
    seq: int
    first: bool  # first write of this frame
    last: bool  # last write of this frame (the header after it)
    is_header: bool
    truth: FrameTruth | None  # on the last write only
    damage: str = ""  # on the last write of a frame no receiver can rebuild: the fault's name
    straddle: bool = False  # soi_straddle: send FF, pause, then the rest
    dropped_footer: bool = False  # no_eoi: this frame's FF D9 was never sent


@dataclass(frozen=True, slots=True)
class Gap8Config:
    fps: float = NOMINAL_FPS
    nina_order: NinaOrder = NinaOrder.A
    drop_rate: float = 0.0
    final_4b_rate: float = 0.0  # fault: a 4-B final chunk, whose 12-B packet NINA drops
    stall_at_ns: int = -1  # fault: the camera freezes here ...
    stall_ns: int = 0  # ... for this long
    truncate_rate: float = 0.0  # fault: the encoder output ends early (§3b)
    no_eoi_rate: float = 0.0  # fault: NINA's FF D9 write is lost
    straddle_rate: float = 0.0  # fault: the header's FF D8 straddles two TCP segments
    boot_delay_ns: int = 0  # fault: GAP8 start-up delay
    sync_missed: bool = False  # fault: never synchronised, never captures
    reset_at_ns: int = -1  # fault: GAP8-only reset here
    wifi_kbps: float = 0.0  # fault: link throughput (0 = unlimited)
    wifi_sigma: float = 0.0
    protocol: CameraProtocol = CameraProtocol.PULP  # cpx: Bitcraze's streamer, no tick (§5)
    cpx_buffer_bytes: int = CPX_JPEG_BUFFER_BYTES  # fault: a smaller encoder buffer
    cpx_lost_empty_rate: float = 0.0  # fault: the zero-length chunk never arrives


class Gap8:
    """Produces the NINA write schedule from the drone's camera and clock."""

    def __init__(self, drone: Drone, config: Gap8Config) -> None:
        self.drone = drone
        self.config = config
        self._rng = drone.streams.gap8
        self._period_ns = round(1e9 / config.fps)
        self._next_capture_ns = FIRST_CAPTURE_NS + config.boot_delay_ns
        if config.sync_missed:
            self._next_capture_ns = NEVER_NS  # polling_synch() waits for ever
        self._reset_pending = config.reset_at_ns >= 0
        self._seq = 0
        self._cpx_carry = b""  # encoder output of a frame cut at the CPX buffer
        self._pending: deque[Write] = deque()
        self.header: bytes | None = None

    def next_event_ns(self) -> int:
        """Simulated time of the next write (or of the next capture, which makes writes)."""
        if self._pending:
            return self._pending[0].t_ns
        return self._next_capture_ns + self.drone.capture_lead_ns()

    def pop_due(self, t_ns: int, max_captures: int | None = None) -> list[Write]:
        """Every write due at or before ``t_ns``, in order; with ``max_captures``, stop after
        rendering that many new frames (a busy caller serves its sockets in between)."""
        out: list[Write] = []
        captures = 0
        reset = self.config.reset_at_ns
        if self._reset_pending and t_ns >= reset:
            self._reset(reset)
        while True:
            if not self._pending and self._next_capture_ns + self.drone.capture_lead_ns() <= t_ns:
                if max_captures is not None and captures >= max_captures:
                    return out
                captures += 1
                self._capture()
                continue
            if self._pending and self._pending[0].t_ns <= t_ns:
                out.append(self._pending.popleft())
                continue
            return out

    def _reset(self, reset_ns: int) -> None:
        """GAP8-only reset (§4 row 10b): the frame in progress is cut; at boot the GAP8 sends
        its header and footer again, which NINA (in its DATA state) forwards; then it waits for
        a reset pulse that never comes."""
        self._reset_pending = False
        kept = [w for w in self._pending if w.t_ns < reset_ns]
        self._pending = deque(kept)
        header = self.header or b""
        t = max([reset_ns, *(w.t_ns for w in kept)]) + BOOT_FOOTER_DELAY_NS
        seq = self._seq
        self._pending.append(Write(t, header, seq, True, False, False, None))
        self._pending.append(
            Write(t + NINA_WRITE_NS, JPEG_EOI, seq, False, True, False, None, damage="gap8_reset")
        )
        self._next_capture_ns = NEVER_NS

    def _transfer_ns(self, size: int, kbps: float) -> int:
        return 0 if kbps <= 0 else round(size * 8 / kbps * 1e6)

    def _capture(self) -> None:
        start_ns = self._next_capture_ns
        seq = self._seq
        self._seq += 1
        drone = self.drone
        exposure_time = drone.camera.next_exposure_ns()
        mid_ns = start_ns + exposure_time // 2
        pose = drone.pose_at(mid_ns)
        capture = drone.camera.capture(pose, mid_ns, seq)
        encoded = encode_gap8(capture.image)
        self.header = encoded.header
        chunks = split_chunks(len(encoded.entropy), self._rng)
        dropped = self._rng.random() < self.config.drop_rate
        nina_drops_final = False
        if self.config.final_4b_rate > 0 and self._rng.random() < self.config.final_4b_rate:
            # aideck-stream.md §4.3: final chunk of 4 B + 8 B tick = 12 B, which NINA's
            # `size != 12` filter takes for a transport header: final, footer, header vanish
            chunks = [*split_chunks(len(encoded.entropy) - 4, self._rng), 4]
            nina_drops_final = True
        config = self.config
        entropy = encoded.entropy
        damage = ""
        if config.truncate_rate > 0 and self._rng.random() < config.truncate_rate:
            # the bitstream buffer overflowed: only the first part of the blocks is sent
            keep = int(len(entropy) * self._rng.uniform(0.3, 0.9))
            entropy = entropy[:keep]
            chunks = split_chunks(len(entropy), self._rng)
            damage = "jpeg_truncate"
        no_eoi = config.no_eoi_rate > 0 and self._rng.random() < config.no_eoi_rate
        straddle = config.straddle_rate > 0 and self._rng.random() < config.straddle_rate
        kbps = config.wifi_kbps
        if kbps > 0 and config.wifi_sigma > 0:
            kbps *= float(np.exp(self._rng.normal(0.0, config.wifi_sigma)))
        t = start_ns + capture.exposure_ns + READOUT_NS
        if config.protocol is CameraProtocol.CPX:
            writes, latch_ns, damage = self._cpx_writes(t, encoded.header, entropy, kbps, damage)
            tick = -1
        else:
            writes, latch_ns, tick = self._pulp_writes(
                t, encoded.header, entropy, chunks, kbps, nina_drops_final, no_eoi
            )
        state = drone.flight.state_at(mid_ns)
        ahead_m, ahead_kind = first_hit(drone.plan.world, pose.x_m, pose.y_m, pose.yaw_rad, mid_ns)
        jpeg = encoded.to_jpeg()
        truth = FrameTruth(
            seq=seq,
            tick=tick,
            exposure_ns=mid_ns,
            latch_ns=latch_ns,
            range_true_mm=round(1000 * ahead_m),
            ahead="none" if ahead_kind is None else ahead_kind.name.lower(),
            yaw_rate_cmd=state.stick,
            yaw_rate_cmd_dps=state.yaw_rate_cmd_dps,
            x_m=state.x_m,
            y_m=state.y_m,
            z_m=state.z_m,
            yaw_rad=state.yaw_rad,
            exposure_time_ns=capture.exposure_ns,
            jpeg_bytes=len(jpeg),
            jpeg_crc32=_crc32(jpeg),
        )
        end_ns = writes[-1][0] if writes else latch_ns
        jitter = int(self._rng.normal(0.0, 1.5e6))
        self._next_capture_ns = max(start_ns + self._period_ns + jitter, end_ns + 1_000_000)
        if config.protocol is CameraProtocol.CPX:  # the streamer captures again at once
            self._next_capture_ns = end_ns + CPX_RESTART_NS
        stall = self.config.stall_at_ns
        if 0 <= stall <= self._next_capture_ns and start_ns < stall + self.config.stall_ns:
            self._next_capture_ns = max(self._next_capture_ns, stall + self.config.stall_ns)
        if dropped:
            return
        if nina_drops_final:  # the chunks went out; the frame never completes
            for when, data, _ in writes:
                self._pending.append(Write(when, data, seq, False, False, False, None))
            return
        last = len(writes) - 1
        for i, (when, data, is_header) in enumerate(writes):
            end = i == last
            self._pending.append(
                Write(
                    when,
                    data,
                    seq,
                    i == 0,
                    end,
                    is_header,
                    truth if end and not damage else None,
                    damage=damage if end else "",
                    straddle=straddle and is_header,
                    dropped_footer=no_eoi and end,
                )
            )

    def _pulp_writes(
        self,
        t: int,
        header: bytes,
        entropy: bytes,
        chunks: list[int],
        kbps: float,
        nina_drops_final: bool,
        no_eoi: bool,
    ) -> tuple[list[tuple[int, bytes, bool]], int, int]:
        """NINA's writes of one frame, the latch time and the trailer tick."""
        nina_free = t  # NINA's blocking send() of the previous chunk ends here
        writes: list[tuple[int, bytes, bool]] = []
        offset = 0
        for size in chunks[:-1]:
            t = max(t, nina_free) + CHUNK_NS
            writes.append((t, entropy[offset : offset + size], False))
            nina_free = t + self._transfer_ns(size, kbps)
            offset += size
        t = max(t, nina_free) + CHUNK_NS
        latch_ns = t
        tick = self.drone.clock.gap8_tick_at(latch_ns)
        final = entropy[offset:] + struct.pack("<Q", tick)
        nina = (
            [JPEG_EOI, final] if self.config.nina_order == NinaOrder.A else [final, JPEG_EOI]
        ) + [header]
        if nina_drops_final:
            nina = []
        if no_eoi and nina:
            nina.remove(JPEG_EOI)
        for i, data in enumerate(nina):
            writes.append((t + (i + 1) * NINA_WRITE_NS, data, i == len(nina) - 1))
        return writes, latch_ns, tick

    def _cpx_writes(
        self, t: int, header: bytes, entropy: bytes, kbps: float, damage: str
    ) -> tuple[list[tuple[int, bytes, bool]], int, str]:
        """The streamer encodes the whole frame, then sends its CPX packets one by one (each a
        blocking send): the writes, the time encoding ended, and the frame's damage."""
        config = self.config
        lost_empty = config.cpx_lost_empty_rate > 0 and (
            self._rng.random() < config.cpx_lost_empty_rate
        )
        frame = cpx_frame(
            header,
            entropy,
            buffer_bytes=config.cpx_buffer_bytes,
            carry=self._cpx_carry,
            drop_empty_chunk=lost_empty,
        )
        self._cpx_carry = frame.carry
        encoded_ns = t + CHUNK_NS * max(1, -(-len(entropy) // CPX_MAX_CHUNK))
        writes: list[tuple[int, bytes, bool]] = []
        t = encoded_ns
        for i, packet in enumerate(frame.packets):
            t += NINA_WRITE_NS + self._transfer_ns(len(packet), kbps)
            writes.append((t, packet, i == 0))
        return writes, encoded_ns, damage or frame.damage


def _crc32(data: bytes) -> int:
    return zlib.crc32(data)


def image_of(jpeg: bytes) -> np.ndarray:
    """Decode a reassembled JPEG (tests and the contact sheet)."""
    out = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
    if out is None:
        raise ValueError("not a decodable JPEG")
    image: np.ndarray = out
    return image

"""Adapter. The emulator process: the STM32 on UDP, the GAP8/NINA on TCP, one thread and one
``selectors`` loop; ``t_ns`` (simulated ns since the reset pulse) runs ``time_scale`` × wall."""

from __future__ import annotations

import contextlib
import select
import selectors
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable

from firmware_stubs.config import EmulatorConfig
from firmware_stubs.errors import EmulatorError
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.nina import NinaClient, NinaLink
from firmware_stubs.stm32 import LogPacket, Stm32, Stm32Config
from firmware_stubs.truth import Truth, write_flight_truth, write_truth
from firmware_stubs.world.drone import Drone
from firmware_stubs.world.hover import RemoteFlight

LOOPBACK = "127.0.0.1"
# SO_TIMESTAMPNS (= SCM_TIMESTAMPNS, struct timespec): Python's socket module may lack the name
SO_TIMESTAMPNS: int = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform == "linux" else -1)
MAX_SLEEP_S = 0.02
LAG_WARN_NS = 200_000_000  # simulated: writes this late mean the loop could not keep up


class Emulator(NinaLink):
    """Both emulated MCUs over one :class:`~firmware_stubs.world.drone.Drone`."""

    def __init__(self, config: EmulatorConfig) -> None:
        self._mono0 = time.monotonic_ns()  # simulated time starts with the process
        self._running = not config.start_on_connect  # ...or with the first client
        if config.time_scale <= 0:
            raise EmulatorError(f"--time-scale must be > 0, got {config.time_scale!r}")
        if config.fps <= 0 or config.fps > 60:
            raise EmulatorError(f"--fps must be in (0, 60], got {config.fps!r}")
        self.config = config
        faults = config.faults
        self._boot_ns = faults.boot_ms * 1_000_000
        if config.pilot not in ("scripted", "remote"):
            raise EmulatorError(f"--pilot must be scripted or remote, got {config.pilot!r}")
        self.drone = Drone(config.scenario, config.seed, faults, remote=config.pilot == "remote")
        flight = self.drone.flight
        self.remote = flight if isinstance(flight, RemoteFlight) else None
        self.stm32 = Stm32(self.drone, Stm32Config(faults.stm32_drift_ppm), self.remote)
        self._uplink_rng = self.drone.streams.uplink
        self._held_setpoint: bytes | None = None  # setpoint_reorder: waits for the next
        self._last_arrival_ns = -(1 << 62)
        self._reboots_ns = sorted(
            int(s * 1e9) for s in (faults.stm32_reboot_s, faults.stm32_reboot_again_s) if s >= 0
        )
        self.gap8 = Gap8(
            self.drone,
            Gap8Config(
                config.fps,
                faults.nina_order,
                faults.camera_drop,
                final_4b_rate=faults.final_4b,
                stall_at_ns=int(faults.camera_stall_s * 1e9) if faults.camera_stall_s >= 0 else -1,
                stall_ns=faults.camera_stall_ms * 1_000_000,
                truncate_rate=faults.jpeg_truncate,
                no_eoi_rate=faults.no_eoi,
                straddle_rate=faults.soi_straddle,
                boot_delay_ns=faults.gap8_boot_ms * 1_000_000,
                sync_missed=faults.sync_missed,
                reset_at_ns=_at_ns(faults.gap8_reset_s),
                wifi_kbps=faults.wifi_kbps,
                wifi_sigma=faults.wifi_sigma,
                protocol=config.camera_protocol,
                cpx_buffer_bytes=faults.cpx_buffer_bytes,
                cpx_lost_empty_rate=faults.cpx_lost_empty,
            ),
        )
        self.injected: Counter[str] = Counter()
        self.max_lag_ns = 0  # simulated ns: how late the latest-sent write went out
        self._rst_at_ns = _at_ns(faults.tcp_rst_s)
        self._silent_from_ns = _at_ns(faults.tcp_silent_s)
        self._silent_until_ns = self._silent_from_ns + faults.tcp_silent_ms * 1_000_000
        self._silent = False
        self._nina_restart_ns = _at_ns(faults.nina_restart_s)
        self._bad_header: bytes | None = None  # after a NINA restart: what it sends as header
        self._refuse_until_ns: int | None = None
        self._hang_left = 0
        self._radio_rng = self.drone.streams.radio
        self._link_rng = self.drone.streams.link
        self._held: LogPacket | None = None  # radio_reorder: a packet waiting for the next
        self._close_at_ns = int(faults.tcp_close_s * 1e9) if faults.tcp_close_s >= 0 else None
        self._radio_down_until_ns: int | None = None
        self._radio_port = config.radio_port
        self.truth = Truth()
        self._stop = False
        self._selector = selectors.DefaultSelector()
        self._udp = self._bind_udp(config.radio_port)
        self._listener = self._bind_tcp(config.camera_port)
        self._camera_port = self._listener.getsockname()[1]
        self._client: NinaClient | None = None
        self._dropped_at_ns = -(1 << 62)  # simulated time the last TCP client went
        self._selector.register(self._udp, selectors.EVENT_READ, "udp")
        self._selector.register(self._listener, selectors.EVENT_READ, "listen")

    # ---------------------------------------------------------------- sockets
    @staticmethod
    def _bind_udp(port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((LOOPBACK, port))
        except OSError as err:
            sock.close()
            raise EmulatorError(
                f"cannot bind UDP {LOOPBACK}:{port!r}: {err}; pass --radio-port 0 for a free port"
            ) from err
        sock.setblocking(False)
        with contextlib.suppress(OSError):  # the kernel stamps each arrival (Linux)
            if SO_TIMESTAMPNS >= 0:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        return sock

    @staticmethod
    def _bind_tcp(port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((LOOPBACK, port))
        except OSError as err:
            sock.close()
            raise EmulatorError(
                f"cannot bind TCP {LOOPBACK}:{port!r}: {err}; pass --camera-port 0 for a free port"
            ) from err
        sock.listen(1)  # NINA: listen(sock, 1), one client at a time
        sock.setblocking(False)
        return sock

    @property
    def radio_uri(self) -> str:
        return f"udp://{LOOPBACK}:{self._udp.getsockname()[1]}"

    @property
    def camera_uri(self) -> str:
        return f"tcp://{LOOPBACK}:{self._listener.getsockname()[1]}"

    def ready_line(self) -> str:
        return f"emulator ready radio={self.radio_uri} camera={self.camera_uri}"

    # ------------------------------------------------------------------ time
    def now_t_ns(self) -> int:
        """Simulated ns since the reset pulse (negative during the boot before it)."""
        if not self._running:
            return -self._boot_ns
        elapsed = time.monotonic_ns() - self._mono0
        return int(elapsed * self.config.time_scale) - self._boot_ns

    def _client_arrived(self) -> None:
        """``start_on_connect``: the first client starts the simulated clock."""
        if not self._running:
            self._mono0 = time.monotonic_ns()
            self._running = True

    def _wall_s_until(self, t_ns: int) -> float:
        return (t_ns - self.now_t_ns()) / self.config.time_scale * 1e-9

    def request_stop(self) -> None:
        """Ask the loop to finish (signal handlers call this)."""
        self._stop = True

    # ------------------------------------------------------------------ loop
    def serve(self, on_ready: Callable[[str], None] | None = None) -> Truth:
        """Serve until the duration is over or :meth:`request_stop`; then write the truth."""
        if on_ready is not None:
            on_ready(self.ready_line())
        end_t = None
        if self.config.duration_s is not None:
            end_t = int(self.config.duration_s * 1e9) - self._boot_ns
        try:
            while not self._stop:
                now = self.now_t_ns()
                if end_t is not None and now >= end_t:
                    break
                if self.remote is not None:
                    self._serve_udp()  # packets that came meanwhile, before the flight steps on
                self._tick(now)
                deadlines = [self.gap8.next_event_ns()]
                due = self.stm32.next_due_ns()
                if due is not None:
                    deadlines.append(due)
                if end_t is not None:
                    deadlines.append(end_t)
                timeout = min(MAX_SLEEP_S, max(0.0, self._wall_s_until(min(deadlines))))
                for key, _ in self._selector.select(timeout):
                    self._on_ready(key.data)
        finally:
            self.close()
        if self.max_lag_ns > LAG_WARN_NS:
            # frames left late and in bursts: a recorder's sync may rightly refuse to match them
            lag_ms = self.max_lag_ns / self.config.time_scale / 1e6
            print(
                f"emulator: fell up to {lag_ms:.0f} ms (wall) behind its schedule; the machine "
                "was too busy for this --time-scale",
                file=sys.stderr,
            )
        if self._held_setpoint is not None:  # held back for a next one that never came
            self.injected["setpoints_lost"] += 1
        if self.remote is not None:
            self.remote.state_at(max(0, self.now_t_ns()))  # the trajectory up to the end
            if self.remote.log.late_packets:
                self.injected["setpoints_late"] += self.remote.log.late_packets
        if self.config.truth_dir is not None:
            write_truth(
                self.config.truth_dir, self.truth.frames, self.truth.samples, dict(self.injected)
            )
            if self.remote is not None:
                write_flight_truth(self.config.truth_dir, self.remote)
        return self.truth

    def close(self) -> None:
        if self._client is not None:
            self._drop_client()
        for sock in (self._udp, self._listener):  # closed ones too (close() is idempotent)
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(sock)
            sock.close()
        self._selector.close()

    def _tick(self, now: int) -> None:
        if self._reboots_ns and now >= self._reboots_ns[0]:
            # the STM32 reboots: no log packets for a while, then its counter restarts (clock)
            back_ns = self._reboots_ns.pop(0) + self.config.faults.stm32_reboot_ms * 1_000_000
            self.stm32.rebooting_until_ns = back_ns
            if self.config.faults.stm32_reboot_drops_link:
                self._radio_down_until_ns = back_ns
                self._take_radio_down()
        if self._radio_down_until_ns is not None and now >= self._radio_down_until_ns:
            self._radio_down_until_ns = None
            self._bring_radio_up()
        if self._close_at_ns is not None and now >= self._close_at_ns:
            self._close_at_ns = None
            if self._client is not None:
                self.injected["tcp_close"] += 1
            self._drop_client()  # NINA loses the client mid-frame (aideck-stream.md §4.5)
            self._after_nina_drop(now)
        if 0 <= self._rst_at_ns <= now:
            self._rst_at_ns = -1
            if self._client is not None:
                self.injected["tcp_rst"] += 1
                with contextlib.suppress(OSError):  # linger 0: close() sends RST, not FIN
                    self._client.sock.setsockopt(
                        socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0)
                    )
            self._drop_client()
            self._after_nina_drop(now)
        if 0 <= self._nina_restart_ns <= now:
            self._nina_restart_ns = -1
            self.injected["nina_restart"] += 1
            self._bad_header = b""  # learnt from the next packet
            self._drop_client()
        if self._refuse_until_ns is not None and now >= self._refuse_until_ns:
            self._refuse_until_ns = None
            self._listen_again()
        self._silent = 0 <= self._silent_from_ns <= now < self._silent_until_ns
        self.stm32.check_watchdog(time.monotonic_ns())
        # one frame rendered per loop turn: an emulator behind on a loaded box still answers
        # cflib (a starved UDP handshake never completes) between two renders
        for write in self.gap8.pop_due(now, max_captures=1):
            self.max_lag_ns = max(self.max_lag_ns, now - write.t_ns)
            self._deliver(write)
        # ...and the log stream never runs ahead of the GAP8's schedule: behind, both catch up
        # together, one frame period per turn. Sending every due packet at once let the logs
        # take the CPU while the frames fell further behind (20x on a busy box: frames 70
        # simulated s behind the logs, the recorder's camera link timed out, and the frames
        # due before it went were never sent), and made a turn long enough to starve cflib.
        for packet in self.stm32.due_log_packets(min(now, self.gap8.next_event_ns())):
            self._send_log(packet)

    def _after_nina_drop(self, now: int) -> None:
        """tcp_refuse_ms: stop listening for a while; tcp_hang_connects: then hang accepts."""
        faults = self.config.faults
        self._hang_left = faults.tcp_hang_connects
        if faults.tcp_refuse_ms > 0:
            self._refuse_until_ns = now + faults.tcp_refuse_ms * 1_000_000
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(self._listener)
            self._listener.close()  # connect() now gets ECONNREFUSED

    def _listen_again(self) -> None:
        self._listener = self._bind_tcp(self._camera_port)
        if self._client is None:
            self._selector.register(self._listener, selectors.EVENT_READ, "listen")

    def _take_radio_down(self) -> None:
        """A real reboot loses the link: close the UDP port, so cflib's next datagram gets
        ICMP port-unreachable and cflib reports the link lost (crtp-udp.md §2, Errors)."""
        self._radio_port = self._udp.getsockname()[1]
        with contextlib.suppress(KeyError, ValueError):
            self._selector.unregister(self._udp)
        self._udp.close()
        self.stm32.blocks.clear()  # a fresh STM32 has no log blocks
        self.stm32.peer = None

    def _bring_radio_up(self) -> None:
        self._udp = self._bind_udp(self._radio_port)
        self._selector.register(self._udp, selectors.EVENT_READ, "udp")

    def _on_ready(self, what: str) -> None:
        if what == "udp":
            self._serve_udp()
        elif what == "listen":
            self._accept()
        elif what == "client":
            self._client_event()

    # ------------------------------------------------------------------ radio
    def _serve_udp(self) -> None:
        for _ in range(256):  # drain what is queued, then let the loop run
            try:
                data, ancillary, _flags, addr = self._udp.recvmsg(2048, 64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a client that went away
                continue
            self._client_arrived()
            t_ns = self.now_t_ns() if self.remote is None else self._arrival_t_ns(ancillary)
            for datagram in self._uplink(data):
                for reply in self.stm32.handle(datagram, addr, t_ns, time.monotonic_ns()):
                    self._sendto(reply, addr)

    def _arrival_t_ns(self, ancillary: list[tuple[int, int, bytes]]) -> int:
        """Simulated time the datagram reached the socket (the kernel's stamp), so a loop that
        was descheduled for a while does not see setpoints late; never before the last one or
        after now."""
        now = self.now_t_ns()
        t_ns = now
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
                sec, nsec = struct.unpack_from("qq", data)
                mono = sec * 1_000_000_000 + nsec - (time.time_ns() - time.monotonic_ns())
                t_ns = int((mono - self._mono0) * self.config.time_scale) - self._boot_ns
        self._last_arrival_ns = min(now, max(self._last_arrival_ns, t_ns))
        return self._last_arrival_ns

    def _uplink(self, data: bytes) -> list[bytes]:
        """What of one received datagram reaches the STM32 (setpoint_* faults: ports 3, 7)."""
        faults = self.config.faults
        if not (faults.setpoint_loss or faults.setpoint_dup or faults.setpoint_reorder):
            return [data]
        if not data or (data[0] >> 4) not in (3, 7):
            return [data]
        rng = self._uplink_rng
        if faults.setpoint_loss > 0 and rng.random() < faults.setpoint_loss:
            self.injected["setpoints_lost"] += 1
            return []
        out = [data]
        if faults.setpoint_dup > 0 and rng.random() < faults.setpoint_dup:
            self.injected["setpoints_duplicated"] += 1
            out.append(data)
        if self._held_setpoint is not None:
            out.append(self._held_setpoint)  # the held-back one arrives after this one
            self._held_setpoint = None
        elif faults.setpoint_reorder > 0 and rng.random() < faults.setpoint_reorder:
            self.injected["setpoints_reordered"] += 1
            self._held_setpoint = data
            return []
        return out

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Send one datagram; True when the kernel took it.

        A full send buffer is waited out (up to 1 s), never answered by dropping: a lost reply
        hangs cflib for ever (crtp-udp.md §6.1).
        """
        deadline = time.monotonic_ns() + 1_000_000_000
        while True:
            try:
                self._udp.sendto(data, addr)
                return True
            except (BlockingIOError, InterruptedError):
                if time.monotonic_ns() > deadline:
                    return False
                select.select([], [self._udp], [], 0.01)
            except OSError:
                return False  # the peer's port is gone; cflib reconnects from a new port

    def _send_log(self, packet: LogPacket) -> None:
        peer = self.stm32.peer
        if peer is None:
            return
        faults = self.config.faults
        if faults.radio_loss > 0 and self._radio_rng.random() < faults.radio_loss:
            return
        if faults.radio_short > 0 and self._radio_rng.random() < faults.radio_short:
            # cut short anywhere after the CRTP header byte: not in the truth, counted
            cut = int(self._radio_rng.integers(1, len(packet.data)))
            if self._sendto(packet.data[:cut], peer):
                self.injected["log_packets_short"] += 1
            return
        reorder = faults.radio_reorder
        if reorder > 0 and self._held is None and self._radio_rng.random() < reorder:
            self._held = packet
            return
        copies = 2 if faults.radio_dup > 0 and self._radio_rng.random() < faults.radio_dup else 1
        for _ in range(copies):
            self._send_and_record(packet, peer)
        if self._held is not None:
            held, self._held = self._held, None
            self._send_and_record(held, peer)

    def _send_and_record(self, packet: LogPacket, peer: tuple[str, int]) -> None:
        if not self._sendto(packet.data, peer):
            return
        row: dict[str, object] = {
            "block": packet.block_id,
            "tick": packet.tick,
            "epoch": packet.epoch,
            "true_ns": packet.t_ns,
        }
        row.update(packet.values)
        self.truth.samples.append(row)


def _at_ns(seconds: float) -> int:
    """A fault's simulated second as ns; -1 (never) for a negative one."""
    return int(seconds * 1e9) if seconds >= 0 else -1

"""Pure. The emulator's fault switches (``--fault NAME=VALUE``): name, type, default (off) and help;
``emulate --list-faults`` prints them."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, fields, replace

from firmware_stubs.errors import EmulatorError
from schemas.wire import CameraProtocol, NinaOrder


@dataclass(frozen=True, slots=True)
class Faults:
    """All switches; field comments are the ``--list-faults`` help."""

    camera_drop: float = 0.0  # probability that a captured frame is never sent (GAP8/NINA drop)
    radio_loss: float = 0.0  # probability that a LOGDATA packet is lost (replies never are)
    stm32_reboot_s: float = -1.0  # reboot the STM32 at this simulated second (new tick epoch)
    stm32_reboot_ms: int = 300  # how long the rebooting STM32 sends no log packets
    stm32_resync_ms: int = 600  # reboot -> its new reset pulse (logs carry tick 0 meanwhile)
    stm32_reboot_drops_link: bool = False  # the reboot closes the UDP port (cflib: link lost)
    stm32_reboot_again_s: float = -1.0  # a second STM32 reboot at this simulated second
    tick_start: int = 0  # GPIO counters start here (0xFFFF00 → 24-bit wrap; 0xD8F0 → FF D8 trailer)
    nina_order: NinaOrder = NinaOrder.A  # where NINA puts FF D9: A legacy, B fixed firmware
    drift_ppm: float = 80.0  # GAP8 oscillator error (+ = slower ticks)
    rearm_jitter_us: float = 40.0  # mean extra delay of each 15 ms re-arm
    stm32_drift_ppm: float = -25.0  # STM32 crystal error (log schedule)
    boot_ms: int = 100  # process start -> the GPIO reset pulse (tick 0)
    radio_dup: float = 0.0  # probability that a LOGDATA packet is sent twice
    radio_reorder: float = 0.0  # probability that a LOGDATA packet is held back behind the next
    stm32_tick_offset: int = 0  # constant STM32 - GAP8 counter offset (RX1 sampled floating)
    stm32_lost_ticks_s: float = -1.0  # at this second the starved STM32 poll misses 2 edges
    tcp_split: float = 0.0  # probability that a NINA write reaches TCP as 2-4 smaller sends
    final_4b: float = 0.0  # probability of a 4-B final chunk: NINA drops the 12-B packet
    camera_stall_s: float = -1.0  # the GAP8 camera freezes at this second (ticks go on)
    camera_stall_ms: int = 1500  # for this long
    tcp_close_s: float = -1.0  # the NINA drops the TCP client at this second (mid-frame)
    radio_short: float = 0.0  # probability that a LOGDATA packet arrives cut short
    soi_straddle: float = 0.0  # probability that a header's FF | D8 go in two TCP segments
    jpeg_truncate: float = 0.0  # probability that the encoder's output is cut short (§3b)
    no_eoi: float = 0.0  # probability that NINA's FF D9 footer write is lost
    tcp_rst_s: float = -1.0  # the NINA resets (RST) the TCP client at this second
    tcp_silent_s: float = -1.0  # from this second the NINA sends nothing (connection stays up)
    tcp_silent_ms: int = 3000  # for this long
    tcp_refuse_ms: int = 0  # after a tcp_close/tcp_rst the NINA refuses connections this long
    tcp_hang_connects: int = 0  # after a tcp_close/tcp_rst this many accepts get nothing
    gap8_boot_ms: int = 0  # GAP8 start-up delay: its first capture this much later
    nina_restart_s: float = -1.0  # NINA restarts alone: client dropped, bad header from then on
    sync_missed: bool = False  # the GAP8 misses the reset pulse: no tick, no frame, ever
    gap8_reset_s: float = -1.0  # the GAP8 alone resets (mid-frame) and waits for a pulse
    wifi_kbps: float = 0.0  # link throughput: NINA's blocking send stalls the GAP8 (0 = inf)
    wifi_sigma: float = 0.0  # per-frame log-normal spread of that throughput (link quality)
    setpoint_loss: float = 0.0  # probability that a setpoint packet never reaches the STM32
    setpoint_dup: float = 0.0  # probability that a setpoint packet reaches it twice
    setpoint_reorder: float = 0.0  # probability that a setpoint is held back behind the next
    cpx_buffer_bytes: int = 15 * 1024  # CPX: the encoder buffer; bigger frames are cut there
    cpx_lost_empty: float = 0.0  # CPX: probability that a frame's zero-length chunk is lost


FAULT_HELP: dict[str, str] = {
    "camera_drop": "probability that a captured frame is never sent (GAP8/NINA drop)",
    "radio_loss": "probability that a LOGDATA packet is lost (replies never are)",
    "stm32_reboot_s": "reboot the STM32 at this simulated second (a new tick epoch); <0 = never",
    "stm32_reboot_ms": "how long the rebooting STM32 sends no log packets",
    "stm32_resync_ms": "reboot -> its new reset pulse (its logs carry tick 0 meanwhile)",
    "stm32_reboot_drops_link": "1: the reboot closes the UDP port for stm32_reboot_ms, so cflib "
    "reports the link lost and the collector must reconnect (blocks are gone); 0: blocks survive",
    "stm32_reboot_again_s": "a second STM32 reboot at this simulated second; <0 = never",
    "tick_start": "GPIO counters start here (0xFFFF00: 24-bit wrap soon; 0xD8F0: FF D8 trailer)",
    "nina_order": "where NINA puts FF D9: A (legacy, default) or B (fixed firmware)",
    "drift_ppm": "GAP8 oscillator error in ppm (+ = slower ticks)",
    "rearm_jitter_us": "mean extra delay of each 15 ms re-arm, µs",
    "stm32_drift_ppm": "STM32 crystal error in ppm (the log schedule)",
    "boot_ms": "process start -> the GPIO reset pulse (tick 0), simulated ms",
    "radio_dup": "probability that a LOGDATA packet is sent twice",
    "radio_reorder": "probability that a LOGDATA packet is held back and sent after the next",
    "stm32_tick_offset": "constant STM32 minus GAP8 counter offset (RX1 sampled while floating)",
    "stm32_lost_ticks_s": "at this second the starved STM32 poll task misses 2 edges for good",
    "tcp_split": "probability that a NINA write reaches TCP as 2-4 smaller send() calls",
    "final_4b": "probability of a 4-B final chunk: NINA's size != 12 filter drops it (frame merge)",
    "camera_stall_s": "the GAP8 camera freezes at this second; ticks keep running; <0 = never",
    "camera_stall_ms": "how long the camera freeze lasts, simulated ms",
    "tcp_close_s": "the NINA drops its TCP client at this second, mid-frame (FIN); <0 = never",
    "radio_short": "probability that a LOGDATA packet arrives cut short (cflib cannot decode it)",
    "soi_straddle": "probability that a header write goes as FF, a pause, then D8...: the SOI "
    "straddles two TCP reads (§4 row 1, forced)",
    "jpeg_truncate": "probability that the encoder's buffer overflows: the frame's entropy data "
    "ends early, trailer, footer and header follow as usual (§3b, §4 row 5)",
    "no_eoi": "probability that NINA's FF D9 footer write of a frame is lost (§4 row 5)",
    "tcp_rst_s": "the NINA resets its TCP client (RST, not FIN) at this second; <0 = never",
    "tcp_silent_s": "from this second the NINA sends nothing but keeps the connection; <0 = never",
    "tcp_silent_ms": "how long the connected-but-silent spell lasts, simulated ms",
    "tcp_refuse_ms": "after tcp_close_s/tcp_rst_s the NINA refuses connections this long (ms)",
    "tcp_hang_connects": "after tcp_close_s/tcp_rst_s this many connections are accepted and "
    "then served nothing (hanging reconnects, §4 row 7)",
    "gap8_boot_ms": "GAP8 start-up delay (NINA's 1 s SPI wait and more): first capture this "
    "much later, simulated ms (§4 row 8)",
    "nina_restart_s": "the NINA restarts without the GAP8 at this second: client dropped, its "
    "stored header is the first packet it got, so no JPEG header again (§4 row 8); <0 = never",
    "sync_missed": "1: the GAP8 misses the STM32's reset pulse and waits for ever: no GPIO tick, "
    "no frame (§4 row 9)",
    "gap8_reset_s": "the GAP8 alone resets at this second, mid-frame: it re-sends its boot header "
    "and footer, then waits for a pulse that never comes; ticks stop (§4 row 10b); <0 = never",
    "wifi_kbps": "Wi-Fi throughput, kbit/s (simulated): each NINA send blocks the SPI and the "
    "GAP8 for its transfer time, so the latched tick lags more on a slow link (§4 row 12); 0 = inf",
    "wifi_sigma": "per-frame log-normal spread of wifi_kbps (link quality changes)",
    "setpoint_loss": "probability that a setpoint packet (CRTP ports 3 and 7, host to drone) is "
    "lost on the way (--pilot remote)",
    "setpoint_dup": "probability that a setpoint packet reaches the STM32 twice",
    "setpoint_reorder": "probability that a setpoint packet is held back and delivered after the "
    "next one (the drone flies the older one last)",
    "cpx_buffer_bytes": "CPX: the streamer's JPEG buffer; a frame over it is cut there and the "
    "rest shifts into the next frame (both damaged, §5.4); default 15 KB",
    "cpx_lost_empty": "CPX: probability that the zero-length chunk after an entropy size of an "
    "exact multiple of 1020 B is lost (a byte-counting receiver must not need it)",
}

# faults of the pulp-dronet stream's own framing: refused with --camera-protocol cpx
PULP_ONLY = ("nina_order", "final_4b", "soi_straddle", "no_eoi", "nina_restart_s", "gap8_reset_s")


PROBABILITIES = (
    "camera_drop",
    "radio_loss",
    "radio_dup",
    "radio_reorder",
    "tcp_split",
    "final_4b",
    "radio_short",
    "soi_straddle",
    "jpeg_truncate",
    "no_eoi",
    "setpoint_loss",
    "setpoint_dup",
    "setpoint_reorder",
    "cpx_lost_empty",
)


# switches that are rates, counts or durations: a negative value means nothing
NON_NEGATIVE = (
    "stm32_reboot_ms",
    "stm32_resync_ms",
    "tick_start",
    "rearm_jitter_us",
    "boot_ms",
    "camera_stall_ms",
    "tcp_silent_ms",
    "tcp_refuse_ms",
    "tcp_hang_connects",
    "gap8_boot_ms",
    "wifi_kbps",
    "wifi_sigma",
)
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def describe_faults() -> list[tuple[str, str, str]]:
    """(name, default, help) for every fault."""
    helps = FAULT_HELP
    defaults = Faults()
    return [(f.name, str(getattr(defaults, f.name)), helps.get(f.name, "")) for f in fields(Faults)]


def check_protocol(faults: Faults, protocol: CameraProtocol) -> None:
    """Refuse a fault of the pulp-dronet stream's framing on a CPX stream."""
    if protocol is not CameraProtocol.CPX:
        return
    nominal = Faults()
    used = [name for name in PULP_ONLY if getattr(faults, name) != getattr(nominal, name)]
    if used:
        raise EmulatorError(
            f"fault {used[0]!r} belongs to the pulp-dronet stream; drop it or use "
            "--camera-protocol pulp"
        )


def parse_faults(items: Iterable[str]) -> Faults:
    """``parse_faults(["radio_loss=0.01", "nina_order=B"])``; bad input raises EmulatorError."""
    faults = Faults()
    known = {f.name: f for f in fields(Faults)}
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in known:
            raise EmulatorError(
                f"bad fault {item!r}: expected NAME=VALUE with NAME one of {sorted(known)!r} "
                "(see `dronet-collect emulate --list-faults`)"
            )
        current = getattr(faults, name)
        try:
            value: object
            if isinstance(current, NinaOrder):
                value = NinaOrder(raw.strip().upper())
            elif isinstance(current, bool):
                word = raw.strip().lower()
                if word not in _TRUE + _FALSE:
                    raise ValueError(f"{raw!r} is not a boolean; give 1 or 0")
                value = word in _TRUE
            elif isinstance(current, int):
                value = int(raw.strip(), 0)
            else:
                value = float(raw)
        except ValueError as err:
            raise EmulatorError(f"bad value in fault {item!r}: {err}") from err
        if name in PROBABILITIES and not 0.0 <= float(value) <= 1.0:
            raise EmulatorError(f"fault {item!r} is a probability; give a value in [0, 1]")
        if isinstance(value, float) and not math.isfinite(value):
            raise EmulatorError(f"fault {item!r} is not a finite number")
        if name in NON_NEGATIVE and isinstance(value, int | float) and value < 0:
            raise EmulatorError(f"fault {item!r} must be >= 0 (a rate, a count or a duration)")
        faults = replace(faults, **{name: value})  # type: ignore[arg-type]
    return faults

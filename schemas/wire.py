"""Pure. Wire constants shared by the emulated MCUs and the collector (byte-level facts:
``docs/protocols.md``)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from schemas.errors import ConfigError

# ------------------------------------------------------------------- default endpoints
# Tests, benchmarks and the demo only ever use loopback; a real drone's address is only used
# when a person passes it on the command line.
DEFAULT_RADIO_URI: Final = "udp://127.0.0.1:19850"
DEFAULT_CAMERA_URI: Final = "tcp://127.0.0.1:5000"
DEFAULT_RADIO_PORT: Final = 19850
DEFAULT_CAMERA_PORT: Final = 5000
REAL_RADIO_URI: Final = "radio://0/80/2M"  # Crazyradio PA, for the docs and --help only
REAL_CAMERA_URI: Final = "tcp://192.168.4.1:5000"  # AI-deck NINA soft-AP, docs and --help only

# ---------------------------------------------------------------------- GPIO tick clock
TICK_PERIOD_NS: Final = 15_000_000  # GAP8 re-arms a 15 ms timer; the STM32 counts both edges
LOG_TICK_BITS: Final = 24  # a CRTP log packet carries the tick's low 24 bits
LOG_TICK_MODULUS: Final = 1 << LOG_TICK_BITS

# ------------------------------------------------------------------------ camera stream
IMAGE_WIDTH: Final = 324  # Himax HM01B0 QVGA as the GAP8 crops it
IMAGE_HEIGHT: Final = 244
JPEG_HEADER_SIZE: Final = 306  # SOI + DQT + DHT + SOF0 + SOS, sent after every frame
JPEG_SOI: Final = b"\xff\xd8"
JPEG_EOI: Final = b"\xff\xd9"
TICK_TRAILER_SIZE: Final = 8  # u64 little-endian tick after the final entropy chunk
CHUNK_MIN_BYTES: Final = 765  # non-final entropy chunks are 765..1024 B
CHUNK_MAX_BYTES: Final = 1024
NOMINAL_FPS: Final = 10.0


class NinaOrder(StrEnum):
    """Where the NINA firmware puts the ``FF D9`` footer relative to the final chunk."""

    A = "A"  # legacy (<= 2020-12): FF D9, final‖tick, header
    B = "B"  # fixed (>= 2021-03): final‖tick, FF D9, header


class CameraProtocol(StrEnum):
    """Which AI-deck firmware streams the camera (``--camera-protocol``)."""

    PULP = "pulp"  # pulp-dronet frame streamer: headerless TCP, GPIO tick trailer
    CPX = "cpx"  # Bitcraze wifi-img-streamer: CPX packets, no tick


def camera_protocol(value: str) -> CameraProtocol:
    """``--camera-protocol`` as given; a bad value raises a one-line :class:`ConfigError`."""
    try:
        return CameraProtocol(value.strip().lower())
    except ValueError:
        choices = ", ".join(repr(p.value) for p in CameraProtocol)
        raise ConfigError(
            f"bad --camera-protocol {value!r}: expected one of {choices} (pulp: the pulp-dronet "
            "firmware, cpx: Bitcraze's stock wifi-img-streamer)"
        ) from None


# CPX packet on TCP: u16 LE length (route + function + payload) | route | function | payload
CPX_LENGTH_SIZE: Final = 2
CPX_MAX_LENGTH: Final = 1022  # the MTU: so a data chunk carries at most 1020 B
CPX_MAX_CHUNK: Final = CPX_MAX_LENGTH - 2
CPX_ROUTE_IMAGE: Final = 0x63  # LP | source GAP8 (4) << 3 | destination host (3)
CPX_ROUTE_LP: Final = 0x40  # "last packet": set on every chunk by the streamer, means nothing
CPX_FUNCTION_APP: Final = 0x05
CPX_IMAGE_MAGIC: Final = 0xBC
CPX_IMAGE_HEADER: Final = "<BHHBBI"  # magic, width, height, depth, type (0 raw, 1 JPEG), size
CPX_IMAGE_HEADER_SIZE: Final = 11
CPX_TYPE_RAW: Final = 0
CPX_TYPE_JPEG: Final = 1
CPX_JPEG_BUFFER_BYTES: Final = 15 * 1024  # the streamer's encoder buffer; larger frames are cut


# ------------------------------------------------------------------------------- CRTP
CRTP_PORT_CONSOLE: Final = 0
CRTP_PORT_PARAM: Final = 2
CRTP_PORT_COMMANDER: Final = 3
CRTP_PORT_MEM: Final = 4
CRTP_PORT_LOGGING: Final = 5
CRTP_PORT_PLATFORM: Final = 13
CRTP_PORT_LINKCTRL: Final = 15
PLATFORM_PROTOCOL_VERSION: Final = 12
LOG_BLOCK_MAX_PAYLOAD: Final = 26  # bytes of values per log block (cflib and firmware limit)


class LogType(StrEnum):
    """cflib's names of the log variable types; the TOC type byte is :data:`LOG_TYPE_IDS`."""

    UINT8 = "uint8_t"
    UINT16 = "uint16_t"
    UINT32 = "uint32_t"
    INT8 = "int8_t"
    INT16 = "int16_t"
    INT32 = "int32_t"
    FLOAT = "float"
    FP16 = "FP16"


LOG_TYPE_IDS: Final[dict[LogType, int]] = {
    LogType.UINT8: 1,
    LogType.UINT16: 2,
    LogType.UINT32: 3,
    LogType.INT8: 4,
    LogType.INT16: 5,
    LogType.INT32: 6,
    LogType.FLOAT: 7,
    LogType.FP16: 8,
}
LOG_TYPE_SIZES: Final[dict[LogType, int]] = {
    LogType.UINT8: 1,
    LogType.UINT16: 2,
    LogType.UINT32: 4,
    LogType.INT8: 1,
    LogType.INT16: 2,
    LogType.INT32: 4,
    LogType.FLOAT: 4,
    LogType.FP16: 2,
}


@dataclass(frozen=True, slots=True)
class LogVariable:
    """One log TOC entry, ``group.name`` of ``log_type`` (``len(group)+len(name) <= 24``)."""

    group: str
    name: str
    log_type: LogType
    unit: str  # for docs and plots: "mm", "deg/s", "m", "V", ...

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


# The emulated STM32's log TOC, in TOC order (ids are the indices). DESIGN §3, crtp-udp.md §4.
LOG_TOC: Final[tuple[LogVariable, ...]] = (
    LogVariable("range", "front", LogType.UINT16, "mm"),
    LogVariable("mRange", "rangeStatusFront", LogType.UINT8, "status"),
    LogVariable("controller", "yawRate", LogType.FLOAT, "deg/s"),
    LogVariable("ctrltarget", "yaw", LogType.FLOAT, "deg/s"),  # the pilot's yaw-rate command
    LogVariable("stateEstimateZ", "rateYaw", LogType.INT16, "mrad/s"),
    LogVariable("stateEstimate", "x", LogType.FLOAT, "m"),
    LogVariable("stateEstimate", "y", LogType.FLOAT, "m"),
    LogVariable("stateEstimate", "z", LogType.FLOAT, "m"),
    LogVariable("stateEstimate", "yaw", LogType.FLOAT, "deg"),
    LogVariable("pm", "vbat", LogType.FLOAT, "V"),
    LogVariable("stabilizer", "roll", LogType.FLOAT, "deg"),
    LogVariable("stabilizer", "pitch", LogType.FLOAT, "deg"),
    LogVariable("stabilizer", "yaw", LogType.FLOAT, "deg"),
    LogVariable("stabilizer", "thrust", LogType.FLOAT, "PWM"),
    LogVariable("supervisor", "info", LogType.UINT16, "bits"),  # bit 4 flying, 6 locked, 7 crashed
    LogVariable("ctrltarget", "vx", LogType.FLOAT, "m/s"),  # the setpoint flown (hover: body frame)
    LogVariable("ctrltarget", "vy", LogType.FLOAT, "m/s"),
    LogVariable("ctrltarget", "z", LogType.FLOAT, "m"),
    LogVariable("stateEstimate", "vx", LogType.FLOAT, "m/s"),  # world frame
    LogVariable("stateEstimate", "vy", LogType.FLOAT, "m/s"),
    LogVariable("stateEstimate", "vz", LogType.FLOAT, "m/s"),
)


@dataclass(frozen=True, slots=True)
class LogBlockSpec:
    """A LogConfig the collector starts: name (the MCAP topic suffix), period, variables."""

    name: str
    period_ms: int  # 10 ms = 100 Hz, the firmware's fastest
    variables: tuple[str, ...]  # full names from LOG_TOC

    def payload_bytes(self) -> int:
        sizes = {v.full_name: LOG_TYPE_SIZES[v.log_type] for v in LOG_TOC}
        return sum(sizes[name] for name in self.variables)


# The blocks the collector starts by default. Each fits the 26-byte limit; "range" carries the
# label inputs, "state" the pose, "attitude" the rest at a lower rate, "flight" the supervisor's
# state (armed, flying, crashed, locked) and the velocity setpoint against the estimate.
LOG_BLOCKS: Final[tuple[LogBlockSpec, ...]] = (
    LogBlockSpec(
        "range",
        10,
        (
            "range.front",
            "mRange.rangeStatusFront",
            "controller.yawRate",
            "ctrltarget.yaw",
            "stateEstimateZ.rateYaw",
        ),
    ),
    LogBlockSpec(
        "state",
        10,
        (
            "stateEstimate.x",
            "stateEstimate.y",
            "stateEstimate.z",
            "stateEstimate.yaw",
            "pm.vbat",
        ),
    ),
    LogBlockSpec(
        "attitude",
        50,
        ("stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw", "stabilizer.thrust"),
    ),
    LogBlockSpec(
        "flight",
        50,
        (
            "supervisor.info",
            "ctrltarget.vx",
            "ctrltarget.vy",
            "ctrltarget.z",
            "stateEstimate.vx",
            "stateEstimate.vy",
            "stateEstimate.vz",
        ),
    ),
)

# VL53L1x range status codes as the Multi-ranger driver reports them.
RANGE_STATUS_VALID: Final = 0
RANGE_STATUS_SIGMA_FAIL: Final = 1
RANGE_STATUS_SIGNAL_FAIL: Final = 2
RANGE_STATUS_OUT_OF_RANGE: Final = 4
RANGE_MAX_MM: Final = 4000
YAW_RATE_FULL_STICK_DPS: Final = 90.0  # full gamepad yaw deflection

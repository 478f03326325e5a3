"""Pure. MCAP topic, schema and metadata record names; one MCAP per acquisition, ``log_time`` = host
receive time (int ns since the Unix epoch), ``publish_time`` = device time (int ns since tick 0)."""

from __future__ import annotations

from typing import Final

# ------------------------------------------------------------------------------------ topics
CAMERA_IMAGE: Final = "/camera/image"  # foxglove.CompressedImage (protobuf), the JPEG as received
CAMERA_FRAME: Final = "/camera/frame"  # dronet.CameraFrame (jsonschema)
# On both camera topics the MCAP message ``sequence`` is the frame's seq, so an image pairs with
# its /camera/frame and /sync/match rows even when two frames share a log_time (one recv) or a
# damaged frame has no image.
STM32_PREFIX: Final = "/stm32/"  # + LogConfig name, dronet.LogBlock.<name> (jsonschema)
STM32_POSE: Final = "/stm32/pose"  # foxglove.FrameTransform (protobuf), world -> drone
SYNC_MATCH: Final = "/sync/match"  # dronet.SyncMatch (jsonschema)
COLLECTOR_LOG: Final = "/collector/log"  # foxglove.Log (protobuf)
PILOT_SETPOINT: Final = "/pilot/setpoint"  # dronet.PilotSetpoint (jsonschema), log_time = send

# ------------------------------------------------------------------------------- schema names
SCHEMA_COMPRESSED_IMAGE: Final = "foxglove.CompressedImage"
SCHEMA_FRAME_TRANSFORM: Final = "foxglove.FrameTransform"
SCHEMA_LOG: Final = "foxglove.Log"
SCHEMA_CAMERA_FRAME: Final = "dronet.CameraFrame"
SCHEMA_LOG_BLOCK_PREFIX: Final = "dronet.LogBlock."  # + LogConfig name
SCHEMA_SYNC_MATCH: Final = "dronet.SyncMatch"
SCHEMA_PILOT_SETPOINT: Final = "dronet.PilotSetpoint"

# ------------------------------------------------------------------------ frame ids (Foxglove)
FRAME_WORLD: Final = "world"
FRAME_DRONE: Final = "drone"
FRAME_CAMERA: Final = "camera"

# ------------------------------------------------------------------------ metadata records
META_ACQUISITION: Final = "acquisition"  # characteristics, see schemas.acquisition
META_COLLECTOR: Final = "collector"  # version, URIs, log config, camera protocol
META_SYNC: Final = "sync"  # tick period, drift, latency, epochs
META_EMULATOR: Final = "emulator"  # seed, scenario; only when emulated
META_PILOT: Final = "pilot"  # source, rate, mapping; only when the collector flies
META_OUTPUT: Final = "output"  # {"command": "resync" | "recover"}: the command that wrote the file


def log_block_topic(block_name: str) -> str:
    """Topic of one STM32 log block: ``log_block_topic("range") == "/stm32/range"``."""
    return STM32_PREFIX + block_name


def log_block_schema(block_name: str) -> str:
    """Schema name of one log block: ``"dronet.LogBlock.range"``."""
    return SCHEMA_LOG_BLOCK_PREFIX + block_name

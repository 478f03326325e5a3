"""Adapter. A built dataset's Arrow schema and layout: ``data/split=<s>/<acq>.parquet`` (split in
the directory name only), ``states/<acq>.arrow``, ``manifest.json``, ``README.md``, histogram."""

from __future__ import annotations

from typing import Final

import pyarrow as pa
import pyarrow.compute as pc

from labeling.hub import with_features

SCHEMA_VERSION: Final = 2  # 2: image a {bytes, path} struct, collision int64 (HF Image, ClassLabel)
DATA_DIR: Final = "data"
STATES_DIR: Final = "states"
STATES_SUFFIX: Final = ".arrow"
MANIFEST_FILE: Final = "manifest.json"
DATA_CARD_FILE: Final = "README.md"  # the data card, a Hugging Face dataset card
HISTOGRAM_FILE: Final = "yaw_rate_histogram.png"
PARTITION_KEY: Final = "split"

# Hugging Face's Image storage: the type (nullable fields) `datasets` stores an Image feature in,
# so the features in the schema metadata apply (it checks each field equals the feature's).
IMAGE_TYPE: Final = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])
IMAGE_BYTES_COLUMN: Final = "image.bytes"  # the JPEGs' Parquet column path

# Each file's schema also records its Hugging Face features (labeling.hub): Image, ClassLabel.
FRAME_SCHEMA: Final = with_features(
    pa.schema(
        [
            pa.field("acquisition_id", pa.string(), nullable=False),  # the MCAP file stem
            pa.field("frame_seq", pa.int64(), nullable=False),  # the source frame's seq
            pa.field("copy_index", pa.int16(), nullable=False),  # 0 original, 1.. augmented copies
            pa.field("tick", pa.int64(), nullable=False),  # GPIO tick of the frame trailer
            pa.field("epoch", pa.int64(), nullable=False),
            pa.field("t_exposure_ns", pa.int64(), nullable=False),  # device clock
            pa.field("host_receive_ns", pa.int64(), nullable=False),  # ns since the Unix epoch
            pa.field("image", IMAGE_TYPE),  # {bytes: the JPEG, grayscale; path: null}
            pa.field("width", pa.int16(), nullable=False),
            pa.field("height", pa.int16(), nullable=False),
            pa.field("yaw_rate", pa.float64(), nullable=False),  # label, [-1, 1], left positive
            pa.field("collision", pa.int64()),  # label, 0 free / 1 collision (never null)
            pa.field("range_mm", pa.int32()),  # front ToF at exposure
            pa.field("range_status", pa.int16()),  # VL53L1x status, 0 = valid
            pa.field("range_valid", pa.bool_(), nullable=False),
            pa.field("yaw_rate_dps", pa.float64(), nullable=False),  # the label's source, deg/s
            pa.field("collision_overridden", pa.bool_(), nullable=False),  # set in the browser
            pa.field("residual_ns", pa.int64()),  # sync: t_state - t_exposure
            pa.field("x_m", pa.float64()),
            pa.field("y_m", pa.float64()),
            pa.field("z_m", pa.float64()),
            pa.field("yaw_deg", pa.float64()),
            pa.field("augmentation", pa.string()),  # null for an original; JSON of the params
            pa.field("source_frame_seq", pa.int64()),  # the original's seq for an augmented row
            pa.field("scenario", pa.string(), nullable=False),
            pa.field("path", pa.string(), nullable=False),
            pa.field("obstacles", pa.string(), nullable=False),
            pa.field("behaviour", pa.string(), nullable=False),
            pa.field("light", pa.string(), nullable=False),
            pa.field("height_m", pa.float64(), nullable=False),
            pa.field("place_id", pa.string(), nullable=False),
            pa.field("date", pa.string(), nullable=False),
        ],
        metadata={"dronet_collect.schema_version": str(SCHEMA_VERSION)},
    )
)

# With `[output] pixels = true` (`build --pixels`): the network input decoded, side x side uint8
# row-major (side = augment.crop_size_px, in the schema metadata): originals centre-cropped,
# augmented copies as they are. Stored without compression or dictionary: read zero-copy.
# the acquisition characteristics every row carries (schemas.acquisition), in schema order
CHARACTERISTIC_COLUMNS: Final = (
    "scenario",
    "path",
    "obstacles",
    "behaviour",
    "light",
    "height_m",
    "place_id",
    "date",
)
PIXELS_COLUMN: Final = "pixels"
PIXELS_SIDE_KEY: Final = "dronet_collect.pixels_side_px"


def frame_schema(pixels_side_px: int | None = None) -> pa.Schema:
    """FRAME_SCHEMA, plus the ``pixels`` column when ``pixels_side_px`` is given."""
    if pixels_side_px is None:
        return FRAME_SCHEMA
    field = pa.field(PIXELS_COLUMN, pa.binary(), nullable=False)
    metadata = {**(FRAME_SCHEMA.metadata or {}), PIXELS_SIDE_KEY.encode(): str(pixels_side_px)}
    return with_features(FRAME_SCHEMA.append(field).with_metadata(metadata))


def jpeg_column(column: pa.Array | pa.ChunkedArray) -> pa.Array:
    """The JPEG bytes of an ``image`` column: the struct's ``bytes`` (schema 2) or the binary
    column itself (schema 1, datasets built before the Hugging Face layout)."""
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if pa.types.is_struct(array.type):
        return pc.struct_field(array, "bytes")
    return array


# Columns of states/<acquisition_id>.arrow besides the logged variables ("range.front", ...).
STATE_KEY_COLUMNS: Final = ("tick", "epoch", "host_receive_ns")

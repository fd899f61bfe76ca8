"""The Parquet dataset's row schema (DESIGN.md, "Dataset"): one row per augmented image.

Writers build tables against :data:`SAMPLE_SCHEMA`; readers call :func:`check_columns`
so a file from another version fails with the names of what is missing.
"""

from __future__ import annotations

import pyarrow as pa

SCHEMA_VERSION = "1.0"

IMAGE_TYPE = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])

SAMPLE_SCHEMA = pa.schema(
    [
        pa.field("sample_id", pa.string(), nullable=False),
        pa.field("source_image_id", pa.string(), nullable=False),
        pa.field("session_id", pa.string(), nullable=False),
        pa.field("object_id", pa.string(), nullable=False),
        pa.field("orientation", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("copy_index", pa.int32(), nullable=False),
        pa.field("image", IMAGE_TYPE, nullable=False),
        pa.field("width", pa.int32(), nullable=False),
        pa.field("height", pa.int32(), nullable=False),
        pa.field("bbox_x_min", pa.int32(), nullable=False),
        pa.field("bbox_y_min", pa.int32(), nullable=False),
        pa.field("bbox_x_max", pa.int32(), nullable=False),
        pa.field("bbox_y_max", pa.int32(), nullable=False),
        pa.field("rankings", pa.list_(pa.list_(pa.int8())), nullable=False),
        pa.field("labeller_ids", pa.list_(pa.string()), nullable=False),
        pa.field("aug_seed", pa.int64(), nullable=False),
        pa.field("aug_params", pa.string(), nullable=False),  # JSON of the parameters used
    ],
    metadata={b"graspkit.schema_version": SCHEMA_VERSION.encode()},
)

REQUIRED_COLUMNS = tuple(SAMPLE_SCHEMA.names)
#: a sample's object box in its image (pixels, pascal_voc, max exclusive), in that order
BOX_COLUMNS = ("bbox_x_min", "bbox_y_min", "bbox_x_max", "bbox_y_max")


def check_columns(names, where: str = "the dataset", required=REQUIRED_COLUMNS) -> None:
    missing = [c for c in required if c not in set(names)]
    if missing:
        raise ValueError(
            f"{where} lacks column(s) {missing}; it was not written by `graspkit dataset build` "
            f"(schema {SCHEMA_VERSION}) or is from an incompatible version"
        )

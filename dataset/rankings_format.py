"""The rankings export: the one definition of the file the labelling app writes
(``graspkit label export``) and the dataset build reads (:mod:`dataset.labels`).

One row per live ranking: ``image_id`` (the eye image), ``capture_id``, ``hand_image_id``,
``labeller_id``, ``ranking`` (grasp indices, best first), ``initial_order`` (top card first),
``started_at``/``submitted_at`` (UTC), ``time_spent_s``, ``client_time_s``, ``server_time_s``,
``is_repeat``, ``unsure``, and ``ranking_grasps`` (grasp ids joined by ``>``, for people
reading a CSV). The Parquet schema metadata holds the taxonomy under :data:`TAXONOMY_KEY`;
a CSV carries it in a ``<name>.taxonomy.json`` beside it.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

TAXONOMY_KEY = b"graspkit.taxonomy"
KIND_KEY = b"graspkit.kind"
KIND = b"rankings"
# keys a rankings file may declare its taxonomy under (the bare one from early exports)
TAXONOMY_METADATA_KEYS = (TAXONOMY_KEY, b"taxonomy")

RANKINGS_SCHEMA = pa.schema(
    [
        ("image_id", pa.string()),
        ("capture_id", pa.string()),
        ("hand_image_id", pa.string()),
        ("labeller_id", pa.string()),
        ("ranking", pa.list_(pa.int8())),
        ("initial_order", pa.list_(pa.int8())),
        ("started_at", pa.timestamp("us", tz="UTC")),
        ("submitted_at", pa.timestamp("us", tz="UTC")),
        ("time_spent_s", pa.float64()),
        ("client_time_s", pa.float64()),
        ("server_time_s", pa.float64()),
        ("is_repeat", pa.bool_()),
        ("unsure", pa.bool_()),
        ("ranking_grasps", pa.string()),
    ]
)

# what a reader needs: the ranking, who gave it, and which capture (either id names it)
REQUIRED_COLUMNS = ("labeller_id", "ranking")
CAPTURE_COLUMNS = ("capture_id", "image_id")


def taxonomy_sidecar(path: str | Path) -> Path:
    """The taxonomy file beside a CSV export (``rankings.csv`` -> ``rankings.taxonomy.json``)."""
    return Path(path).with_suffix(".taxonomy.json")

"""Export every live (not undone) ranking, one row per ranking, to Parquet or CSV.

Columns (see docs/labelling.md): image_id, capture_id, hand_image_id, labeller_id,
ranking (list<int8>, best first), initial_order (list<int8>, top card first),
started_at, submitted_at (UTC timestamps), time_spent_s (the page's measure where it sent
one, else submitted_at - started_at), client_time_s, server_time_s, is_repeat, unsure, plus
ranking_grasps (grasp ids, best first, joined by '>') for people reading the CSV.
The schema is :data:`dataset.rankings_format.RANKINGS_SCHEMA`. The Parquet file's schema
metadata holds the taxonomy under ``graspkit.taxonomy``; a CSV gets ``<name>.taxonomy.json``
beside it. In CSV,
text that a spreadsheet would run as a formula is neutralised (:func:`neutralise_cell`).
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from dataset.atomic_files import atomic_open, write_atomic
from dataset.rankings_format import KIND, KIND_KEY, RANKINGS_SCHEMA, TAXONOMY_KEY, taxonomy_sidecar

from . import store
from .db import connect


def rankings_table(db_path: str | Path) -> pa.Table:
    conn = connect(db_path)
    try:
        tax = store.get_taxonomy(conn)
        rows = store.ranking_rows(conn)
    finally:
        conn.close()
    cols = {name: [r.get(name) for r in rows] for name in RANKINGS_SCHEMA.names if name != "ranking_grasps"}
    cols["ranking_grasps"] = [">".join(tax.ids[g] for g in r["ranking"]) for r in rows]
    table = pa.table(cols, schema=RANKINGS_SCHEMA)
    meta = {TAXONOMY_KEY: json.dumps(tax.to_dict()).encode(), KIND_KEY: KIND}
    return table.replace_schema_metadata(meta)


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def neutralise_cell(value: str | None) -> str | None:
    """A CSV cell a spreadsheet would run as a formula (``=HYPERLINK(...)``, ``+``, ``-``, ``@``,
    or a leading tab / carriage return) gets a leading apostrophe, OWASP's advice: Excel,
    LibreOffice and Sheets then show it as text. Parquet keeps values exactly."""
    if value and value.startswith(FORMULA_START):
        return "'" + value
    return value


def export_rankings(db_path: str | Path, out_path: str | Path) -> int:
    """Write the rankings to ``out_path`` (``.parquet`` or ``.csv``); returns the row count."""
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise ValueError(f"{out_path}: the export must end in .parquet or .csv")
    table = rankings_table(db_path)
    if suffix == ".parquet":
        with atomic_open(out_path, "wb") as f:
            pq.write_table(table, f)
        return table.num_rows
    flat = table.drop_columns(["ranking", "initial_order"])
    flat = flat.add_column(4, "ranking", pa.array([json.dumps(r) for r in table["ranking"].to_pylist()]))
    flat = flat.add_column(
        5, "initial_order", pa.array([json.dumps(r) for r in table["initial_order"].to_pylist()])
    )
    for i, field in enumerate(flat.schema):
        if pa.types.is_string(field.type):
            safe = pa.array([neutralise_cell(v) for v in flat.column(i).to_pylist()], pa.string())
            flat = flat.set_column(i, field.name, safe)
    # a CSV has no schema metadata: its taxonomy goes beside it, where dataset.labels looks
    write_atomic(taxonomy_sidecar(out_path), table.schema.metadata[TAXONOMY_KEY])
    with atomic_open(out_path, "wb") as f:
        pacsv.write_csv(flat, f)
    return table.num_rows

"""Writing Parquet shards: names, writer settings and atomic replacement.

A shard is written to a temporary file next to its final name and moved into place with
``os.replace`` (:mod:`dataset.atomic_files`), so a reader (or a resumed build) sees either
the whole shard or nothing.
JPEG bytes do not compress, so the image column is stored uncompressed and the small
columns with zstd: as fast as pyarrow's defaults, and smaller.
"""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .atomic_files import atomic_open
from .schema import SAMPLE_SCHEMA

SHARD_RE = re.compile(r"^(?P<split>[A-Za-z0-9_]+)-(?P<index>\d{5})-of-(?P<count>\d{5})\.parquet$")
ROW_GROUP_ROWS = 100  # a row group of ~2 MB of 224x224 JPEGs: cheap to stream, cheap to skip


def shard_name(split: str, index: int, count: int) -> str:
    return f"{split}-{index:05d}-of-{count:05d}.parquet"


def parse_shard_name(name: str) -> tuple[str, int, int] | None:
    m = SHARD_RE.match(name)
    if not m:
        return None
    return m["split"], int(m["index"]), int(m["count"])


def writer_options(schema: pa.Schema = SAMPLE_SCHEMA) -> dict:
    """Keyword arguments for :func:`pyarrow.parquet.write_table` used for every shard."""
    compression = {name: ("none" if name == "image" else "zstd") for name in schema.names}
    return {
        "compression": compression,
        "use_dictionary": ["session_id", "object_id", "orientation", "split", "source_image_id"],
        "row_group_size": ROW_GROUP_ROWS,
        "write_statistics": ["split", "object_id", "session_id", "copy_index"],
    }


def write_table_atomic(table: pa.Table, path: str | Path, *, fsync: bool = True) -> int:
    """Write ``table`` to ``path`` via a temp file + ``os.replace``; returns the file size."""
    with atomic_open(path, "wb", fsync=fsync) as f:
        pq.write_table(table, f, **writer_options(table.schema))
    return Path(path).stat().st_size


class AtomicShardWriter:
    """Stream rows into one shard, a row group at a time, and publish it atomically.

    Memory is bounded by one row group (:data:`ROW_GROUP_ROWS` rows), not by the shard;
    the file appears under its final name only when :meth:`commit` succeeds, and a failure
    (or a kill) leaves only a temporary file that the next build removes. The row groups
    match those of :func:`write_table_atomic` on the same rows, so both engines write the
    same files.
    """

    def __init__(self, path: str | Path, schema: pa.Schema = SAMPLE_SCHEMA, *, fsync: bool = True):
        self.path = Path(path)
        self.schema = schema
        self._publish = atomic_open(self.path, "wb", fsync=fsync)  # entered here, left at commit/abort
        self._file = self._publish.__enter__()
        opts = writer_options(schema)
        self._group = opts.pop("row_group_size")
        self._writer = pq.ParquetWriter(self._file, schema, **opts)
        self._pending: list[dict] = []
        self.rows = 0

    def write_rows(self, rows: list[dict]) -> None:
        self._pending.extend(rows)
        while len(self._pending) >= self._group:
            chunk, self._pending = self._pending[: self._group], self._pending[self._group :]
            self._write(chunk)

    def _write(self, rows: list[dict]) -> None:
        table = pa.Table.from_pylist(rows, schema=self.schema)
        self._writer.write_table(table, row_group_size=self._group)
        self.rows += table.num_rows

    def write_table(self, table: pa.Table) -> None:
        self._writer.write_table(table, row_group_size=self._group)
        self.rows += table.num_rows

    def commit(self) -> int:
        """Finish the file and move it into place; returns its size in bytes."""
        if self._pending:
            self._write(self._pending)
            self._pending = []
        self._writer.close()
        self._publish.__exit__(None, None, None)
        return self.path.stat().st_size

    def abort(self) -> None:
        try:
            self._writer.close()
        except Exception:
            pass
        err = RuntimeError(f"shard {self.path.name} aborted")
        self._publish.__exit__(RuntimeError, err, None)  # removes the temporary file

    def __enter__(self) -> AtomicShardWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()


def remove_stale_temps(folder: str | Path) -> int:
    """Delete temp files a killed build left behind; returns how many."""
    n = 0
    folder = Path(folder)
    if folder.is_dir():
        for p in folder.glob(".*.tmp"):
            p.unlink(missing_ok=True)
            n += 1
    return n


def hf_features_yaml(schema: pa.Schema = SAMPLE_SCHEMA) -> list[dict]:
    """The ``dataset_info.features`` list of a Hugging Face dataset card for ``schema``.

    Declares ``image`` as an Image feature so ``datasets.load_dataset(folder)`` decodes it.
    """

    def conv(t: pa.DataType):
        if pa.types.is_list(t) or pa.types.is_large_list(t):
            inner = conv(t.value_type)
            return {"list": inner["dtype"] if set(inner) == {"dtype"} else inner}
        if pa.types.is_string(t):
            return {"dtype": "string"}
        if pa.types.is_binary(t):
            return {"dtype": "binary"}
        return {"dtype": str(t)}

    out = []
    for f in schema:
        if f.name == "image":
            out.append({"name": "image", "dtype": "image"})
        else:
            out.append({"name": f.name, **conv(f.type)})
    return out

"""Opening a built dataset folder: its ``meta/info.json``, taxonomy, shard files per split,
and a fingerprint of it. The one reader of the folder layout (DESIGN.md "Dataset"):
inspect, export, validate, the trials signals and the trainer all open a folder here, so a
folder that is not a finished build fails with the same message everywhere.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .shards import parse_shard_name
from .splits import SPLITS
from .taxonomy import Taxonomy


def open_info(root: str | Path) -> dict:
    """``meta/info.json`` of a dataset folder, with its taxonomy checked."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root} is not a dataset folder; build one with `graspkit dataset build`")
    p = root / "meta" / "info.json"
    if not p.is_file():
        raise FileNotFoundError(
            f"{p} is missing: {root} is not a finished `graspkit dataset build` output "
            "(rerun the build to finish it)"
        )
    try:
        info = json.loads(p.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise ValueError(f"{p} is not valid JSON ({exc}); rerun `graspkit dataset build` to rewrite it") from exc
    if "taxonomy" not in info:
        raise ValueError(f"{p} has no 'taxonomy'; the grasp indices in the rankings cannot be named")
    Taxonomy.from_dict(info["taxonomy"])  # raises a clear error on a malformed taxonomy
    return info


def taxonomy_of(info: dict) -> Taxonomy:
    return Taxonomy.from_dict(info["taxonomy"])


def shard_files(root: str | Path, split: str | None = None) -> dict[str, list[Path]]:
    """``{split: [shard paths in order]}`` for the shards under ``root/data`` (splits in the
    order train, val, test, then any others); with ``split``, only that one, or an error
    naming the splits there are."""
    folder = Path(root) / "data"
    if split is not None and not folder.is_dir():
        raise FileNotFoundError(f"{folder} not found: the dataset has no data/ folder of shards")
    out: dict[str, list[Path]] = {}
    for p in sorted(folder.glob("*.parquet")):
        parsed = parse_shard_name(p.name)
        if parsed is not None:
            out.setdefault(parsed[0], []).append(p)
    order = {s: i for i, s in enumerate(SPLITS)}
    out = dict(sorted(out.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])))
    if split is not None:
        if split not in out:
            raise ValueError(
                f"split {split!r} has no shards in {folder} (expected {split}-00000-of-0000N.parquet); "
                f"splits present: {sorted(out) or 'none'}"
            )
        return {split: out[split]}
    return out


def list_shards(root: str | Path, split: str) -> list[Path]:
    """One split's shard files in order; raises if the split has none."""
    return shard_files(root, split)[split]


def dataset_fingerprint(root: str | Path) -> str:
    """A short hash of info.json and every shard's name, size and row count.

    Stored in checkpoints so a resumed run or an evaluation can tell it is looking at
    the dataset the model was trained on, without hashing gigabytes of images.
    """
    import pyarrow.parquet as pq

    root = Path(root)
    h = hashlib.sha256()
    h.update((root / "meta" / "info.json").read_bytes())
    for p in sorted((root / "data").glob("*.parquet")):
        meta = pq.read_metadata(p)
        h.update(f"{p.name}:{p.stat().st_size}:{meta.num_rows}\n".encode())
    return h.hexdigest()[:16]

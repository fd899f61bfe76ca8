"""Opening a built dataset folder: its info.json, taxonomy and shard files per split.

Shared by inspect, export and validate so each reads the folder the same way.
"""

from __future__ import annotations

import json
from pathlib import Path

from .shards import parse_shard_name
from .splits import SPLITS
from .taxonomy import Taxonomy


def open_info(root: str | Path) -> dict:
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
        return json.loads(p.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise ValueError(f"{p} is not valid JSON ({exc}); rerun `graspkit dataset build` to rewrite it") from exc


def taxonomy_of(info: dict) -> Taxonomy:
    return Taxonomy.from_dict(info["taxonomy"])


def shard_files(root: str | Path, split: str | None = None) -> dict[str, list[Path]]:
    """``{split: [shard paths in order]}`` for the shards under ``root/data``."""
    out: dict[str, list[Path]] = {}
    for p in sorted((Path(root) / "data").glob("*.parquet")):
        parsed = parse_shard_name(p.name)
        if parsed is None:
            continue
        s = parsed[0]
        if split is None or s == split:
            out.setdefault(s, []).append(p)
    if split is not None and split not in out:
        have = sorted(shard_files(root))
        raise ValueError(f"{root} has no split {split!r}; it has {have}")
    order = {s: i for i, s in enumerate(SPLITS)}
    return dict(sorted(out.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])))

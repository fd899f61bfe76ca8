"""Read the labellers' rankings exported by ``graspkit label export`` for the dataset build.

The export has one row per (eye image, labeller): ``image_id`` (the eye image), ``capture_id``,
``labeller_id`` and ``ranking`` (grasp indices, best first, ``list<int8>``; JSON text in CSV).
Rows with ``is_repeat`` true (the app's test-retest repeats) are not labels and are dropped. The build joins on
``capture_id`` because the labellers saw the eye view while the training image is the hand
view of the same capture. A rankings file may declare its taxonomy (Parquet schema metadata
``graspkit.taxonomy``, JSON); it must then match the study's, or indices would name other grasps.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from .ids import split_image_id
from .ranking import validate_ranking
from .rankings_format import CAPTURE_COLUMNS, TAXONOMY_METADATA_KEYS, taxonomy_sidecar
from .taxonomy import Taxonomy


@dataclass
class RankingLabels:
    """Every valid ranking, grouped by capture id, labellers in a stable (sorted) order."""

    by_capture: dict[str, list[tuple[str, tuple[int, ...]]]]
    taxonomy: Taxonomy
    path: str
    sha256: str
    n_rows: int
    problems: list[dict] = field(default_factory=list)  # rows left out, with reasons
    repeats_ignored: int = 0  # the labelling app's consistency repeats (``is_repeat``)

    @property
    def n_rankings(self) -> int:
        return sum(len(v) for v in self.by_capture.values())

    @property
    def labellers(self) -> list[str]:
        return sorted({lab for v in self.by_capture.values() for lab, _ in v})


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _declared_taxonomy(path: Path) -> Taxonomy | None:
    if path.suffix.lower() != ".parquet":
        side = taxonomy_sidecar(path)
        return Taxonomy.load(side) if side.is_file() else None
    import pyarrow.parquet as pq

    md = pq.read_schema(path).metadata or {}
    for k in TAXONOMY_METADATA_KEYS:
        if k in md:
            d = json.loads(md[k])
            return Taxonomy.from_dict(d) if isinstance(d, dict) else Taxonomy.from_ids(d)
    return None


def _parse_ranking(value, taxonomy: Taxonomy) -> list[int]:
    """A ranking cell: a list of ints (Parquet) or, in CSV, JSON / ``2 0 1`` / ``a>b>c`` text."""
    if value is None:
        raise ValueError("empty ranking")
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            items = json.loads(text)
        else:
            for sep in (">", ",", ";", "|"):
                if sep in text:
                    items = [t.strip() for t in text.split(sep)]
                    break
            else:
                items = text.split()
    else:
        items = list(value)
    out = []
    for it in items:
        if isinstance(it, str) and not it.lstrip("-").isdigit():
            out.append(taxonomy.index(it))  # grasp id or display name
        else:
            out.append(int(it))
    return out


def load_rankings(
    path: str | Path,
    taxonomy: Taxonomy | None = None,
    *,
    allow_partial: bool = False,
) -> RankingLabels:
    """Load and check a rankings export; invalid rows are listed in ``problems``, not raised.

    Raises ``FileNotFoundError`` when the file is missing and ``ValueError`` when its columns or
    declared taxonomy do not fit (the whole file would be wrong, not one row).
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"rankings file {path} does not exist; write it with "
            f"`graspkit label export --out {path.name}` on the labelling server"
        )
    declared = _declared_taxonomy(path)
    if declared is not None and taxonomy is not None:
        taxonomy.check_same(declared, where=f"rankings file {path}")
    taxonomy = taxonomy or declared or Taxonomy.default()

    if path.suffix.lower() == ".parquet":
        df = pd.read_parquet(path)
    elif path.suffix.lower() in (".csv", ".tsv"):
        df = pd.read_csv(path, sep="\t" if path.suffix.lower() == ".tsv" else ",", dtype=str)
    else:
        raise ValueError(f"{path}: rankings must be a .parquet or .csv file from `graspkit label export`")
    cols = set(df.columns)
    if "ranking" not in cols or "labeller_id" not in cols or not (set(CAPTURE_COLUMNS) & cols):
        raise ValueError(
            f"{path}: a rankings file needs columns capture_id (or image_id), labeller_id and ranking; "
            f"it has {sorted(cols)}. Export it with `graspkit label export`."
        )

    problems: list[dict] = []
    n_repeats = 0
    if "is_repeat" in cols:
        # the labelling app shows some images again to measure test-retest consistency;
        # the first ranking is the label, the repeat is a check and would count twice
        rep = df["is_repeat"].astype(str).str.lower().isin(["true", "1", "yes"])
        n_repeats = int(rep.sum())
        df = df[~rep]
    latest: dict[tuple[str, str], tuple[int, tuple[int, ...]]] = {}
    n_bad_index = 0
    records = df.to_dict("records")
    for i, row in enumerate(records):
        where = f"{path.name} row {i}"
        try:
            cid = row.get("capture_id")
            if not isinstance(cid, str) or not cid:
                cid, _view = split_image_id(str(row["image_id"]))
            lab = str(row["labeller_id"])
            r = _parse_ranking(row["ranking"], taxonomy)
            validate_ranking(r, taxonomy.n, allow_partial=allow_partial)
        except (ValueError, TypeError, KeyError) as exc:
            msg = str(exc)
            if any(t in msg for t in ("out of range", "unknown grasp", "but the taxonomy has")):
                n_bad_index += 1
            problems.append({"item": where, "reason": f"invalid ranking: {msg}"})
            continue
        if (cid, lab) in latest:
            problems.append(
                {"item": where, "reason": f"labeller {lab} ranked {cid} more than once; the last row is kept"}
            )
        latest[(cid, lab)] = (i, tuple(int(x) for x in r))

    if records and n_bad_index == len(records):
        raise ValueError(
            f"{path}: no ranking fits the taxonomy {list(taxonomy.ids)} ({taxonomy.n} grasps); "
            f"the labels were made with another grasp list. Pass the study's taxonomy with --taxonomy."
        )
    by_capture: dict[str, list[tuple[str, tuple[int, ...]]]] = {}
    for (cid, lab), (_i, r) in sorted(latest.items()):
        by_capture.setdefault(cid, []).append((lab, r))
    return RankingLabels(
        by_capture, taxonomy, str(path), _file_sha256(path), len(records) + n_repeats, problems, n_repeats
    )

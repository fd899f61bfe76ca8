"""``graspkit dataset inspect``: what is in a dataset folder, and a picture of it.

Statistics read only the small columns (never the JPEG bytes), one row per source photo
for the label statistics (its copies share the same rankings): counts per split and
object, how often each grasp is labellers' first choice, and labeller agreement as
Kendall's W per photo. ``--preview`` draws a contact sheet of augmented images with their
bounding boxes and the labellers' top grasps.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from .agreement import kendalls_w
from .folder import open_info, shard_files, taxonomy_of
from .ranking import PAD

STAT_COLUMNS = ["split", "object_id", "source_image_id", "rankings", "labeller_ids"]


@dataclass
class DatasetStats:
    taxonomy_ids: list[str]
    rows: dict[str, int] = field(default_factory=dict)  # split -> rows
    photos: dict[str, int] = field(default_factory=dict)  # split -> source photos
    objects: dict[str, dict[str, int]] = field(default_factory=dict)  # split -> object -> rows
    first_choice: dict[str, list[int]] = field(default_factory=dict)  # split -> count per grasp
    kendall_w: dict[str, float] = field(default_factory=dict)  # split -> mean W over photos
    labellers: dict[str, int] = field(default_factory=dict)  # split -> distinct labellers
    rankings: dict[str, int] = field(default_factory=dict)  # split -> photo/ranking pairs

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def dataset_stats(root: str | Path) -> DatasetStats:
    info = open_info(root)
    tax = taxonomy_of(info)
    st = DatasetStats(list(tax.ids))
    for split, paths in shard_files(root).items():
        objects: dict[str, int] = {}
        seen: set[str] = set()
        first = np.zeros(tax.n, dtype=np.int64)
        ws: list[float] = []
        labellers: set[str] = set()
        rows = pairs = 0
        for p in paths:
            for batch in pq.ParquetFile(p).iter_batches(batch_size=1024, columns=STAT_COLUMNS):
                d = batch.to_pydict()
                rows += batch.num_rows
                for obj, sid, rk, labs in zip(
                    d["object_id"], d["source_image_id"], d["rankings"], d["labeller_ids"], strict=True
                ):
                    objects[obj] = objects.get(obj, 0) + 1
                    if sid in seen:
                        continue
                    seen.add(sid)
                    labellers.update(labs)
                    pairs += len(rk)
                    for r in rk:
                        if r and r[0] != PAD and 0 <= r[0] < tax.n:
                            first[r[0]] += 1
                    full = [r for r in rk if len(r) == tax.n and PAD not in r]
                    if len(full) >= 2:
                        w = kendalls_w(full)
                        if not math.isnan(w):
                            ws.append(w)
        st.rows[split] = rows
        st.photos[split] = len(seen)
        st.objects[split] = dict(sorted(objects.items()))
        st.first_choice[split] = first.tolist()
        st.kendall_w[split] = float(np.mean(ws)) if ws else math.nan
        st.labellers[split] = len(labellers)
        st.rankings[split] = pairs
    return st


def format_stats(st: DatasetStats, info: dict | None = None) -> str:
    out = []
    splits = list(st.rows)
    out.append(f"{'split':<12}{'rows':>8}{'photos':>8}{'objects':>9}{'rankings':>10}{'labellers':>10}{'W':>7}")
    for s in splits:
        w = st.kendall_w[s]
        out.append(
            f"{s:<12}{st.rows[s]:>8}{st.photos[s]:>8}{len(st.objects[s]):>9}{st.rankings[s]:>10}"
            f"{st.labellers[s]:>10}{'' if math.isnan(w) else f'{w:.3f}':>7}"
        )
    out.append("")
    out.append("first choice (share of labellers' rankings per split):")
    width = max(len(g) for g in st.taxonomy_ids) + 2
    out.append(" " * width + "".join(f"{s:>12}" for s in splits))
    for gi, g in enumerate(st.taxonomy_ids):
        cells = []
        for s in splits:
            tot = sum(st.first_choice[s]) or 1
            c = st.first_choice[s][gi]
            cells.append(f"{c:>5} {100 * c / tot:>4.0f}%")
        out.append(f"{g:<{width}}" + "".join(f"{x:>12}" for x in cells))
    out.append("")
    out.append("rows per object:")
    for s in splits:
        objs = ", ".join(f"{o} {k}" for o, k in st.objects[s].items())
        out.append(f"  {s}: {objs}")
    if info:
        sk = info.get("skipped_counts") or {}
        if sk:
            out.append("")
            out.append("left out at build: " + ", ".join(f"{k} {v}" for k, v in sk.items()))
    out.append("")
    out.append("W = Kendall's coefficient of concordance of the labellers per photo (1 = full agreement), mean")
    return "\n".join(out)


def _top_text(rankings, tax, k: int = 2) -> list[str]:
    """The k grasps most often ranked first, with the share of labellers."""
    firsts = [r[0] for r in rankings if r and r[0] != PAD]
    if not firsts:
        return ["(no ranking)"]
    counts = np.bincount(firsts, minlength=tax.n)
    order = np.argsort(-counts, kind="stable")[:k]
    return [f"{tax.names[g]} {100 * counts[g] / len(firsts):.0f}%" for g in order if counts[g] > 0]


def render_preview(
    root: str | Path,
    out_png: str | Path,
    *,
    split: str | None = None,
    n: int = 24,
    cols: int = 6,
    tile: int = 224,
    per_photo: int = 2,
) -> Path:
    """A contact sheet of ``n`` images (of one split or all) with boxes and top grasps.

    At most ``per_photo`` augmented copies of each source photo are shown, so the sheet
    shows many objects rather than ten copies of the first one."""
    import cv2

    info = open_info(root)
    tax = taxonomy_of(info)
    cells = []
    cols_needed = ["sample_id", "source_image_id", "split", "object_id", "image", "bbox_x_min",
                   "bbox_y_min", "bbox_x_max", "bbox_y_max", "rankings"]
    shown: Counter = Counter()
    for s, paths in shard_files(root, split).items():
        per_split = max(1, n // max(1, len(shard_files(root, split)))) if split is None else n
        taken = 0
        for p in paths:
            for batch in pq.ParquetFile(p).iter_batches(batch_size=64, columns=cols_needed):
                d = batch.to_pydict()
                for i in range(batch.num_rows):
                    if taken >= per_split:
                        break
                    if shown[d["source_image_id"][i]] >= per_photo:
                        continue
                    shown[d["source_image_id"][i]] += 1
                    data = np.frombuffer(d["image"][i]["bytes"], np.uint8)
                    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
                    if img is None:
                        img = np.zeros((tile, tile, 3), np.uint8)
                    sx, sy = tile / img.shape[1], tile / img.shape[0]
                    img = cv2.resize(img, (tile, tile), interpolation=cv2.INTER_AREA)
                    p0 = (int(d["bbox_x_min"][i] * sx), int(d["bbox_y_min"][i] * sy))
                    p1 = (int(d["bbox_x_max"][i] * sx) - 1, int(d["bbox_y_max"][i] * sy) - 1)
                    cv2.rectangle(img, p0, p1, (0, 255, 0), 1, cv2.LINE_AA)
                    cap = np.zeros((44, tile, 3), np.uint8)
                    cv2.putText(cap, f"{d['object_id'][i]} [{s}]", (4, 13), cv2.FONT_HERSHEY_SIMPLEX,
                                0.4, (255, 255, 255), 1, cv2.LINE_AA)
                    for j, t in enumerate(_top_text(d["rankings"][i], tax)):
                        cv2.putText(cap, t, (4, 27 + 13 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                                    (120, 220, 255), 1, cv2.LINE_AA)
                    cells.append(np.vstack([img, cap]))
                    taken += 1
                if taken >= per_split:
                    break
            if taken >= per_split:
                break
    if not cells:
        raise ValueError(f"{root} has no images to preview")
    cols = min(cols, len(cells))
    rows = math.ceil(len(cells) / cols)
    h, w = cells[0].shape[:2]
    sheet = np.full((rows * h, cols * w, 3), 40, np.uint8)
    for k, c in enumerate(cells):
        r, q = divmod(k, cols)
        sheet[r * h : (r + 1) * h, q * w : (q + 1) * w] = c
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out_png), sheet):
        raise ValueError(f"cannot write {out_png}; give a .png path in a writable folder")
    return out_png

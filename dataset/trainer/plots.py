"""PNG figures of a run: training curves, reliability diagram, sample predictions.

Matplotlib with the Agg backend (no display needed). Each function takes plain data and
a path, so the demo and notebooks can call them on anything; :func:`write_run_plots`
collects what a run folder holds after ``graspkit evaluate``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..object_crop import CropSpec, square_around
from ..schema import BOX_COLUMNS
from ..taxonomy import Taxonomy
from .run_files import read_metrics, read_run_json


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_training_curves(history: list[dict], path: str | Path, chance: dict | None = None) -> Path:
    """Train/val NLL per epoch, and validation AO / top-1 (with chance lines when given)."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ep = [h["epoch"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(ep, [h["train_nll"] for h in history], "o-", label="train NLL")
    if any("val_nll" in h for h in history):
        a.plot(ep, [h.get("val_nll", np.nan) for h in history], "s-", label="validation NLL")
    if chance and chance.get("nll") is not None:
        a.axhline(chance["nll"], color="grey", ls="--", label="chance (uniform)")
    a.set_xlabel("epoch")
    a.set_ylabel("NLL per ranking")
    a.legend()
    a.set_title("Plackett-Luce loss")
    if any("val_ao" in h for h in history):
        b.plot(ep, [100 * h.get("val_ao", np.nan) for h in history], "o-", label="val average overlap")
        b.plot(ep, [100 * h.get("val_top1", np.nan) for h in history], "s-", label="val top-1")
        if chance and chance.get("ao") is not None:
            b.axhline(100 * chance["ao"], color="grey", ls="--", label="AO chance")
        if chance and chance.get("top1") is not None:
            b.axhline(100 * chance["top1"], color="grey", ls=":", label="top-1 chance")
        b.set_ylim(0, 100)
        b.set_ylabel("%")
        b.legend()
    b.set_xlabel("epoch")
    b.set_title("validation accuracy")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_learning_curve(points: list[tuple[int, float]], history: list[dict], path: str | Path,
                        references: dict[str, float] | None = None, title: str = "what limits the model") -> Path:
    """Held-out AO against the number of training objects (``points``: (objects, AO)) and
    the validation AO per epoch of the full run (``history``), beside reference lines
    (``references``: name -> AO, e.g. the kind+orientation lookup, image-blind, chance).

    A curve still rising at the right edge says more objects would help; a flat one at
    the lookup says the photos give no more; an epoch curve still rising says train longer.
    """
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = ["--", "-.", ":", (0, (5, 1)), (0, (1, 1)), (0, (3, 1, 1, 1))]
    for ax in (a, b):
        for (name, ao), ls in zip((references or {}).items(), styles, strict=False):
            if ao is not None and np.isfinite(ao):
                ax.axhline(100 * ao, color="grey", ls=ls, lw=1.2, label=f"{name} {100 * ao:.1f}")
    if points:
        xs, ys = zip(*sorted(points), strict=True)
        a.plot(xs, [100 * y for y in ys], "o-", color="tab:blue", lw=2, label="model (held-out objects)")
        a.set_xticks(list(xs))
    a.set_xlabel("training objects")
    a.set_ylabel("average overlap %")
    a.set_title("held-out AO by training objects")
    a.legend(fontsize=8, loc="lower right")
    ep = [h["epoch"] for h in history if "val_ao" in h]
    if ep:
        b.plot(ep, [100 * h["val_ao"] for h in history if "val_ao" in h], "o-", color="tab:orange", lw=2,
               label="model, validation objects")
    b.set_xlabel("epoch")
    b.set_title("validation AO by epoch (all training objects)")
    b.legend(fontsize=8, loc="lower right")
    lo = min([100 * v for v in (references or {}).values() if v is not None] + [100 * y for _, y in points] + [55])
    for ax in (a, b):
        ax.set_ylim(max(0, lo - 5), 100)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_reliability(calibration: dict, path: str | Path, title: str = "reliability") -> Path:
    """Mean predicted P(first) against the labellers' first-choice frequency, per bin."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bins = [b for b in calibration["bins"] if b["count"]]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 1], [0, 1], color="grey", ls="--", label="perfectly calibrated")
    mids = [(b["lo"] + b["hi"]) / 2 for b in calibration["bins"]]
    width = calibration["bins"][0]["hi"] - calibration["bins"][0]["lo"]
    ax.bar(mids, [b["mean_observed"] if b["count"] else 0 for b in calibration["bins"]], width=width * 0.9,
           alpha=0.35, label="observed first-choice frequency")
    ax.plot([b["mean_predicted"] for b in bins], [b["mean_observed"] for b in bins], "o-",
            label="bin means")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("predicted P(grasp ranked first)")
    ax.set_ylabel("fraction of labellers ranking it first")
    ax.set_title(f"{title} (ECE {calibration['ece']:.3f})")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_samples(
    images: list[np.ndarray],
    predicted: np.ndarray,
    labellers: np.ndarray,
    taxonomy: Taxonomy,
    path: str | Path,
    titles: list[str] | None = None,
    caption: str | None = None,
) -> Path:
    """Each row: the photo, then P(first) per grasp, model beside labellers."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = len(images)
    fig, axes = plt.subplots(k, 2, figsize=(9, 2.4 * k), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 2]})
    y = np.arange(taxonomy.n)
    for i in range(k):
        a, b = axes[i]
        a.imshow(images[i])
        a.axis("off")
        if titles:
            a.set_title(titles[i], fontsize=8)
        b.barh(y - 0.2, predicted[i], height=0.4, label="model")
        b.barh(y + 0.2, labellers[i], height=0.4, label="labellers (first choice)")
        b.set_yticks(y, list(taxonomy.names), fontsize=8)
        b.invert_yaxis()
        b.set_xlim(0, 1)
        if i == 0:
            b.legend(fontsize=7, loc="lower right")
    axes[-1][1].set_xlabel("probability of being the best grasp")
    if caption:
        fig.suptitle(caption, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _images_by_id(data: Path, split: str, ids: list[str], crop=None) -> dict[str, np.ndarray]:
    """The samples' pictures; with a box ``crop`` (:class:`~dataset.object_crop.CropSpec`) the
    square the model saw is outlined on each, so the figure shows what it was shown."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from ..folder import list_shards
    from ..shard_reader import decode_image

    want = set(ids)
    out: dict[str, np.ndarray] = {}
    boxes = list(BOX_COLUMNS) if crop is not None and crop.active else []
    for shard in list_shards(data, split):
        t = pq.read_table(shard, columns=["sample_id", "image", *boxes])
        t = t.filter(pc.is_in(t.column("sample_id"), value_set=pa.array(sorted(want))))
        for r in t.to_pylist():
            img = decode_image(r["image"]["bytes"], what=f"sample {r['sample_id']}")
            if boxes:
                img = _outline_square(img, square_around([r[c] for c in boxes], crop.margin, crop.min_side))
            out[r["sample_id"]] = img
        if len(out) == len(want):
            break
    return out


def _outline_square(img: np.ndarray, square: tuple[int, int, int]) -> np.ndarray:
    import cv2

    x0, y0, side = square
    out = np.ascontiguousarray(img).copy()
    cv2.rectangle(out, (x0, y0), (x0 + side - 1, y0 + side - 1), (255, 220, 0), 1)
    return out


def write_run_plots(run_dir: str | Path, split: str = "test", n_samples: int = 6, seed: int = 0) -> list[Path]:
    """Curves from metrics.jsonl, and (after ``evaluate_run``) reliability and samples."""
    from .. import plackett_luce as pl

    run_dir = Path(run_dir)
    plots = run_dir / "plots"
    written = []
    run = read_run_json(run_dir)
    history = read_metrics(run_dir)
    if history:
        written.append(plot_training_curves(history, plots / "training_curves.png", run.get("chance")))
    ev = run_dir / "eval" / split
    if (ev / "metrics.json").is_file():
        metrics = json.loads((ev / "metrics.json").read_text())
        written.append(plot_reliability(metrics["calibration"], plots / f"reliability_{split}.png",
                                        title=f"reliability on {split}"))
        z = np.load(ev / "scores.npz")
        scores, rankings, mask, ids = z["scores"], z["rankings"], z["mask"], [str(s) for s in z["sample_ids"]]
        tax = Taxonomy.from_dict(run["taxonomy"])
        rng = np.random.default_rng(seed)
        pick = np.sort(rng.choice(len(ids), size=min(n_samples, len(ids)), replace=False))
        crop = CropSpec.from_config(run.get("config"))
        imgs = _images_by_id(Path(metrics["data"]), split, [ids[i] for i in pick], crop)
        pick = [i for i in pick if ids[i] in imgs]
        freq = np.zeros((len(pick), tax.n))
        for j, i in enumerate(pick):
            firsts = rankings[i][mask[i]][:, 0]
            freq[j] = np.bincount(firsts, minlength=tax.n) / len(firsts)
        written.append(plot_samples(
            [imgs[ids[i]] for i in pick], pl.top1_probabilities(scores[pick]), freq, tax,
            plots / f"samples_{split}.png",
            titles=[ids[i] for i in pick],
            caption="yellow: the square around the object's box, what the model sees" if crop.active else None))
    return written

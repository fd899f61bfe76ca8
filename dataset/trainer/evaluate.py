"""Evaluating a trained run on a dataset split.

:func:`evaluate_run` loads a run's checkpoint, scores a split of the dataset
(:func:`score_split`), computes :func:`.metrics.evaluate_scores`, writes
``RUN/eval/<split>/metrics.json`` and ``scores.npz`` (for plots) and returns the metrics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..taxonomy import Taxonomy
from .metrics import evaluate_scores


# ---------------------------------------------------------------------------------------
# I/O
# ---------------------------------------------------------------------------------------
def score_split(model, dataset, device="cpu", workers: int = 0, progress: bool = False, desc="eval"):
    """Run ``model`` over a :class:`~dataset.trainer.torch_data.ShardRankingDataset`.

    Returns (scores (N, n), rankings (N, R, n), mask (N, R), sample_ids, indices).
    """
    import torch
    from tqdm import tqdm

    from .torch_data import make_loader

    was_training = model.training
    model.eval()
    scores, ranks, masks, ids, idx = [], [], [], [], []
    loader = make_loader(dataset, workers=workers)
    with torch.no_grad():
        for batch in tqdm(loader, total=len(dataset), desc=desc, disable=not progress, leave=False):
            scores.append(model(batch["input"].to(device)).float().cpu().numpy())
            ranks.append(batch["rankings"].numpy())
            masks.append(batch["mask"].numpy())
            ids.extend(batch["sample_id"])
            idx.append(batch["index"].numpy())
    model.train(was_training)
    return (np.concatenate(scores), np.concatenate(ranks), np.concatenate(masks), ids,
            np.concatenate(idx))


#: the evaluation's JSON schema: the same top-level keys for image, signal and fusion runs
EVAL_SCHEMA = "graspkit.evaluation/2"


def evaluate_run(
    run_dir: str | Path,
    split: str = "test",
    data: str | Path | None = None,
    *,
    checkpoint: str = "best",
    device: str = "cpu",
    batch_size: int = 64,
    workers: int = 0,
    write: bool = True,
    progress: bool = True,
) -> dict:
    """Evaluate a run (image, EMG/IMU or fusion) on a split; returns the metrics.

    One schema for every kind of run (:data:`EVAL_SCHEMA`): the run's own predictor's
    metrics against the labellers' rankings at the top level (``ao``, ``nll``, ``kl``,
    ``calibration``, ...), ``grasp_performed`` (its top-1 / NLL / mean rank against the
    grasp each trial's subject performed; None where there is none, e.g. per augmented
    image), ``baselines_ao`` (chance, image-blind, kind and kind+orientation lookups on
    the same images or trials) and ``modalities`` (every predictor compared, one entry for
    an image run). ``data`` defaults to the dataset the run was trained on; a dataset
    with another taxonomy is refused, another fingerprint reported (``same_dataset``).
    """
    from .fusion import read_fusion

    run_dir = Path(run_dir)
    fusion = read_fusion(run_dir)
    if fusion is not None:
        metrics, arrays = _evaluate_fusion(run_dir, fusion, split, data, device)
    else:
        metrics, arrays = _evaluate_checkpoint(run_dir, split, data, checkpoint, device, batch_size,
                                               workers, progress)
    metrics = {"schema": EVAL_SCHEMA, **metrics}
    if write:
        out = run_dir / "eval" / split
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n", encoding="utf-8")
        np.savez(out / "scores.npz", **arrays)
    return metrics


def _evaluate_checkpoint(run_dir: Path, split, data, checkpoint, device, batch_size, workers, progress):
    from ..baselines import dataset_baselines
    from ..folder import dataset_fingerprint
    from ..object_crop import CropSpec
    from .predict import load_checkpoint
    from .torch_data import ShardRankingDataset

    model, ckpt = load_checkpoint(run_dir, which=checkpoint, device=device)
    tax = Taxonomy.from_dict(ckpt["taxonomy"])
    data = Path(data) if data is not None else Path(ckpt["dataset"]["path"])
    modality = ckpt["model_spec"].get("modality", "image")
    info = {"split": split, "run": str(run_dir), "modality": modality, "checkpoint": checkpoint,
            "epoch": ckpt["epoch"], "data": str(data),
            "same_dataset": dataset_fingerprint(data) == ckpt["dataset"]["fingerprint"],
            "temperature": ckpt.get("temperature")}  # None: an uncalibrated checkpoint
    if modality != "image":
        from .fusion import compare_on_trials

        c = compare_on_trials(data, split, signal_runs={modality: run_dir}, device=device)
        own = c["modalities"][modality]
        metrics = {**own["rankings"], **info, "grasp_performed": own["grasp_performed"],
                   "baselines_ao": c["baselines_ao"], "modalities": c["modalities"], "n_trials": c["n_trials"],
                   "n_trials_with_grasp_performed": c["n_trials_with_grasp_performed"]}
        return metrics, {"note": np.array(own.get("note", ""))}
    ds = ShardRankingDataset(data, split, batch_size=batch_size,
                             image_size=ckpt["config"]["image_size"], taxonomy=tax,
                             crop=CropSpec.from_config(ckpt["config"]))
    scores, rankings, mask, ids, _ = score_split(model, ds, device, workers, progress, desc=f"evaluate {split}")
    metrics = evaluate_scores(scores, rankings, mask, tax)
    try:
        b = dataset_baselines(data, split)
        baselines = {"chance": metrics["chance_ao"], "image-blind": b["blind"], "kind lookup": b["kind"],
                     "kind+orientation lookup": b["kind_orientation"]}
    except ValueError:  # no training split beside this one (a held-out dataset): no baselines
        baselines = {"chance": metrics["chance_ao"]}
    metrics.update(info)
    metrics.update({"grasp_performed": None, "baselines_ao": baselines,
                    "modalities": {"image": {"rankings": {k: metrics[k] for k in
                                                          ("ao", "top1", "kendall_tau", "nll", "kl")},
                                             "grasp_performed": None, "informative": True}}})
    arrays = {"scores": scores, "rankings": rankings, "mask": mask, "sample_ids": np.array(ids, dtype=str)}
    return metrics, arrays


def _evaluate_fusion(run_dir: Path, fusion: dict, split, data, device):
    from .fusion import compare_on_trials

    data = Path(data) if data is not None else Path(fusion["data"])
    c = compare_on_trials(data, split, fusion=fusion, device=device)
    name = f"image+{fusion['modality']}"
    own = c["modalities"][name]
    metrics = {**own["rankings"], "split": split, "run": str(run_dir), "modality": name, "data": str(data),
               "grasp_performed": own["grasp_performed"], "baselines_ao": c["baselines_ao"],
               "modalities": c["modalities"], "n_trials": c["n_trials"], "fusion": c["fusion"],
               "n_trials_with_grasp_performed": c["n_trials_with_grasp_performed"]}
    return metrics, {"note": np.array("")}

"""Grasp probabilities for new images from a trained run.

``predict(run_dir, images)`` loads the run's checkpoint on the CPU (``map_location``,
so a model trained on a GPU works on a laptop), preprocesses each image exactly as the
trainer did (:func:`dataset.shard_reader.preprocess`) and returns, per image, P(grasp is
the best one) = softmax of the log-worths and the ranked list of grasps. An exported
model file (``graspkit export``: ONNX, TorchScript) is taken in place of the run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import plackett_luce as pl
from ..shard_reader import decode_image, preprocess, read_image_file
from .run_files import checkpoint_path, read_checkpoint


def load_checkpoint(run: str | Path, which: str = "best", device: str = "cpu", *, calibrated: bool = True):
    """(model in eval mode on ``device``, checkpoint dict) of a run folder or ``.pt`` file.

    ``calibrated``: divide the log-worths by the temperature fitted on the validation split
    when the checkpoint has one (False: the raw network, e.g. to refit it).
    """
    from .models import model_from_spec

    ckpt = read_checkpoint(checkpoint_path(run, which), device="cpu")
    model = model_from_spec(ckpt["model_spec"])
    model.load_state_dict(ckpt["model"])
    if calibrated and ckpt.get("temperature"):
        model.set_temperature(float(ckpt["temperature"]))
    model.to(device).eval()
    return model, ckpt


def predict(
    run_dir: str | Path,
    images,
    *,
    checkpoint: str = "best",
    device: str = "cpu",
    batch_size: int = 32,
    threads: int | None = None,
    boxes=None,
    find_box=None,
) -> list[dict]:
    """Per image: ``{"image", "probabilities": {grasp_id: p}, "ranking": [grasp ids],
    "ranking_names": [...], "scores": [...], "input": {...}}``.

    ``run_dir``: a run folder or checkpoint, or a model file of ``graspkit export`` (ONNX,
    TorchScript). ``images``: paths to image files, encoded bytes, or RGB uint8 arrays (H, W, 3).
    ``boxes``: per image the object's box ``(x_min, y_min, x_max, y_max)`` or None, for a
    model trained on box crops (``--crop box``); where none is given, ``find_box`` finds it
    (``graspkit predict`` passes the segmenter, :func:`augment.segment.object_box`). ``input``
    says how the picture was cut (:func:`~dataset.trainer.predictor.model_picture`).
    """
    from .predictor import model_picture, open_model

    model = open_model(run_dir, checkpoint=checkpoint, device=device, threads=threads)
    tax = model.taxonomy
    size = model.image_size
    items = list(images)
    if not items:
        raise ValueError("no images given")
    names, arrays = [], []
    for i, im in enumerate(items):
        if isinstance(im, (str, Path)):
            names.append(str(im))
            arrays.append(read_image_file(im))
        elif isinstance(im, (bytes, bytearray)):
            names.append(f"image {i}")
            arrays.append(decode_image(bytes(im), what=f"image {i}"))
        else:
            a = np.asarray(im)
            if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
                raise ValueError(f"image {i}: arrays must be RGB uint8 (H, W, 3), got {a.shape} {a.dtype}")
            names.append(f"image {i}")
            arrays.append(a)
    if boxes is not None and len(boxes) != len(arrays):
        raise ValueError(f"{len(boxes)} boxes for {len(arrays)} images: give one box (or None) per image")
    cut = [model_picture(a, model.crop, None if boxes is None else boxes[i], find_box) for i, a in enumerate(arrays)]
    scores = [model.log_worths(np.stack([preprocess(a, size) for a, _ in cut[s : s + batch_size]]))
              for s in range(0, len(arrays), batch_size)]
    S = np.concatenate(scores).astype(np.float64)
    probs = pl.top1_probabilities(S)
    out = []
    for name, sc, p, (_, how) in zip(names, S, probs, cut, strict=True):
        order = np.argsort(-sc, kind="stable")
        out.append({
            "image": name,
            "probabilities": {tax.ids[g]: float(p[g]) for g in range(tax.n)},
            "ranking": [tax.ids[g] for g in order],
            "ranking_names": [tax.names[g] for g in order],
            "scores": [float(v) for v in sc],
            "input": how,
        })
    return out


def format_predictions(results: list[dict], taxonomy_names: dict[str, str] | None = None) -> str:
    lines = []
    for r in results:
        how = r.get("input", {})
        cut = (f"  (cut to the object's box {how['box']})" if how.get("box") else
               f"  (whole picture: the model expects the object's box, but {how['why']})" if how.get("why") else "")
        lines.append(r["image"] + cut)
        for rank, (gid, name) in enumerate(zip(r["ranking"], r["ranking_names"], strict=True), 1):
            lines.append(f"  {rank}. {name:<22} {100 * r['probabilities'][gid]:6.2f} %")
    return "\n".join(lines)

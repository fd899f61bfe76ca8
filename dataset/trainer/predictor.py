"""One face for every kind of model a user can point ``graspkit predict`` at: a run folder
or checkpoint (torch), an exported ONNX file (ONNX Runtime) or an exported TorchScript file.

Each gives ``taxonomy``, ``image_size``, ``crop`` (how the picture is cut first:
:mod:`dataset.object_crop`), ``name`` and ``log_worths(x)`` for preprocessed images
(B, 3, S, S) float32, so prediction, the live loop and the latency bench run any of them the
same way, and a user can compare a run with its exported file image by image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..object_crop import CropSpec, apply_crop
from ..shard_reader import decode_image, preprocess
from ..taxonomy import Taxonomy
from .exported import ExportedModel, exported_kind


class RunModel:
    """A run's checkpoint in torch (calibrated: the temperature is applied)."""

    kind = "torch"

    def __init__(self, run: str | Path, *, checkpoint: str = "best", device: str = "cpu", threads: int | None = None):
        import torch

        from .predict import load_checkpoint

        if threads is not None:
            torch.set_num_threads(int(threads))
        self.path = Path(run)
        self.device = device
        self.model, self.ckpt = load_checkpoint(run, which=checkpoint, device=device)
        self.taxonomy = Taxonomy.from_dict(self.ckpt["taxonomy"])
        self.image_size = int(self.ckpt["config"]["image_size"])
        self.crop = CropSpec.from_config(self.ckpt["config"])
        self.name = f"{self.path.name} ({checkpoint} checkpoint, torch {self.ckpt['model_spec']['backbone']})"

    def log_worths(self, x: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self.model(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(self.device)).float().cpu().numpy()


def open_model(path: str | Path, *, checkpoint: str = "best", device: str = "cpu",
               threads: int | None = None) -> RunModel | ExportedModel:
    """A run folder, a checkpoint ``.pt``, an exported ``.onnx`` or an exported TorchScript ``.pt``."""
    if exported_kind(path) is not None:
        return ExportedModel(path, device=device, threads=threads)
    return RunModel(path, checkpoint=checkpoint, device=device, threads=threads)


def model_picture(rgb: np.ndarray, crop: CropSpec, box=None, find_box=None) -> tuple[np.ndarray, dict]:
    """The picture as a model with ``crop`` takes it, and what was done: ``{"crop": "none"}``,
    ``{"crop": "box", "box": [...], "found": bool}`` or, where a box model gets no box and
    ``find_box`` (``rgb -> (box or None, why)``, e.g. :func:`augment.segment.object_box`, which
    the CLI and the live loop pass) finds none, the whole picture with ``"why"`` (the model
    then sees the object at another scale than in training, so its probabilities are less sure
    than they look)."""
    if not crop.active:
        return rgb, {"crop": "none"}
    found = box is None
    if found:
        box, why = find_box(rgb) if find_box is not None else (None, "no box was given and no box finder")
        if box is None:
            return rgb, {"crop": "whole picture", "box": None, "why": why}
    box = tuple(int(v) for v in box)
    return apply_crop(rgb, crop, box), {"crop": crop.kind, "box": list(box), "found": found}


def frame_input_cut(image, image_size: int, what: str = "frame", crop: CropSpec | None = None,
                    box=None, find_box=None) -> tuple[np.ndarray, dict]:
    """A JPEG/PNG frame (bytes) or RGB uint8 array -> (the model's (1, 3, S, S) input, how it
    was cut: :func:`model_picture`), exactly as ``graspkit predict`` preprocesses a photo
    (``crop``: the model's; ``box``: the object's, else ``find_box``'s)."""
    rgb = decode_image(bytes(image), what=what) if isinstance(image, (bytes, bytearray, memoryview)) else image
    rgb, how = model_picture(np.asarray(rgb), crop or CropSpec(), box, find_box)
    return preprocess(rgb, image_size)[None], how


def frame_input(image, image_size: int, what: str = "frame", crop: CropSpec | None = None,
                box=None, find_box=None) -> np.ndarray:
    """The model's input alone (:func:`frame_input_cut`)."""
    return frame_input_cut(image, image_size, what, crop, box, find_box)[0]

"""The object's square: what an image model sees when its input is cropped to the box.

Why crop at all: a hand-view photo shows one object, at whatever size the distance and the
object give it, somewhere in the frame. A network trained on a dozen objects from scratch
has to learn the shapes at every scale and place from those few; cut to a square around
the object's box and scaled to the input size, every shape arrives at one scale in one
place, and the network spends its few examples on the shape. What it costs is the object's
size in the frame: on the default demo it lifted the mugs' side views and lowered the boxes
and small parts, so single seeds moved by up to +-0.05 AO (docs/benchmarks.md, "Cropped to
the object's box"; not the demo's default).

Why a *square* with a margin, not the box itself: stretching the box to the square input
would make a plate seen edge-on and a small part look alike; the square keeps the aspect
ratio (which tells them apart) and the margin keeps the outline (its corners, a mug's
handle) inside the picture. What the square loses is the object's size in the frame,
which the distance to the object decides as much as the object does.

Pure arithmetic on arrays (no I/O, no model): the loader (:mod:`dataset.trainer.torch_data`),
``graspkit predict`` and the live loop call the same two functions, so a picture is cut the
same way in training and in use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: what a model's input may be cut to: the whole picture, or the object's square
CROPS = ("none", "box")


@dataclass(frozen=True)
class CropSpec:
    """How a model's input is cut from a picture (stored with the run and in exported files)."""

    kind: str = "none"  # none | box
    margin: float = 1.3  # the square's side as a multiple of the box's longer side
    min_side: int = 8  # never a square smaller than this many pixels (a speck of a box)

    def __post_init__(self) -> None:
        if self.kind not in CROPS:
            raise ValueError(f"unknown crop {self.kind!r}; choose one of {', '.join(CROPS)}")
        if not (self.margin >= 1.0 and math.isfinite(self.margin)):
            raise ValueError(f"crop margin must be >= 1 (the square holds the whole box), got {self.margin}")
        if self.min_side < 1:
            raise ValueError(f"crop min_side must be >= 1 pixel, got {self.min_side}")

    @property
    def active(self) -> bool:
        return self.kind != "none"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "margin": float(self.margin), "min_side": int(self.min_side)}

    @classmethod
    def from_config(cls, cfg: dict | None) -> CropSpec:
        """From a run config (``crop``, ``crop_margin``) or an exported file's ``input.crop``
        (``kind``, ``margin``): runs written before crops existed read as ``none``."""
        cfg = cfg or {}
        if isinstance(cfg.get("crop"), dict):
            cfg = cfg["crop"]
        kind = cfg.get("kind", cfg.get("crop", "none")) or "none"
        margin = cfg.get("margin", cfg.get("crop_margin", 1.3))
        return cls(str(kind), float(margin), int(cfg.get("min_side", 8)))


def square_around(box, margin: float = 1.3, min_side: int = 8) -> tuple[int, int, int]:
    """``(x0, y0, side)`` of the square centred on ``box = (x_min, y_min, x_max, y_max)``
    (pixels, max exclusive) whose side is ``margin`` times the box's longer side."""
    x_min, y_min, x_max, y_max = (float(v) for v in box)
    if not (x_max > x_min and y_max > y_min):
        raise ValueError(f"empty box {tuple(box)}: x_max must exceed x_min and y_max y_min")
    side = max(int(min_side), int(math.ceil(margin * max(x_max - x_min, y_max - y_min))))
    cx, cy = (x_min + x_max) / 2.0, (y_min + y_max) / 2.0
    return int(round(cx - side / 2.0)), int(round(cy - side / 2.0)), side


def border_level(rgb: np.ndarray) -> np.ndarray:
    """The picture's background level: the median of its outermost rows and columns (what
    fills the square where it leaves the picture, so no edge is drawn there)."""
    a = np.asarray(rgb)
    ring = np.concatenate([a[0], a[-1], a[:, 0], a[:, -1]]).reshape(-1, a.shape[2] if a.ndim == 3 else 1)
    return np.median(ring, axis=0).astype(a.dtype)


def crop_to_box(rgb: np.ndarray, box, margin: float = 1.3, min_side: int = 8) -> np.ndarray:
    """The square of :func:`square_around` cut from ``rgb`` (H, W, C) at its own pixels (the
    model's preprocessing scales it), filled with :func:`border_level` where it leaves the
    picture."""
    a = np.asarray(rgb)
    h, w = a.shape[:2]
    x0, y0, side = square_around(box, margin, min_side)
    out = np.empty((side, side, *a.shape[2:]), dtype=a.dtype)
    out[...] = border_level(a)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + side, w), min(y0 + side, h)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = a[sy0:sy1, sx0:sx1]
    return out


def apply_crop(rgb: np.ndarray, spec: CropSpec, box) -> np.ndarray:
    """``rgb`` as the model with ``spec`` wants it: cut to ``box``'s square, or as it is
    (``spec`` none, or no box known)."""
    if not spec.active or box is None:
        return rgb
    return crop_to_box(rgb, box, spec.margin, spec.min_side)

"""The study's augmentation, configured by one dataclass, reproducible from three numbers.

Han et al. segmented each hand-view photo's object, blurred it at random, and pasted it
at a random spot on a background of Gaussian noise with random variance, keeping the
object's bounding box as part of the label. :func:`augment_one` does that for one copy;
:func:`augment_batch` is the pure per-batch function a dataset build maps over worker
processes (or Ray): no I/O, no global state, same output whatever the worker.

Reproducibility: copy ``k`` of a photo with id ``image_id`` under build seed ``seed`` uses
``numpy.random.SeedSequence([seed, k, stable_hash(image_id)])``; the derived 63-bit seed is
returned in ``params["seed"]`` (the dataset's ``aug_seed``) and
``augment_from_seed(image, mask, params["seed"], config)`` rebuilds the same image.
Boxes are pascal_voc, max EXCLUSIVE (see :mod:`augment.transforms`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from augment.transforms import (
    Background,
    BBox,
    BlurObject,
    Compose,
    GaussianNoiseBackground,
    GradientBackground,
    ImageBackground,
    PlaceObject,
    Sample,
    SoftEdge,
    UniformBackground,
    prepare_source,
)

PIPELINE_VERSION = 1
BACKGROUNDS = ("gaussian", "uniform", "gradient", "images")


@dataclass(frozen=True)
class AugmentConfig:
    """Every knob of the paper's pipeline (docs/augment.md explains each one)."""

    size: int | tuple[int, int] = 224  # output side, or (width, height)
    blur_prob: float = 0.5  # chance that a copy's object is blurred
    blur_max_kernel: int = 9  # largest odd Gaussian kernel (3..this), pixels at output size
    noise_mean_range: tuple[float, float] = (30.0, 220.0)  # background noise mean, grey levels
    noise_std_range: tuple[float, float] = (5.0, 60.0)  # background noise sd, grey levels
    noise_color: bool = True  # independent noise per colour channel
    scale_range: tuple[float, float] = (1.0, 1.0)  # random size factor (see scale_reference)
    scale_reference: str = "photo"  # "photo": 1.0 = size as in the photo; "frame": fraction
    rotation_deg: float = 0.0  # uniform rotation in [-r, r] degrees (0 = upright, as in the study)
    flip: bool = False  # mirror left-right with probability 0.5
    soft_edge_px: float = 1.5  # feather of the cut-out's edge (Gaussian sigma, px); 0 = hard
    margin_px: int = 2  # pixels kept free between the object and the frame edge
    background: str = "gaussian"  # "gaussian" | "uniform" | "gradient" | "images"
    background_images: tuple[str, ...] = ()  # files for background="images"

    def __post_init__(self) -> None:
        # Accept lists (a config read back from JSON) and store tuples: hashable, tidy.
        for name in ("size", "noise_mean_range", "noise_std_range", "scale_range",
                     "background_images"):
            v = getattr(self, name)
            if isinstance(v, list):
                object.__setattr__(self, name, tuple(v))
        w, h = self.wh
        if w < 16 or h < 16:
            raise ValueError(f"size must be at least 16 px, got {self.size}")
        if not 0.0 <= self.blur_prob <= 1.0:
            raise ValueError(f"blur_prob must be in [0, 1], got {self.blur_prob}")
        lo, hi = self.scale_range
        if self.scale_reference not in ("photo", "frame"):
            raise ValueError(f'scale_reference must be "photo" or "frame", got {self.scale_reference!r}')
        top = 1.0 if self.scale_reference == "frame" else 4.0
        if not 0.0 < lo <= hi <= top:
            raise ValueError(f"scale_range must satisfy 0 < low <= high <= {top:g} for "
                             f"scale_reference={self.scale_reference!r}, got {self.scale_range}")
        for name in ("noise_mean_range", "noise_std_range"):
            a, b = getattr(self, name)
            if a > b or a < 0:
                raise ValueError(f"{name} must be (low, high) with 0 <= low <= high, got {(a, b)}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {BACKGROUNDS}, got {self.background!r}")
        if self.background == "images" and not self.background_images:
            raise ValueError('background="images" needs background_images (a list of files)')

    @property
    def wh(self) -> tuple[int, int]:
        if isinstance(self.size, int):
            return (self.size, self.size)
        w, h = self.size
        return (int(w), int(h))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["size"] = list(self.wh)
        return d


@dataclass
class AugmentResult:
    """One augmented copy. ``bbox`` = pascal_voc (x_min, y_min, x_max, y_max), max EXCLUSIVE."""

    image: np.ndarray  # HxWx3 uint8 BGR
    mask: np.ndarray  # bool HxW, the placed object
    bbox: BBox
    params: dict  # JSON-serialisable; params["seed"] rebuilds this copy
    copy_index: int = 0
    image_id: str | None = None


@dataclass
class AugmentItem:
    """One source photo for :func:`augment_batch`: ``copies`` copies (0..copies-1), or the
    explicit ``copy_indices`` (e.g. to redo only some)."""

    image_id: str
    image_bgr: np.ndarray
    mask: np.ndarray
    copies: int = 1
    copy_indices: Sequence[int] | None = None

    def indices(self) -> list[int]:
        return list(self.copy_indices) if self.copy_indices is not None else list(range(self.copies))


def stable_hash(text: str) -> int:
    """A 64-bit hash of a string that is the same on every machine and Python run."""
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little")


def derive_seed(seed: int, copy_index: int, image_id: str | None = None) -> int:
    """The per-copy seed: SeedSequence([seed, copy_index, stable_hash(image_id)]) -> 63 bits."""
    if seed < 0 or copy_index < 0:
        raise ValueError(f"seed and copy_index must be >= 0, got {seed}, {copy_index}")
    entropy = [int(seed), int(copy_index)]
    if image_id is not None:
        entropy.append(stable_hash(image_id))
    a, b = np.random.SeedSequence(entropy).generate_state(2, dtype=np.uint32)
    return int((int(a) << 31) ^ int(b)) & ((1 << 63) - 1)


def make_background(config: AugmentConfig) -> Callable:
    if config.background == "gaussian":
        return GaussianNoiseBackground(config.noise_mean_range, config.noise_std_range,
                                       config.noise_color)
    if config.background == "uniform":
        return UniformBackground()
    if config.background == "gradient":
        return GradientBackground()
    return ImageBackground(list(config.background_images))


def build_pipeline(config: AugmentConfig, extra: Sequence[Callable] = ()) -> Compose:
    """The paper's pipeline for ``config``; ``extra`` transforms run after compositing."""
    return Compose(
        [
            PlaceObject(config.wh, config.scale_range, config.rotation_deg, config.flip,
                        config.margin_px, config.scale_reference),
            BlurObject(config.blur_prob, config.blur_max_kernel),
            SoftEdge(config.soft_edge_px),
            Background(make_background(config)),
            *extra,
        ]
    )


@dataclass
class _Runner:
    """Pipeline + prepared-source reuse, built once per (config, extra) per batch."""

    config: AugmentConfig
    extra: Sequence[Callable] = ()
    pipeline: Compose = field(init=False)

    def __post_init__(self) -> None:
        self.pipeline = build_pipeline(self.config, self.extra)

    def prepare(self, image_bgr: np.ndarray, mask: np.ndarray):
        place = self.pipeline.transforms[0]
        return prepare_source(image_bgr, mask, place.max_scale)

    def run(self, image_bgr, mask, prepared, copy_seed: int, copy_index: int,
            image_id: str | None) -> AugmentResult:
        rng = np.random.default_rng(copy_seed)
        params = {"seed": copy_seed, "copy_index": int(copy_index), "version": PIPELINE_VERSION}
        if image_id is not None:
            params["image_id"] = image_id
        sample = Sample(image=image_bgr, mask=mask, params=params,
                        extras={"prepared": prepared})
        out = self.pipeline(sample, rng)
        if out.bbox is None:
            raise ValueError(f"augmentation of {image_id or 'the image'} lost the object "
                             "(empty mask after placement)")
        return AugmentResult(out.image, out.mask, out.bbox, out.params, int(copy_index), image_id)


def augment_one(
    image_bgr: np.ndarray,
    mask: np.ndarray,
    copy_index: int,
    seed: int,
    config: AugmentConfig = AugmentConfig(),
    image_id: str | None = None,
    extra: Sequence[Callable] = (),
) -> AugmentResult:
    """Copy ``copy_index`` of one photo: same inputs, same output, on any machine."""
    runner = _Runner(config, extra)
    prepared = runner.prepare(image_bgr, mask)
    return runner.run(image_bgr, mask, prepared, derive_seed(seed, copy_index, image_id),
                      copy_index, image_id)


def augment_from_seed(
    image_bgr: np.ndarray,
    mask: np.ndarray,
    copy_seed: int,
    config: AugmentConfig = AugmentConfig(),
    extra: Sequence[Callable] = (),
    copy_index: int = 0,
    image_id: str | None = None,
) -> AugmentResult:
    """Rebuild a copy from its recorded ``params["seed"]`` (the dataset's ``aug_seed``).

    The image, mask and box depend only on the photo, its mask, the seed and ``config``;
    ``copy_index`` and ``image_id`` are only copied into the result and its params.
    """
    runner = _Runner(config, extra)
    return runner.run(image_bgr, mask, runner.prepare(image_bgr, mask), int(copy_seed),
                      copy_index, image_id)


def augment_batch(
    items: Iterable[AugmentItem | tuple],
    config: AugmentConfig = AugmentConfig(),
    seed: int = 0,
    extra: Sequence[Callable] = (),
) -> list[AugmentResult]:
    """All copies of a batch of photos, in item order then copy order.

    ``items``: :class:`AugmentItem`, or tuples ``(image_id, image_bgr, mask, copies)``.
    Pure: results depend only on the arguments, so batches can run in any process in any
    order and give the same shards. Each photo is cropped and shrunk once for all its
    copies. Raises ValueError naming the photo if its mask is empty or mis-sized.
    """
    runner = _Runner(config, extra)
    out: list[AugmentResult] = []
    for it in items:
        if not isinstance(it, AugmentItem):
            it = AugmentItem(*it)
        try:
            prepared = runner.prepare(it.image_bgr, it.mask)
        except ValueError as exc:
            raise ValueError(f"{it.image_id}: {exc}") from exc
        for k in it.indices():
            out.append(runner.run(it.image_bgr, it.mask, prepared,
                                  derive_seed(seed, k, it.image_id), k, it.image_id))
    return out

"""The trainer's run configurations and the names they accept.

Torch-free (standard library only), so ``graspkit train --help`` reads its defaults from
here (:mod:`graspkit.commands.options`) without importing torch: each default lives in
one place, this file.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

#: backbones the docs and the CLI name: the paper's three, two for CPUs, and ``tiny``
#: (a 5-block CNN for tests and demos). Any other torchvision classification model name
#: works too (``torchvision.models.list_models(module=torchvision.models)``).
PAPER_BACKBONES = ("googlenet", "inception_v3", "resnet50")
BACKBONES = (*PAPER_BACKBONES, "resnet18", "mobilenet_v3_small", "tiny")
HEADS = ("logworth", "sigmoid")
COLOURS = ("rgb", "grey")
OPTIMIZERS = ("adam", "sgd", "adamw")
SCHEDULES = ("constant", "cosine")
MODALITIES = ("image", "emg", "imu", "image+emg")
#: what a run learns from: hand-view images, or a trials config's signal windows
RUN_MODALITIES = ("image", "emg", "imu")
#: what a signal run is trained against: the labellers' rankings of the eye still, or the
#: grasp the subject performed in the trial (what the muscles can show)
TARGETS = ("rankings", "grasp_performed")


@dataclass
class TrainConfig:
    """An image run (:func:`dataset.trainer.train.train`)."""

    data: str
    out: str
    modality: str = "image"  # image | emg | imu (the trials config's windows: .trial_data)
    target: str = "rankings"  # rankings | grasp_performed (signal runs)
    window_s: tuple[float, float] = (0.0, 1.5)  # signal runs: the window after the cue
    width: int = 32  # signal runs: SignalNet's channels
    backbone: str = "resnet18"  # any of BACKBONES or a torchvision classification model
    weights: str = "none"  # none | imagenet | PATH
    head: str = "logworth"  # logworth | sigmoid (the paper's)
    colour: str = "rgb"  # rgb | grey: the network's input (models.GraspNet.prepare)
    standardize: bool = False  # each input image to mean 0, sd 1 (models.GraspNet.prepare)
    crop: str = "none"  # none | box: the input cut to the object's square (dataset.object_crop)
    crop_margin: float = 1.3  # box crop: the square's side / the box's longer side
    epochs: int = 10
    lr: float = 1e-3
    batch_size: int = 32  # per process
    weight_decay: float = 0.0  # L2 coefficient (the paper's "L2")
    optimizer: str = "adam"  # adam | sgd (momentum 0.9) | adamw
    schedule: str = "constant"  # constant | cosine (warm-up, then cosine decay per step)
    warmup_epochs: float = 0.0  # cosine only: linear warm-up from lr/10 over this many epochs
    min_lr_ratio: float = 0.0  # cosine only: the last step's lr as a share of lr
    image_size: int = 224
    augment: bool = True
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    workers: int = 2
    seed: int = 0
    amp: bool = True  # mixed precision on CUDA only
    patience: int = 5  # early stopping on val NLL; 0 disables
    min_delta: float = 1e-4
    train_split: str = "train"
    val_split: str | None = "auto"  # auto: "validation" or "val", whichever exists; None: none
    resume: bool = False
    max_steps_per_epoch: int | None = None  # for smoke tests and benchmarks
    train_objects: int | None = None  # train on this many training objects (kinds dealt in turn)
    max_loss: float | None = None  # "exploding": default 100 x the chance NLL
    progress: bool = True
    plots: bool = True
    deterministic: bool = False  # pin threads and kernels: one seed, one result (.determinism)
    threads: int | None = None  # torch threads (None: torch's choice; deterministic: 2)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "window_s" in kw:
            kw["window_s"] = tuple(kw["window_s"])
        return cls(**kw)

    @property
    def is_signal(self) -> bool:
        return self.modality != "image"

    def to_dict(self) -> dict:
        """Plain values only (what run.json and a checkpoint store)."""
        return {**asdict(self), "window_s": list(self.window_s)}

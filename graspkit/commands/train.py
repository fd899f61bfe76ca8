"""``graspkit train``: fit a grasp network on a Parquet dataset's ranking labels.

Thin wrapper over :func:`dataset.trainer.train.train` (and
:func:`dataset.trainer.sweep.run_paper_grid` for ``--sweep``). Its options are the fields
of :class:`dataset.trainer.config.TrainConfig`, defaults included
(:mod:`graspkit.commands.options`). Under ``torchrun --nproc_per_node K -m graspkit train
...`` the same command trains with DistributedDataParallel.
"""

from __future__ import annotations

import argparse

from dataset.object_crop import CROPS
from dataset.trainer.config import (
    BACKBONES,
    COLOURS,
    HEADS,
    MODALITIES,
    OPTIMIZERS,
    SCHEDULES,
    TARGETS,
    TrainConfig,
)

from .options import add_dataclass_arguments, dataclass_from_args

#: help per TrainConfig field (the defaults come from the dataclass)
HELP = {
    "data": "dataset folder (meta/info.json, data/*.parquet)",
    "out": "run folder to write (for --sweep: the sweep folder)",
    "backbone": f"{', '.join(BACKBONES)}, or any other torchvision classification model "
    "(e.g. vit_b_16 with --image-size 224, convnext_tiny, efficientnet_b0)",
    "weights": "none, imagenet (downloads once) or PATH",
    "head": "sigmoid = the paper's worth = sigmoid(x)",
    "colour": "the network's input: rgb, or grey (colour cannot decide: few training objects "
    "confound it with shape)",
    "standardize": "give each input image mean 0 and sd 1 inside the model (the background's "
    "brightness and noise cannot decide)",
    "crop": "the network's input: the whole picture, or box: the square around the object's box "
    "(the dataset's bbox columns; in use, the segmenter's), so every shape comes at one scale",
    "crop_margin": "box crop: the square's side as a multiple of the box's longer side",
    "batch_size": "per process",
    "weight_decay": "L2 coefficient",
    "schedule": "learning rate per step: constant, or cosine (linear warm-up, then half a "
    "cosine down to lr x --min-lr-ratio at the last step)",
    "warmup_epochs": "cosine: warm up linearly from lr/10 over this many epochs",
    "min_lr_ratio": "cosine: the last step's lr / lr",
    "augment": "no crop/mirror/brightness changes",
    "device": "auto, cpu or cuda",
    "workers": "DataLoader worker processes",
    "amp": "no mixed precision on GPU",
    "patience": "early stopping on val NLL (0: off)",
    "min_delta": "smallest fall of the monitored NLL that counts as an improvement",
    "val_split": "auto = 'validation' or 'val', whichever exists; 'none' = no validation",
    "resume": "continue RUN from RUN/last.pt",
    "max_loss": "a step NLL above this is divergence (default: 100 x the chance NLL)",
    "progress": "no progress bars",
    "plots": "no PNG training curves",
    "deterministic": "one seed, one result: pin the thread count and the CPU kernels (AVX2 on "
    "x86-64), deterministic algorithms and cuDNN (docs/training.md, Reproducibility)",
    "threads": "torch threads (default: torch's choice; with --deterministic 2, whatever the "
    "host's cores, so two machines compute alike)",
    "epochs": "passes over the training split",
    "lr": "peak learning rate (the optimiser's; with --schedule cosine, the rate after warm-up)",
    "target": "signal runs: the labellers' rankings of the eye still, or the grasp the subject "
    "performed (what the muscles can show)",
    "window_s": "signal runs: the window START END in seconds after the cue",
    "width": "signal runs: channels of the 1-D CNN",
}
FLAGS = {"progress": "--quiet"}
CHOICES = {"head": HEADS, "colour": COLOURS, "optimizer": OPTIMIZERS, "schedule": SCHEDULES,
           "target": TARGETS, "crop": CROPS}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a Plackett-Luce grasp model on a dataset",
        description="Train a model whose outputs are Plackett-Luce log-worths of the grasps: a CNN "
        "on the hand-view images (every labeller's ranking of each image), a 1-D CNN on the trials "
        "config's EMG or IMU windows (--modality emg|imu; --target rankings or grasp_performed), or "
        "their late fusion (--modality image+emg|image+imu: weights fitted on the validation "
        "trials). Writes RUN/metrics.jsonl, RUN/best.pt, RUN/last.pt and RUN/plots/ (a fusion: "
        "OUT/fusion.json and the runs it trained).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_dataclass_arguments(p, TrainConfig, exclude=("modality",), help={k: v for k, v in HELP.items() if v},
                            flags=FLAGS, choices=CHOICES)
    p.add_argument("--modality", default=MODALITIES[0], choices=MODALITIES,
                   help="image: the CNN on hand-view images; emg / imu: a 1-D CNN on the trials "
                   "config's signal windows; image+emg / image+imu: late fusion of the image model's "
                   "and the signal model's log-worths")
    p.add_argument("--image-run", default=None,
                   help="fusion: a trained image run (default: train one into OUT/image with these options)")
    p.add_argument("--signal-run", default=None,
                   help="fusion: a trained emg/imu run (default: train one into OUT/<signal> with these "
                   "options)")
    p.add_argument("--sweep", action="store_true",
                   help="the paper's grid: 3 backbones x lr {1e-5,1e-4,1e-3}, GoogLeNet x L2 "
                   "{0.0002,0.002,0.02}; writes OUT/table_lr.md and OUT/table_l2.md")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataset.trainer.train import TrainingDiverged, train
    from graspkit.cli import CLIError

    if "+" in args.modality:
        return _run_fusion(args)
    cfg = dataclass_from_args(TrainConfig, args, modality=args.modality)
    try:
        if args.sweep:
            from dataset.trainer.sweep import run_paper_grid

            res = run_paper_grid(cfg, args.out)
            for key in ("table_lr", "table_l2"):
                print(res[key][0].read_text())
            return 0
        res = train(cfg)
    except (TrainingDiverged, ValueError) as exc:
        raise CLIError(str(exc)) from None
    cal = res.calibration
    print(f"{cfg.modality}: {res.stopped} after epoch {res.epochs_completed}: best validation NLL "
          f"{res.best_val_nll:.4f} at epoch {res.best_epoch}"
          + (f", temperature {cal['temperature']:.3f}" if cal else "")
          + f"; checkpoints {res.best_checkpoint} and {res.last_checkpoint} (evaluate: graspkit evaluate "
          f"{cfg.out})")
    return 0


def _run_fusion(args) -> int:
    """image+emg / image+imu: the runs that are missing are trained with the options given
    (one set for both), then the fusion weights are fitted on the validation trials."""
    from dataclasses import asdict

    from dataset.trainer.fusion import FusionConfig, fit_fusion
    from dataset.trainer.train import TrainingDiverged
    from graspkit.cli import CLIError

    signal = args.modality.split("+", 1)[1]
    base = asdict(dataclass_from_args(TrainConfig, args, modality="image"))
    image = {k: v for k, v in base.items() if k not in ("data", "out", "modality", "target")}
    try:
        rec = fit_fusion(FusionConfig(data=args.data, out=args.out, image_run=args.image_run,
                                      signal_run=args.signal_run, modality=signal,
                                      target=args.target if args.target != "rankings" else "auto",
                                      device="cpu" if args.device == "auto" else args.device),
                         image=image, signal=image, progress=args.progress)
    except (TrainingDiverged, ValueError) as exc:
        raise CLIError(str(exc)) from None
    w = ", ".join(f"{k} {v:.3f}" for k, v in rec["weights"].items())
    print(f"{args.modality}: weights {w} fitted on {rec['n_trials']} {rec['split']} trials against "
          f"{rec['target']} (NLL image {rec['nll']['image']:.3f}, {signal} {rec['nll'][signal]:.3f}, fused "
          f"{rec['nll']['fused']:.3f}); {args.out}/fusion.json (evaluate: graspkit evaluate {args.out})")
    return 0

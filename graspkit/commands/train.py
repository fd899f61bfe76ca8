"""``graspkit train``: fit a grasp network on a Parquet dataset's ranking labels.

Thin wrapper over :func:`dataset.trainer.train.train` (and :func:`dataset.trainer.sweep.run_paper_grid`
for ``--sweep``). Under ``torchrun --nproc_per_node K -m graspkit train ...`` the same
command trains with DistributedDataParallel.
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a Plackett-Luce grasp model on a dataset",
        description="Train a CNN whose outputs are Plackett-Luce log-worths of the grasps, on "
        "every labeller's ranking of each image. Writes RUN/metrics.jsonl, RUN/best.pt, "
        "RUN/last.pt and RUN/plots/.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", required=True, help="dataset folder (meta/info.json, data/*.parquet)")
    p.add_argument("--out", required=True, help="run folder to write (for --sweep: the sweep folder)")
    p.add_argument("--backbone", default="resnet18",
                   help="googlenet, inception_v3, resnet50, resnet18, mobilenet_v3_small or tiny")
    p.add_argument("--weights", default="none", help="none, imagenet (downloads once) or PATH")
    p.add_argument("--head", default="logworth", choices=["logworth", "sigmoid"],
                   help="sigmoid = the paper's worth = sigmoid(x)")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=32, help="per process")
    p.add_argument("--weight-decay", type=float, default=0.0, help="L2 coefficient")
    p.add_argument("--optimizer", default="adam", choices=["adam", "sgd", "adamw"])
    p.add_argument("--schedule", default="constant", choices=["constant", "cosine"],
                   help="learning rate per step: constant, or cosine (linear warm-up, then "
                   "half a cosine down to lr x --min-lr-ratio at the last step)")
    p.add_argument("--warmup-epochs", type=float, default=0.0,
                   help="cosine: warm up linearly from lr/10 over this many epochs")
    p.add_argument("--min-lr-ratio", type=float, default=0.0, help="cosine: the last step's lr / lr")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--no-augment", action="store_true", help="no crop/mirror/brightness changes")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--no-amp", action="store_true", help="no mixed precision on GPU")
    p.add_argument("--workers", type=int, default=2, help="DataLoader worker processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--patience", type=int, default=5, help="early stopping on val NLL (0: off)")
    p.add_argument("--train-split", default="train")
    p.add_argument("--val-split", default="auto",
                   help="auto = 'validation' or 'val', whichever exists; 'none' = no validation")
    p.add_argument("--max-steps-per-epoch", type=int, default=None)
    p.add_argument("--resume", action="store_true", help="continue RUN from RUN/last.pt")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--modality", default="image", choices=["image", "emg", "imu", "image+emg"],
                   help="image: the CNN on hand-view images; emg / imu: a small 1-D CNN on the trials "
                   "config's signal windows; image+emg: late fusion of image and EMG log-worths")
    p.add_argument("--image-run", default=None,
                   help="image+emg: a trained image run whose scores are fused (default: train one "
                   "into OUT/image with --epochs)")
    p.add_argument("--sweep", action="store_true",
                   help="the paper's grid: 3 backbones x lr {1e-5,1e-4,1e-3}, GoogLeNet x L2 "
                   "{0.0002,0.002,0.02}; writes OUT/table_lr.md and OUT/table_l2.md")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataset.trainer.train import TrainConfig, TrainingDiverged, train
    from graspkit.cli import CLIError

    if getattr(args, "modality", "image") != "image":
        return _run_signals(args)

    cfg = TrainConfig(
        data=args.data, out=args.out, backbone=args.backbone, weights=args.weights, head=args.head,
        epochs=args.epochs, lr=args.lr, batch_size=args.batch_size, weight_decay=args.weight_decay,
        optimizer=args.optimizer, schedule=args.schedule, warmup_epochs=args.warmup_epochs,
        min_lr_ratio=args.min_lr_ratio, image_size=args.image_size, augment=not args.no_augment,
        device=args.device, workers=args.workers, seed=args.seed, amp=not args.no_amp,
        patience=args.patience, train_split=args.train_split,
        val_split=args.val_split,
        resume=args.resume, max_steps_per_epoch=args.max_steps_per_epoch, progress=not args.quiet,
    )
    try:
        if args.sweep:
            from dataset.trainer.sweep import run_paper_grid

            res = run_paper_grid(cfg, args.out)
            for key in ("table_lr", "table_l2"):
                print(res[key][0].read_text())
            return 0
        res = train(cfg)
    except TrainingDiverged as exc:
        raise CLIError(str(exc)) from None
    print(f"{res.stopped} after epoch {res.epochs_completed}: best validation NLL "
          f"{res.best_val_nll:.4f} at epoch {res.best_epoch}; checkpoints {res.best_checkpoint} "
          f"and {res.last_checkpoint}")
    return 0


def _run_signals(args) -> int:
    from dataset.trainer.signals import SignalTrainConfig, train_signals
    from graspkit.cli import CLIError

    try:
        res = train_signals(SignalTrainConfig(
            data=args.data, out=args.out, modality=args.modality, epochs=args.epochs,
            lr=args.lr if args.lr != 1e-3 else 3e-3, batch_size=min(args.batch_size, 16),
            weight_decay=args.weight_decay or 1e-4, seed=args.seed, image_run=args.image_run,
            image_epochs=args.epochs, device="cpu" if args.device == "auto" else args.device,
            patience=args.patience * 2, progress=not args.quiet))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(f"{args.modality}: {res['epochs_completed']} epochs, best NLL {res['best_nll']:.4f} at epoch "
          f"{res['best_epoch']}; {args.out}/best.pt (evaluate: graspkit evaluate {args.out})")
    return 0

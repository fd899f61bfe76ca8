"""``graspkit predict RUN IMAGE...``: grasp probabilities and ranked grasps per image."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "predict",
        help="grasp probabilities for image files from a trained run",
        description="Loads RUN's best checkpoint (on the CPU by default, also for GPU-trained "
        "runs) and prints P(grasp is best) and the ranked grasps for each image.",
    )
    p.add_argument("run", help="run folder (or a .pt checkpoint)")
    p.add_argument("images", nargs="+", help="image files (JPEG/PNG)")
    p.add_argument("--checkpoint", default="best", choices=["best", "last"])
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from dataset.trainer.predict import format_predictions, predict

    res = predict(args.run, args.images, checkpoint=args.checkpoint, device=args.device)
    print(json.dumps(res, indent=2) if args.json else format_predictions(res))
    return 0

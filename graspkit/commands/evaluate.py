"""``graspkit evaluate RUN``: the run's metrics on a split, beside chance and the labellers."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained run on a dataset split",
        description="Average overlap against every labeller's ranking (beside chance and the "
        "labellers' own ceiling), top-1 vs plurality, Kendall tau, NLL, KL and calibration. "
        "Writes RUN/eval/SPLIT/metrics.json and PNG plots in RUN/plots/.",
    )
    p.add_argument("run", help="run folder written by `graspkit train --out`")
    p.add_argument("--split", default="test")
    p.add_argument("--data", default=None, help="dataset folder (default: the one trained on)")
    p.add_argument("--checkpoint", default="best", choices=["best", "last"])
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    import json
    import sys

    from dataset.trainer.evaluate import evaluate_run
    from dataset.trainer.metrics import format_report
    from dataset.trainer.signals import evaluate_trials_run, format_modalities, is_signal_run

    if is_signal_run(args.run):  # a --modality emg|imu|image+emg run: the modalities side by side
        m = evaluate_trials_run(args.run, split=args.split, data=args.data, device=args.device)
        print(json.dumps(m, indent=2, default=float) if args.json else format_modalities(m))
        return 0
    m = evaluate_run(args.run, split=args.split, data=args.data, checkpoint=args.checkpoint,
                     device=args.device, progress=not args.json)
    if not args.no_plots:
        from dataset.trainer.plots import write_run_plots

        for path in write_run_plots(args.run, split=args.split):
            print(f"wrote {path}", file=sys.stderr)
    print(json.dumps(m, indent=2) if args.json else format_report(m))
    return 0

"""``graspkit demo``: the whole chain on simulated devices."""

from __future__ import annotations

import argparse


def cmd_demo(args) -> int:
    from graspkit.demo import DemoConfig, DemoFailure, run_demo

    try:
        run_demo(DemoConfig(out=args.out, objects=args.objects, quick=args.quick, seed=args.seed))
    except DemoFailure as exc:
        print(f"graspkit demo: FAILED: {exc}")
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run the whole study on simulated devices and write a report",
        description="Record a simulated session, label it with 11 simulated labellers through the "
        "labelling app, build the augmented dataset, train and evaluate a small model, and write "
        "an HTML report. Everything lands in --out.",
    )
    p.add_argument("--out", default="demo_out", help="folder for everything the demo makes (default: demo_out)")
    p.add_argument("--objects", type=int, default=24, help="number of simulated objects, at least 12 (default: 24)")
    p.add_argument("--quick", action="store_true", help="smaller everything: under 2 minutes")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)

"""``graspkit demo``: the whole chain on simulated devices."""

from __future__ import annotations

import argparse

from .options import add_dataclass_arguments, dataclass_from_args


def cmd_demo(args) -> int:
    from graspkit.demo import DemoConfig, DemoFailure, run_demo

    try:
        run_demo(dataclass_from_args(DemoConfig, args))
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
    from graspkit.demo import DemoConfig

    add_dataclass_arguments(p, DemoConfig, help={
        "out": "folder for everything the demo makes (default: %(default)s)",
        "objects": "number of simulated objects, at least 12 (default: %(default)s)",
        "quick": "smaller everything: under 2 minutes",
        "seed": "seed of the simulated world, devices and labellers (default: %(default)s)",
        "labellers": "simulated labellers, at least 2 (default: %(default)s, as in Han et al.)",
    })
    p.set_defaults(func=cmd_demo)

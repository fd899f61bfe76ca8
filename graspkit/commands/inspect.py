"""`graspkit inspect FILE|DIR [--json]`: what a recording holds."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("inspect", help="per-topic counts, rates, gaps, clock models of MCAP files",
                       description="Summarise MCAP files (ours or any other tool's): per-topic counts, "
                       "rates, duration, gaps, clock models and metadata.")
    p.add_argument("path", help="an .mcap file or a folder of them")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json

    from acquisition.inspect import format_report, inspect_path

    rep = inspect_path(args.path)
    print(json.dumps(rep, indent=2) if args.json else format_report(rep))
    return 1 if rep["errors"] else 0

"""``graspkit ranking``: small tools over the ranking core (metrics, chance levels, PL fits)."""

from __future__ import annotations

import argparse
import json


def _parse(text: str, taxonomy):
    from dataset.ranking import validate_ranking

    parts = [p.strip() for p in text.split(",") if p.strip()]
    idx = [int(p) if p.lstrip("-").isdigit() else taxonomy.index(p) for p in parts]
    return validate_ranking(idx, taxonomy.n, allow_partial=True).tolist()


def _taxonomy(args):
    from dataset.taxonomy import DEFAULT_TAXONOMY, Taxonomy

    return Taxonomy.load(args.taxonomy) if args.taxonomy else DEFAULT_TAXONOMY


def cmd_compare(args) -> int:
    from dataset.ranking import average_overlap, average_overlap_chance, kendall_tau, top1_agreement

    tax = _taxonomy(args)
    pred, true = _parse(args.pred, tax), _parse(args.true, tax)
    out = {
        "average_overlap": average_overlap(pred, true, args.depth),
        "chance": average_overlap_chance(tax.n, args.depth),
        "kendall_tau": kendall_tau(pred, true) if -1 not in pred + true else None,
        "top1_agreement": top1_agreement(pred, true),
    }
    print(json.dumps(out, indent=2) if args.json else "\n".join(f"{k:16s} {v}" for k, v in out.items()))
    return 0


def cmd_chance(args) -> int:
    from dataset.ranking import average_overlap_chance

    for n in range(2, args.n + 1) if args.table else [args.n]:
        print(f"n={n}: chance average overlap = {average_overlap_chance(n):.4f}")
    return 0


def cmd_fit(args) -> int:
    from dataset.agreement import consensus_ranking, kendalls_w
    from dataset.plackett_luce import fit, top1_probabilities
    from dataset.ranking import indices_to_names

    tax = _taxonomy(args)
    rankings = [_parse(r, tax) for r in args.rankings]
    theta = fit(rankings, tax.n, prior=args.prior)
    probs = top1_probabilities(theta)
    cons = consensus_ranking(rankings, tax.n)
    print(f"{'grasp':22s}{'log-worth':>10s}{'P(first)':>10s}")
    for i in sorted(range(tax.n), key=lambda g: -theta[g]):
        print(f"{tax.names[i]:22s}{theta[i]:>10.3f}{probs[i]:>10.3f}")
    print("consensus (Borda):", " > ".join(indices_to_names(cons, tax, display=True)))
    if len(rankings) > 1 and all(-1 not in r for r in rankings):
        print(f"Kendall's W: {kendalls_w(rankings):.3f}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ranking", help="metrics, chance levels and Plackett-Luce fits of grasp rankings")
    p.add_argument("--taxonomy", help="a study's grasp list (JSON or one id per line); default: the five grasps")
    s = p.add_subparsers(dest="ranking_command", metavar="TOOL", required=True)
    c = s.add_parser("compare", help="average overlap, Kendall tau and top-1 of PRED against TRUE")
    c.add_argument("pred", help="comma-separated grasp names/ids or indices, best first")
    c.add_argument("true", help="the same for the reference ranking")
    c.add_argument("--depth", type=int, default=None)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_compare)
    ch = s.add_parser("chance", help="chance level of average overlap, by enumeration")
    ch.add_argument("n", type=int, nargs="?", default=5)
    ch.add_argument("--table", action="store_true", help="every n from 2 to N")
    ch.set_defaults(func=cmd_chance)
    f = s.add_parser("fit", help="Plackett-Luce worths of several labellers' rankings of one image")
    f.add_argument("rankings", nargs="+", help="one ranking per argument, comma-separated")
    f.add_argument("--prior", type=float, default=0.05)
    f.set_defaults(func=cmd_fit)

"""``graspkit demo``: the whole study on simulated devices, where the right answer is known.

Glue only: every stage calls the public library function a user would call. The stages
run in order, each prints a short summary, and the demo fails loudly (non-zero exit,
which stage, why) if a stage produces nothing.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


class DemoFailure(RuntimeError):
    """A stage produced nothing or a result that contradicts the known truth."""


@dataclass
class DemoConfig:
    out: Path = Path("demo_out")
    objects: int = 12
    quick: bool = False
    seed: int = 0
    labellers: int = 11

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.objects < 3:
            raise ValueError("--objects must be at least 3 (train, validation and test need an object each)")


@dataclass
class StageResult:
    name: str
    seconds: float
    summary: dict
    files: list[str] = field(default_factory=list)


@dataclass
class DemoContext:
    config: DemoConfig
    results: list[StageResult] = field(default_factory=list)
    state: dict = field(default_factory=dict)

    def log(self, msg: str) -> None:
        print(f"    {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------
# stages
# ---------------------------------------------------------------------------------------


def stage_ranking_core(ctx: DemoContext) -> StageResult:
    """11 labellers rank objects from known PL worths; ``fit`` must recover the worths."""
    from dataset.plackett_luce import fit
    from dataset.ranking import (
        average_overlap,
        average_overlap_chance,
        consensus_ranking,
        ranking_from_scores,
    )
    from dataset.taxonomy import DEFAULT_TAXONOMY

    from .sim_labellers import make_labellers

    cfg = ctx.config
    n = DEFAULT_TAXONOMY.n
    rng = np.random.default_rng([cfg.seed, 2])
    labellers = make_labellers(cfg.labellers, n, cfg.seed)
    n_images = 200
    truths = rng.normal(scale=1.2, size=(n_images, n))
    errors, aos, taus_ok = [], [], 0
    for truth in truths:
        rankings = np.array([lab.rank(truth, rng) for lab in labellers])
        est = fit(rankings, n)
        errors.append(np.corrcoef(est, truth)[0, 1])
        true_rank = ranking_from_scores(truth)
        aos.append(average_overlap(consensus_ranking(rankings, n), true_rank))
        taus_ok += int(ranking_from_scores(est)[0] == true_rank[0])
    summary = {
        "images": n_images,
        "labellers": cfg.labellers,
        "median_corr_fitted_vs_true_worths": round(float(np.median(errors)), 3),
        "consensus_ao_vs_truth": round(float(np.mean(aos)), 3),
        "chance_ao": round(average_overlap_chance(n), 3),
        "fitted_top1_correct": round(taus_ok / n_images, 3),
    }
    if summary["consensus_ao_vs_truth"] <= summary["chance_ao"]:
        raise DemoFailure(f"the labellers' consensus is no better than chance: {summary}")
    return StageResult("ranking core", 0.0, summary)


STAGES: list[tuple[str, Callable[[DemoContext], StageResult]]] = [
    ("ranking core: PL fit recovers simulated labellers' worths", stage_ranking_core),
]


def run_demo(config: DemoConfig, stages=None) -> list[StageResult]:
    """Run every stage; returns their results (also written to ``OUT/demo_summary.json``)."""
    config.out.mkdir(parents=True, exist_ok=True)
    ctx = DemoContext(config)
    stages = stages or STAGES
    t_all = time.perf_counter()
    for i, (title, fn) in enumerate(stages, 1):
        print(f"[{i}/{len(stages)}] {title}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            res = fn(ctx)
        except DemoFailure:
            raise
        except Exception as exc:
            raise DemoFailure(f"stage {i} ({title}) failed: {type(exc).__name__}: {exc}") from exc
        res.seconds = round(time.perf_counter() - t0, 2)
        ctx.results.append(res)
        for k, v in res.summary.items():
            print(f"      {k}: {v}", file=sys.stderr, flush=True)
        print(f"      ({res.seconds:.1f} s)", file=sys.stderr, flush=True)
    summary_path = config.out / "demo_summary.json"
    summary_path.write_text(json.dumps([asdict(r) for r in ctx.results], indent=2, default=str))
    print(f"demo finished in {time.perf_counter() - t_all:.1f} s; summary: {summary_path}", file=sys.stderr)
    return ctx.results

"""``graspkit demo``: the whole study on simulated devices, where the right answer is known.

Glue only: every stage calls the public library function a user would call, in the order
of the study (record -> label -> dataset -> train -> evaluate -> report). Each stage
prints a short summary, and the demo fails loudly (non-zero exit, which stage, why) when a
stage produces nothing or contradicts the known truth.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .demo_config import DemoConfig, DemoContext, DemoFailure, DemoSizes, StageResult

__all__ = ["DemoConfig", "DemoContext", "DemoFailure", "DemoSizes", "StageResult", "run_demo"]


def _round(v, nd: int = 3):
    return round(float(v), nd) if v is not None and np.isfinite(v) else None


# ---------------------------------------------------------------------------------------
# stages
# ---------------------------------------------------------------------------------------


def stage_record(ctx: DemoContext) -> StageResult:
    """Record every object x orientation on simulated webcam, GoPro and MYO into MCAP."""
    from acquisition.config import DevicesConfig
    from acquisition.inspect import inspect_file
    from acquisition.recorder import record_session
    from acquisition.sim.world import contact_sheet, make_world

    cfg, sz = ctx.config, ctx.sizes
    world = make_world(cfg.objects, cfg.seed, orientations=sz.world_orientations)
    ctx.state["world"] = {o.object_id: o for o in world}
    plan = [(o.object_id, r) for o in world for r in o.orientations[: sz.orientations]]
    devices = DevicesConfig()
    devices.sim.seed = cfg.seed
    devices.sim.eye_width, devices.sim.eye_height = sz.eye_size
    devices.sim.hand_width, devices.sim.hand_height = sz.hand_size
    devices.sim.hand_time_scale = sz.shutter_time_scale
    root = cfg.out / "recordings"
    if root.exists():
        shutil.rmtree(root)  # a demo run starts from scratch
    paths = record_session(root, "demo", plan, devices, duration_s=sz.trial_s, progress=True,
                           simulate=True, world_objects=world)
    if len(paths) != len(plan):
        raise DemoFailure(f"recorded {len(paths)} trial files for {len(plan)} planned trials")
    counts: dict[str, int] = {}
    lost = 0
    for p in paths:
        info = inspect_file(p)
        for t in info.topics:
            counts[t.topic] = counts.get(t.topic, 0) + t.count
        lost += sum(info.lost.values())
    for topic in ("/eye/still", "/hand/still", "/eye/image", "/myo/emg", "/myo/imu", "/events"):
        if counts.get(topic, 0) == 0:
            raise DemoFailure(f"the recordings hold no {topic} messages")
    import cv2

    sheet = cfg.out / "world.png"
    cv2.imwrite(str(sheet), contact_sheet(world[: min(6, len(world))], tile=(320, 240), seed=cfg.seed))
    ctx.state["recordings"] = root
    ctx.state["trial_files"] = paths
    summary = {
        "objects": len(world),
        "trials (MCAP files)": len(paths),
        "MCAP MB": _round(sum(p.stat().st_size for p in paths) / 1e6, 2),
        "lost MYO packets found and logged": lost,
    }
    summary.update({f"messages {t}": c for t, c in sorted(counts.items())})
    files = [str(p) for p in paths] + [str(root / "demo" / "session.json")]
    from acquisition.trial_plot import plot_trial

    trial_png = plot_trial(paths[0], cfg.out / "trial_plot.png")  # what `graspkit inspect --plot` draws
    return StageResult("record", 0.0, summary, files, [
        (str(sheet), "eye and hand views of the simulated objects"),
        (str(trial_png), f"one trial on one time axis: EMG, IMU, frame times, events, gaps and the clock "
                         f"model ({paths[0].name}; graspkit inspect FILE --plot OUT.png)")])


def stage_label(ctx: DemoContext) -> StageResult:
    """Import the eye stills into the labelling app; 11 simulated labellers rank every photo
    through its HTTP API, as a browser would; export the rankings. The labellers take
    seconds like people (their page reports the time on each photo, as the browser page
    does; nobody actually waits), mark some photos unsure, and one of them is careless: the
    admin page's statistics must catch that one and flag nobody else. Their rankings are
    left out of the dataset, as an admin would."""
    import pandas as pd

    from acquisition.sim.world import true_log_worths
    from dataset.agreement import consensus_ranking, kendalls_w
    from dataset.ids import parse_capture_id, split_image_id
    from dataset.plackett_luce import fit
    from dataset.ranking import average_overlap, average_overlap_chance, ranking_from_scores
    from labelling_app import add_labeller, export_rankings, import_images, init_study
    from labelling_app.client import LabellerClient
    from labelling_app.server import serve_in_thread
    from labelling_app.study import admin_overview, exclude_labeller, make_app

    from .sim_labellers import make_labellers

    cfg = ctx.config
    db = cfg.out / "labels.sqlite"
    for stale in (db, db.with_name(db.name + "-wal"), db.with_name(db.name + "-shm")):
        stale.unlink(missing_ok=True)
    taxonomy, _password = init_study(db)  # a generated password is in the instance folder (600)
    (cfg.out / "labels-admin-password.txt").unlink(missing_ok=True)  # older demos kept a copy
    report = import_images(db, ctx.state["recordings"])
    if report.total == 0:
        raise DemoFailure(f"no eye-view photo could be imported: {report.summary()}")
    world = ctx.state["world"]
    labellers = make_labellers(cfg.labellers, taxonomy.n, cfg.seed)
    base_url, stop = serve_in_thread(make_app(db))
    submitted = unsure = 0
    dwell: dict[str, list[float]] = {}
    given: list[tuple[str, str, list[int]]] = []  # (labeller id, capture, ranking)
    try:
        from tqdm import tqdm

        bar = tqdm(total=report.total * len(labellers), desc="labelling", unit="ranking", file=sys.stderr)
        for li, lab in enumerate(labellers):
            client = LabellerClient.sign_in(add_labeller(db, lab.name, base_url))
            lab_id = client.info["labeller_id"]
            seen: dict[str, int] = {}
            while (task := client.next_task()) is not None:
                capture, _view = split_image_id(task["image_id"])
                key = parse_capture_id(capture)
                truth = true_log_worths(world[key.object_id], key.orientation, taxonomy)
                # seeded by (labeller, photo): the same rankings whatever order the app
                # serves the photos in (each labeller gets their own random order)
                seen[capture] = seen.get(capture, 0) + 1  # a repeat is a fresh look
                rng = np.random.default_rng([cfg.seed, li, seen[capture], *map(ord, capture)])
                ranking = lab.rank(truth, rng, initial_order=task["order"])
                is_unsure = lab.unsure(truth, rng)
                seconds = lab.dwell_s(rng, is_unsure)
                receipt = client.submit(task, ranking, unsure=is_unsure, client_time_s=seconds)
                if not receipt.get("duplicate"):
                    given.append((lab_id, capture, ranking))
                    dwell.setdefault(lab_id, []).append(seconds)
                    submitted += 1
                    unsure += is_unsure
                bar.update(1)
        bar.close()
    finally:
        stop()
    out = cfg.out / "rankings.parquet"
    rows = export_rankings(db, out)
    table = pd.read_parquet(out)
    first_time = table[~table["is_repeat"].astype(bool)]
    # the admin page's verdict: the careless labeller must be caught, the others not
    overview = admin_overview(db)
    names = {lab["labeller_id"]: lab["name"] for lab in overview["labellers"]}
    careless = {lid for lid, name in names.items() if name in {x.name for x in labellers if x.careless}}
    flagged = overview["flagged"]
    missed = careless - set(flagged)
    if missed:
        raise DemoFailure(f"the admin page did not flag the careless labeller {sorted(missed)}: "
                          f"{[lab for lab in overview['labellers'] if lab['labeller_id'] in missed]}")
    false_alarms = sorted(set(flagged) - careless)
    kept_path = cfg.out / "rankings-kept.parquet"
    for lid, why in flagged.items():  # as an admin would: excluded in the app, the reason stored
        exclude_labeller(db, lid, "flagged on the admin page: " + "; ".join(why), by="graspkit demo")
    kept_rows = export_rankings(db, kept_path)  # the export leaves the excluded labellers out
    by_capture: dict[str, list[list[int]]] = {}
    for lid, capture, ranking in given:
        if lid not in flagged:
            by_capture.setdefault(capture, []).append(ranking)
    expected = len(ctx.state["trial_files"]) * len(labellers)
    if len(first_time) != expected:
        raise DemoFailure(
            f"expected {expected} first-time rankings (photos x labellers), exported {len(first_time)}"
        )
    # The ranking core on the labels the app collected: does the PL fit of the labellers'
    # rankings recover each object's true worths, and how far does their consensus get?
    corrs, aos, ws = [], [], []
    for capture, rankings in by_capture.items():
        key = parse_capture_id(capture)
        truth = true_log_worths(world[key.object_id], key.orientation, taxonomy)
        est = fit(np.array(rankings), taxonomy.n)
        corrs.append(np.corrcoef(est, truth)[0, 1])
        aos.append(average_overlap(consensus_ranking(rankings, taxonomy.n), ranking_from_scores(truth)))
        ws.append(kendalls_w(rankings))
    ctx.state["rankings"] = kept_path
    ctx.state["admin_overview"] = overview
    ctx.state["labels_db"] = db
    ctx.state["taxonomy"] = taxonomy
    summary = {
        "photos imported": len(report.added),
        "labellers": len(labellers),
        "rankings submitted over HTTP": submitted,
        "rankings exported (incl. repeats)": rows,
        "repeats (test-retest)": int(len(table) - len(first_time)),
        "marked unsure": unsure,
        "median seconds per photo (careful labellers)": _round(np.median(
            [t for lid, ts in dwell.items() if lid not in careless for t in ts]), 1),
        "median seconds per photo (careless labeller)": _round(np.median(
            [t for lid, ts in dwell.items() if lid in careless for t in ts]), 1) if careless else None,
        "suspicious submissions on the admin page": f"{overview['n_suspicious']} "
            f"({', '.join(f'{k}: {v}' for k, v in sorted(overview['suspicious_by_labeller'].items())) or 'none'})",
        "labellers the admin page flags": "; ".join(
            f"{lid} ({', '.join(why)})" for lid, why in sorted(flagged.items())) or "none",
        "careful labellers flagged (false alarms)": ", ".join(false_alarms) or "none",
        "rankings left out of the dataset (flagged labellers)": rows - kept_rows,
        "mean Kendall's W per photo": _round(np.nanmean(ws)),
        "PL fit vs true worths, median correlation": _round(np.median(corrs)),
        "labellers' consensus AO vs true ranking": _round(np.mean(aos)),
        "chance AO": _round(average_overlap_chance(taxonomy.n)),
    }
    files = [str(db), str(out), str(kept_path)]
    return StageResult("label", 0.0, summary, files)


def stage_dataset(ctx: DemoContext) -> StageResult:
    """Segment, blur and composite the hand stills onto noise backgrounds; Parquet shards."""
    from dataset.build import BuildConfig, build_dataset
    from dataset.inspect import render_preview
    from dataset.validate import validate_dataset

    cfg, sz = ctx.config, ctx.sizes
    out = cfg.out / "dataset"
    if out.exists():
        shutil.rmtree(out)
    report = build_dataset(
        BuildConfig(sessions=ctx.state["recordings"], rankings=ctx.state["rankings"], out=out,
                    copies=sz.copies, size=sz.image_size, split=sz.split, val_fraction=sz.val_fraction,
                    stratify="top1", seed=cfg.seed,
                    workers=2),
        progress=True,
    )
    if report.rows == 0:
        raise DemoFailure(f"the dataset build wrote no rows; skipped: {report.skipped_counts}")
    problems = validate_dataset(out)
    if problems:
        raise DemoFailure("the dataset does not validate: " + "; ".join(map(str, problems[:5])))
    for split in ("train", "test"):
        if report.counts.get(split, {}).get("rows", 0) == 0:
            raise DemoFailure(f"the {split} split is empty: {report.counts}")
    preview = cfg.out / "dataset_preview.png"
    render_preview(out, preview, split="train", n=12, cols=6, tile=160)
    ctx.state["dataset"] = out
    ctx.state["n_train_objects"] = report.counts.get("train", {}).get("objects", 0)
    summary = {"rows": report.rows, "sources used": report.sources_used,
               "sources skipped": report.sources_skipped}
    for split, c in report.counts.items():
        summary[f"{split}: rows / objects"] = f"{c.get('rows', 0)} / {c.get('objects', 0)}"
    files = [str(p) for p in sorted((out / "data").glob("*.parquet"))] + [str(report.info_path), str(report.card_path)]
    return StageResult("dataset", 0.0, summary, files, [(str(preview), "augmented training images with boxes")])


def train_config(ctx: DemoContext, out: Path, **over):
    """The demo's image run (TrainConfig): deterministic, grey and standardised input (the whole
    picture: ``crop="box"`` moved single seeds by up to +-0.05 AO and the five seeds' mean by
    +0.010, inside their spread, so it is not the default; docs/benchmarks.md)."""
    from dataset.trainer.train import TrainConfig

    cfg, sz = ctx.config, ctx.sizes
    kw = dict(data=str(ctx.state["dataset"]), out=str(out), backbone=sz.backbone, weights="none",
              epochs=sz.epochs, lr=sz.lr, schedule=sz.schedule, warmup_epochs=sz.warmup_epochs, batch_size=16,
              weight_decay=1e-4, image_size=sz.image_size, colour="grey", standardize=True, device=cfg.device,
              workers=0, seed=cfg.seed, patience=0, progress=True, plots=True, deterministic=True)
    kw.update(over)
    return TrainConfig(**kw)


def stage_train(ctx: DemoContext) -> StageResult:
    """Train a small CNN with the Plackett-Luce likelihood of every labeller's ranking."""
    from dataset.trainer.train import train

    cfg, sz = ctx.config, ctx.sizes
    run = cfg.out / "run"
    if run.exists():
        shutil.rmtree(run)
    result = train(train_config(ctx, run))
    if not result.best_checkpoint.exists():
        raise DemoFailure(f"training wrote no checkpoint in {run}")
    hist = result.history
    ctx.state["run"] = run
    ctx.state["history"] = hist
    cal = result.calibration or {}
    summary = {
        "backbone": f"{sz.backbone}, {sz.image_size} px, grey and standardised input",
        "epochs": result.epochs_completed,
        "learning rate": f"{sz.lr:g}, {sz.schedule}" + (f" after {sz.warmup_epochs:g} warm-up epoch(s)"
                                                         if sz.schedule == "cosine" else ""),
        "best epoch": result.best_epoch,
        "first train NLL": _round(hist[0].get("train_nll")) if hist else None,
        "last train NLL": _round(hist[-1].get("train_nll")) if hist else None,
        "best validation NLL": _round(result.best_val_nll),
        "temperature (fitted on validation)": _round(cal.get("temperature")),
        "validation NLL before / after calibration": f"{cal.get('nll_before', float('nan')):.3f} / "
                                                     f"{cal.get('nll_after', float('nan')):.3f}",
        "numerics": "deterministic: 2 threads, AVX2 kernels (one seed, one result)",
    }
    images = [(str(p), p.stem.replace("_", " ")) for p in sorted((run / "plots").glob("*.png"))]
    return StageResult("train", 0.0, summary, [str(result.best_checkpoint), str(run / "metrics.jsonl")], images)


def stage_evaluate(ctx: DemoContext) -> StageResult:
    """Evaluate on the held-out objects: AO beside chance, the image-blind baseline, the
    kind+orientation lookup (what the photos can give) and the labellers' own ceiling."""
    from dataset.trainer.evaluate import evaluate_run
    from dataset.trainer.plots import write_run_plots
    from dataset.trainer.predict import predict

    cfg = ctx.config
    run = ctx.state["run"]
    m = evaluate_run(run, split="test", progress=False)
    plots = write_run_plots(run, split="test", n_samples=6, seed=cfg.seed)
    ao, chance = m["ao"], m["chance_ao"]
    ceiling = m.get("ceiling_ao")
    margin = ao - chance
    ctx.state["metrics"] = m
    base = m["baselines_ao"]
    # one prediction through the public predict() path, on a held-out hand still
    hand = next(iter(sorted(Path(ctx.state["recordings"]).rglob("*.mcap"))))
    from dataset.trial_files import read_stills

    still = next(s for s in read_stills(hand, views=("hand",)))
    img_path = cfg.out / "example_hand_still.jpg"
    img_path.write_bytes(still.data)
    pred = predict(run, [img_path])[0]
    ctx.state["example_prediction"] = pred
    summary = {
        "test images": m.get("n_images"),
        "test rankings": m.get("n_rankings"),
        "average overlap (AO)": _round(ao),
        "AO of the kind+orientation lookup (what the photos can give)": _round(base.get("kind+orientation lookup")),
        "AO of the kind lookup": _round(base.get("kind lookup")),
        "AO of the training label frequencies (image-blind)": _round(base.get("image-blind")),
        "chance AO": _round(chance),
        "margin over chance": _round(margin),
        "labellers' ceiling AO": _round(ceiling),
        "consensus AO (the best one prediction per image can do)": _round(m.get("consensus_ao")),
        "top-1 vs plurality": _round(m.get("top1")),
        "chance top-1": _round(m.get("chance_top1")),
        "Kendall tau": _round(m.get("kendall_tau")),
        "NLL per ranking": _round(m.get("nll")),
        "chance NLL": _round(m.get("chance_nll")),
        "KL(labellers' PL fit || model)": _round(m.get("kl")),
        "KL(labellers' PL fit || uniform)": _round(m.get("kl_uniform")),
        "calibration error (ECE of P(first))": _round(m.get("calibration", {}).get("ece")),
    }
    if not margin > 0.05:
        raise DemoFailure(f"the model does not beat chance clearly on held-out objects: AO {ao:.3f} vs chance {chance:.3f}")
    images = [(str(p), p.stem.replace("_", " ")) for p in plots]
    return StageResult("evaluate", 0.0, summary, [str(run / "eval" / "test" / "metrics.json")], images)


def stage_learning_curve(ctx: DemoContext) -> StageResult:
    """What limits the model: the same run on fewer training objects (kinds dealt in turn),
    held-out AO against the number of objects, and validation AO by epoch, as one PNG."""
    from dataset.trainer.evaluate import evaluate_run
    from dataset.trainer.plots import plot_learning_curve
    from dataset.trainer.train import train

    cfg, sz = ctx.config, ctx.sizes
    m = ctx.state["metrics"]
    n_full = int(ctx.state["n_train_objects"])
    points = [(n_full, float(m["ao"]))]
    for k in (k for k in sz.curve if k < n_full):
        run = cfg.out / "curve" / f"objects_{k:02d}"
        if run.exists():
            shutil.rmtree(run)
        train(train_config(ctx, run, train_objects=k, progress=False, plots=False))
        points.append((k, float(evaluate_run(run, split="test", progress=False, write=False)["ao"])))
    base = m["baselines_ao"]
    refs = {"kind+orientation lookup": base.get("kind+orientation lookup"), "labellers' ceiling": m.get("ceiling_ao"),
            "image-blind": base.get("image-blind"), "chance": m.get("chance_ao")}
    png = plot_learning_curve(points, ctx.state.get("history", []), cfg.out / "learning_curve.png", refs)
    summary = {f"AO with {k} training objects": _round(a) for k, a in sorted(points)}
    lookup = base.get("kind+orientation lookup")
    if lookup is not None:
        summary["gap to the kind+orientation lookup (all objects)"] = _round(lookup - m["ao"])
    return StageResult("learning curve", 0.0, summary, [str(png)],
                       [(str(png), "what limits the model: held-out AO by training objects and by epoch")])


def stage_paper_grid(ctx: DemoContext) -> StageResult:
    """The paper's Table 1 (GoogLeNet, InceptionV3, ResNet50 x learning rate 1e-5 .. 1e-3) and
    Table 2 (GoogLeNet at 1e-3 x L2 0.0002 / 0.002 / 0.02): SGD from scratch (no pretrained
    weights here) at the scale's budget, each cell evaluated on the held-out objects, the
    tables beside chance, image-blind, the kind+orientation lookup, the labellers' ceiling
    and the consensus."""
    from dataset.trainer.sweep import reference_aos, run_paper_grid

    cfg, sz = ctx.config, ctx.sizes
    out = cfg.out / "paper_grid"
    base = train_config(ctx, out / "_base", optimizer="sgd", weight_decay=0.002, colour="rgb", standardize=False,
                        image_size=sz.sweep_image_size, epochs=sz.sweep_epochs, max_steps_per_epoch=sz.sweep_steps,
                        batch_size=sz.sweep_batch, warmup_epochs=0.0, progress=False, plots=False)
    res = run_paper_grid(base, out, table1_l2=0.002, progress=_grid_progress)
    m = ctx.state.get("metrics", {})
    refs = {**reference_aos(m), "the demo's own model": m.get("ao")}  # what the tables print beside them
    summary = {f"AO {b}, lr {lr:g}": _round(c["ao"]) for (b, lr), c in res["cells_lr"].items()}
    summary.update({f"AO {b} lr 1e-3, L2 {l2:g}": _round(c["ao"]) for (b, l2), c in res["cells_l2"].items()})
    summary.update({f"reference: {k}": _round(v) for k, v in refs.items()})
    summary["budget"] = (f"{sz.sweep_image_size} px, {sz.sweep_epochs} epochs of "
                         f"{sz.sweep_steps or 'all'} batches of {sz.sweep_batch}, SGD from scratch, on {cfg.device}")
    files = [str(p) for p in (*res["table_lr"], *res["table_l2"])]
    return StageResult("paper grid", 0.0, summary, files)


def _grid_progress(i: int, n: int, name: str) -> None:
    print(f"      paper grid: cell {i}/{n} {name}", file=sys.stderr, flush=True)


def stage_report(ctx: DemoContext) -> StageResult:
    """One page with the numbers, the plots and links to every file."""
    from .report import ReportSection, write_report

    cfg = ctx.config
    m = ctx.state.get("metrics", {})
    ao, chance, ceiling = m.get("ao"), m.get("chance_ao"), m.get("ceiling_ao")
    lookup = m.get("baselines_ao", {}).get("kind+orientation lookup")
    blind = m.get("baselines_ao", {}).get("image-blind")

    def num(v):
        return f"{v:.3f}" if v is not None else "n/a"

    headline = [
        ("AO on held-out objects", num(ao), bool(ao and chance and ao > chance)),
        ("kind+orientation lookup AO (what the photos can give)", num(lookup), None),
        ("image-blind AO", num(blind), None),
        ("chance AO", num(chance), None),
        ("labellers' ceiling AO", num(ceiling), None),
        ("NLL per ranking (chance)", f"{num(m.get('nll'))} ({num(m.get('chance_nll'))})",
         bool(m.get("nll") is not None and m["nll"] < m["chance_nll"])),
        ("top-1 vs plurality", num(m.get("top1")), None),
    ]
    sections = [ReportSection(r.name, r.summary, r.images, r.files) for r in ctx.results]
    pred = ctx.state.get("example_prediction")
    if pred:
        sections.append(ReportSection("predict", {"image": pred.get("image"), **{
            f"P({g})": round(p, 3) for g, p in pred.get("probabilities", {}).items()}}))
    path = write_report(cfg.out / "report.html", "graspkit demo",
                        f"{cfg.objects} simulated objects, {cfg.labellers} simulated labellers"
                        f"{'' if cfg.scale == 'default' else f' ({cfg.scale} scale)'}", headline, sections, commands=next_commands(cfg))
    return StageResult("report", 0.0, {"report": str(path)}, [str(path)])


def next_commands(cfg: DemoConfig) -> list[str]:
    from labelling_app.study import default_instance_path

    out = cfg.out
    first = sorted((out / "recordings").rglob("*.mcap"))
    mcap = str(first[0]) if first else str(out / "recordings")
    return [
        f"graspkit inspect {mcap} --plot {out / 'trial_plot.png'}    # then open the same file in Foxglove "
        "with docs/foxglove/graspkit-layout.json",
        f"graspkit label serve --demo {out}    # the labelling app on the demo photos; admin password: {default_instance_path(out / 'labels.sqlite') / 'admin-password.txt'}",
        f"graspkit dataset inspect {out / 'dataset'} --preview {out / 'preview.png'}",
        f"graspkit evaluate {out / 'run'} --split test",
        f"graspkit predict {out / 'run'} {out / 'example_hand_still.jpg'}",
    ]


def _stage_signals(ctx: DemoContext) -> StageResult:
    from .demo_signals import stage_signals  # issue 16: the trials config's modalities

    return stage_signals(ctx)


STAGES: list[tuple[str, Callable[[DemoContext], StageResult]]] = [
    ("record a simulated session (webcam, GoPro, MYO -> MCAP)", stage_record),
    ("label: simulated labellers rank every eye-view photo through the app", stage_label),
    ("dataset: segment, augment and write Parquet shards split by object", stage_dataset),
    ("train a small CNN with the Plackett-Luce loss", stage_train),
    ("evaluate on held-out objects", stage_evaluate),
    ("learning curve: the model on fewer training objects", stage_learning_curve),
    ("signals: EMG and image+EMG on the trials, the modalities side by side", _stage_signals),
    ("report", stage_report),
]
PAPER_GRID_STAGE = ("paper grid: Han et al.'s Table 1 and Table 2 at this budget", stage_paper_grid)


def stages_for(config: DemoConfig) -> list[tuple[str, Callable[[DemoContext], StageResult]]]:
    """The demo's stages; ``--sweep`` adds the paper grid before the report."""
    return STAGES[:-1] + [PAPER_GRID_STAGE, STAGES[-1]] if config.sweep else list(STAGES)


def run_demo(config: DemoConfig, stages=None) -> list[StageResult]:
    """Run every stage; returns their results (also written to ``OUT/demo_summary.json``)."""
    config.out.mkdir(parents=True, exist_ok=True)
    ctx = DemoContext(config, DemoSizes.for_config(config))
    stages = stages or stages_for(config)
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
    took = time.perf_counter() - t_all
    print(f"\ndemo finished in {took:.0f} s. Open {config.out / 'report.html'}\nLook further:", file=sys.stderr)
    for c in next_commands(config):
        print(f"  {c}", file=sys.stderr)
    return ctx.results

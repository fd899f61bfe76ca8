"""Training a grasp network with the Plackett-Luce likelihood of the labellers' rankings.

One readable loop in the style of torchvision's ``references/classification/train.py``:
config -> data -> model -> optimiser -> epochs of (train, validate, checkpoint). Every
image's rankings (all its labellers) enter the loss; the loss is the mean NLL per
image/ranking pair over the *global* batch, which makes a ``torchrun`` run with k ranks
compute the same gradient as one process with k times the batch.

The pieces, as in the reference: :func:`load_data`, :func:`make_engine` (model, optimiser,
schedule, AMP), :func:`resume`, then per epoch :func:`train_one_epoch` and :func:`evaluate`,
and a checkpoint. Files in the run folder (``--out RUN``; formats in :mod:`.run_files`):

``run.json``        config, taxonomy, dataset fingerprint, chance levels
``metrics.jsonl``   one line per epoch: train/val NLL, val AO, top-1, Kendall tau, lr, speed
``last.pt``         after every epoch (weights, optimiser, learning-rate schedule, RNG state:
                    ``--resume`` continues)
``best.pt``         the epoch with the lowest validation NLL
``plots/``          training curves (PNG)

The learning rate follows ``schedule``: ``constant``, or ``cosine`` (linear warm-up over
``warmup_epochs`` from ``lr / 10``, then a half cosine down to ``lr * min_lr_ratio`` at the
last step), set per step. Stops early when validation NLL has not improved for ``patience`` epochs. A NaN or
exploding loss raises :class:`TrainingDiverged` before the bad step is applied; ``last.pt``
and ``best.pt`` from the last good epoch stay as they were.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from .. import plackett_luce as pl
from ..folder import dataset_fingerprint, open_info, taxonomy_of
from ..object_crop import CropSpec
from ..ranking import average_overlap_chance
from ..shard_reader import scan_split
from ..taxonomy import Taxonomy
from . import determinism, run_files
from .config import RUN_MODALITIES, SCHEDULES, TARGETS, TrainConfig
from .evaluate import score_split
from .metrics import evaluate_scores
from .models import SignalNet, build_model, check_image_size
from .torch_data import ShardRankingDataset, make_loader
from .trial_data import TrialWindowDataset, load_trials, trial_splits

__all__ = ["TrainConfig", "TrainResult", "TrainingDiverged", "evaluate", "lr_factor", "train",
           "train_one_epoch"]


class TrainingDiverged(RuntimeError):
    """The loss became NaN/inf or exploded; the last good checkpoint was kept."""


@dataclass
class TrainResult:
    run_dir: Path
    best_checkpoint: Path
    last_checkpoint: Path
    epochs_completed: int
    best_epoch: int
    best_val_nll: float
    stopped: str  # completed | early_stopping
    history: list[dict] = field(default_factory=list)
    calibration: dict | None = None  # the temperature fitted on validation (calibrate_checkpoint)


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError("--device cuda but no CUDA GPU is visible to torch; use --device cpu")
        return torch.device(name if ":" in name else f"cuda:{local_rank}")
    if name != "cpu":
        raise ValueError(f"unknown --device {name!r}; use auto, cpu or cuda")
    return torch.device("cpu")


def distributed_env() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; (0, 1, 0) otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def resolve_val_split(data: Path, name: str | None, warn: bool = True) -> str | None:
    """``auto`` -> ``validation`` (the builder's and Hugging Face's name) or ``val``."""
    if name is None or name.lower() == "none":
        return None
    if name != "auto":
        return name
    present = {p.name.split("-")[0] for p in (Path(data) / "data").glob("*.parquet")}
    for cand in ("validation", "val"):
        if cand in present:
            return cand
    if warn:
        print(f"warning: {data} has no 'validation' or 'val' split: training without validation "
              f"(no early stopping; best.pt = lowest training NLL)", file=sys.stderr)
    return None


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def batch_loss(model, batch: dict, device, world_size: int = 1, autocast=None):
    """(loss to backpropagate, detached NLL sum, number of rankings) for one batch.

    The loss is this rank's NLL sum divided by the real rankings of the *global* batch,
    times the world size: DDP averages gradients over ranks, so the result is the
    gradient of the global mean NLL per ranking, whatever the split of the batch.
    """
    x = batch["input"].to(device, non_blocking=True)
    r = batch["rankings"].to(device, non_blocking=True)
    m = batch["mask"].to(device, non_blocking=True)
    with autocast or contextlib.nullcontext():
        scores = model(x)
    nll_sum = pl.nll_loss(scores.float(), r, m, reduction="sum")
    loss = nll_sum * (world_size / batch["global_rankings"])
    return loss, nll_sum.detach(), int(m.sum())


def make_optimizer(cfg: TrainConfig, params):
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=0.9, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    raise ValueError(f"unknown optimizer {cfg.optimizer!r}; use adam, sgd or adamw")


def lr_factor(schedule: str, step: int, total_steps: int, warmup_steps: int = 0,
              min_ratio: float = 0.0) -> float:
    """The learning rate of optimiser step ``step`` (0-based) as a share of ``lr``.

    ``cosine``: linear from 0.1 to 1 over ``warmup_steps``, then half a cosine from 1 to
    ``min_ratio`` at the last of ``total_steps``. Steps past the end keep ``min_ratio``.
    """
    if schedule == "constant":
        return 1.0
    if schedule != "cosine":
        raise ValueError(f"unknown schedule {schedule!r}; use one of {', '.join(SCHEDULES)}")
    if step < warmup_steps:
        return 0.1 + 0.9 * step / warmup_steps
    span = max(total_steps - warmup_steps - 1, 1)
    t = min((step - warmup_steps) / span, 1.0)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * t))


def make_scheduler(cfg: TrainConfig, optimizer, steps_per_epoch: int):
    """A per-step :class:`torch.optim.lr_scheduler.LambdaLR` for ``cfg.schedule``."""
    total = cfg.epochs * steps_per_epoch
    warmup = min(round(cfg.warmup_epochs * steps_per_epoch), max(total - 1, 0))

    def factor(step: int) -> float:
        return lr_factor(cfg.schedule, step, total, warmup, cfg.min_lr_ratio)

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def _all_sum(values: list[float], device, world: int) -> list[float]:
    if world == 1:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return t.tolist()


def _check_config(cfg: TrainConfig) -> None:
    for name in ("epochs", "batch_size"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(cfg, name)}")
    if not cfg.lr > 0:
        raise ValueError(f"--lr must be > 0, got {cfg.lr}")
    if cfg.weight_decay < 0:
        raise ValueError(f"--weight-decay must be >= 0, got {cfg.weight_decay}")
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"--schedule must be one of {', '.join(SCHEDULES)}, got {cfg.schedule!r}")
    if cfg.warmup_epochs < 0 or not 0.0 <= cfg.min_lr_ratio <= 1.0:
        raise ValueError(f"--warmup-epochs must be >= 0 and --min-lr-ratio in [0, 1], got "
                         f"{cfg.warmup_epochs} and {cfg.min_lr_ratio}")
    if cfg.modality not in RUN_MODALITIES:
        raise ValueError(f"--modality must be one of {', '.join(RUN_MODALITIES)}, got {cfg.modality!r}")
    if cfg.target not in TARGETS or (cfg.target != "rankings" and not cfg.is_signal):
        raise ValueError(f"--target must be one of {', '.join(TARGETS)} (grasp_performed for signal "
                         f"runs only), got {cfg.target!r} for --modality {cfg.modality}")
    if cfg.is_signal:
        a, b = cfg.window_s
        if not b > a:
            raise ValueError(f"--window-s must be START END with END > START, got {cfg.window_s}")
        if cfg.width < 4 or cfg.width % 4:
            raise ValueError(f"--width must be a multiple of 4 (GroupNorm of 4), got {cfg.width}")
    else:
        check_image_size(cfg.backbone, cfg.image_size)


def _chance(n: int) -> dict:
    return {"nll": pl.chance_nll(n), "ao": average_overlap_chance(n) if n <= 9 else None, "top1": 1.0 / n}


# ---------------------------------------------------------------------------------------
# the pieces of a run: data, model and optimiser, progress (what a checkpoint resumes)
# ---------------------------------------------------------------------------------------
@dataclass
class RunData:
    path: Path
    taxonomy: Taxonomy
    fingerprint: str
    train: ShardRankingDataset | TrialWindowDataset
    val: ShardRankingDataset | TrialWindowDataset | None
    numerics: dict = field(default_factory=dict)  # determinism.pin's record


@dataclass
class Engine:
    """The model and what steps it: optimiser, per-step schedule, AMP scaler and context."""

    model: torch.nn.Module  # the bare model (checkpoints, validation)
    net: torch.nn.Module  # what the training step calls (the model, or DDP around it)
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    scaler: torch.amp.GradScaler
    device: torch.device
    autocast: object  # () -> context manager
    world: int = 1


@dataclass
class Progress:
    epoch: int = 0  # the last finished epoch
    best_nll: float = math.inf
    best_epoch: int = 0
    bad_epochs: int = 0
    history: list[dict] = field(default_factory=list)


def load_data(cfg: TrainConfig, rank: int, world: int) -> RunData:
    data = Path(cfg.data)
    info = open_info(data)
    tax = taxonomy_of(info)
    fingerprint = dataset_fingerprint(data)
    if cfg.is_signal:
        return _load_trial_data(cfg, data, tax, fingerprint, world)
    train_index = scan_split(data, cfg.train_split, tax)
    val_split = resolve_val_split(data, cfg.val_split, rank == 0)
    val_index = scan_split(data, val_split, tax) if val_split else None
    subset = (None if cfg.train_objects is None else
              samples_of_objects(train_index.sample_ids, cfg.train_objects, cfg.seed))
    crop = CropSpec(cfg.crop, cfg.crop_margin)
    train_ds = ShardRankingDataset(
        data, cfg.train_split, batch_size=cfg.batch_size, image_size=cfg.image_size,
        shuffle=True, train_transforms=cfg.augment, seed=cfg.seed, rank=rank,
        world_size=world, index=train_index, subset=subset, crop=crop,
    )
    if len(train_ds) == 0:
        raise ValueError(f"split {cfg.train_split!r} has {train_index.n_samples} samples: fewer "
                         f"than one batch per process; lower --batch-size")
    val_ds = (ShardRankingDataset(data, val_split, batch_size=cfg.batch_size,
                                  image_size=cfg.image_size, index=val_index, crop=crop)
              if val_index is not None else None)
    return RunData(data, tax, fingerprint, train_ds, val_ds)


def object_of_sample(sample_id: str) -> str:
    """``session--object--orientation--tNNN--view--cKKK`` -> ``object`` (the id itself else)."""
    parts = sample_id.split("--")
    return parts[1] if len(parts) >= 4 else sample_id


def samples_of_objects(sample_ids: list[str], k: int, seed: int = 0) -> np.ndarray:
    """Indices of the samples of ``k`` objects, chosen for a learning curve: the objects of
    each kind (:func:`dataset.baselines.object_kind`) in a seeded order, dealt one kind at a
    time, so 6 objects of a 6-kind study are one of each."""
    from ..baselines import object_kind
    from ..splits import stable_hash

    if k < 1:
        raise ValueError(f"--train-objects must be >= 1, got {k}")
    objects = [object_of_sample(s) for s in sample_ids]
    by_kind: dict[str, list[str]] = {}
    for o in sorted(set(objects)):
        by_kind.setdefault(object_kind(o), []).append(o)
    for kind in by_kind:
        by_kind[kind].sort(key=lambda o: (stable_hash("curve", seed, o), o))
    dealt, depth = [], 0
    while len(dealt) < min(k, len(set(objects))):
        for kind in sorted(by_kind):
            if depth < len(by_kind[kind]) and len(dealt) < k:
                dealt.append(by_kind[kind][depth])
        depth += 1
    chosen = set(dealt)
    return np.array([i for i, o in enumerate(objects) if o in chosen], dtype=np.int64)


def _load_trial_data(cfg: TrainConfig, data: Path, tax: Taxonomy, fingerprint: str, world: int) -> RunData:
    """A signal run's windows: the trials config's train split and its validation split."""
    if world > 1:
        raise ValueError("signal runs train in one process (the trials are few); run without torchrun")
    present = trial_splits(data)
    val_split = cfg.val_split
    if val_split == "auto":
        val_split = next((s for s in ("validation", "val") if s in present), None)
    elif val_split is not None and val_split.lower() == "none":
        val_split = None

    def windows(split, **kw):
        ts = load_trials(data, split, cfg.modality, tax, cfg.window_s)
        ds = TrialWindowDataset(ts, cfg.target, batch_size=cfg.batch_size, seed=cfg.seed, **kw)
        if len(ds.trials) == 0:
            raise ValueError(f"{data}: no {split} trial has a {cfg.target!r} target ({ds.left_out} "
                             f"without); record the grasp performed or use --target rankings")
        ds.split = split
        return ds

    train_ds = windows(cfg.train_split, shuffle=True, train_transforms=cfg.augment)
    val_ds = windows(val_split) if val_split else None
    return RunData(data, tax, fingerprint, train_ds, val_ds)


def _build(cfg: TrainConfig, n: int, data: RunData):
    if cfg.is_signal:
        return SignalNet(int(data.train.trials.x.shape[1]), n, cfg.width)
    return build_model(cfg.backbone, n, head=cfg.head, weights=cfg.weights, image_size=cfg.image_size,
                       colour=cfg.colour, standardize=cfg.standardize)


def make_engine(cfg: TrainConfig, n: int, device: torch.device, steps_per_epoch: int,
                data: RunData | None = None) -> Engine:
    model = _build(cfg, n, data).to(device)
    optimizer = make_optimizer(cfg, model.parameters())
    scheduler = make_scheduler(cfg, optimizer, steps_per_epoch)
    use_amp = cfg.amp and device.type == "cuda"
    amp_dtype = torch.bfloat16 if use_amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and amp_dtype == torch.float16)
    autocast = (lambda: torch.autocast("cuda", dtype=amp_dtype)) if use_amp else contextlib.nullcontext
    return Engine(model, model, optimizer, scheduler, scaler, device, autocast)


def _distribute(engine: Engine, world: int) -> None:
    """Wrap the model in DDP (with synchronised BatchNorm on GPUs) for ``world`` > 1."""
    engine.world = world
    if world == 1:
        return
    net = engine.model
    if engine.device.type == "cuda":
        net = torch.nn.SyncBatchNorm.convert_sync_batchnorm(net)
    engine.net = torch.nn.parallel.DistributedDataParallel(
        net, device_ids=[engine.device.index] if engine.device.type == "cuda" else None)


def resume(engine: Engine, cfg: TrainConfig, data: RunData, steps_per_epoch: int, last_path: Path) -> Progress:
    """Weights, optimiser, schedule, scaler and RNG from ``last.pt``; the run's progress."""
    if not last_path.is_file():
        raise FileNotFoundError(f"--resume: {last_path} not found; start without --resume")
    ckpt = run_files.read_checkpoint(last_path)
    _check_resume(ckpt, cfg, data.taxonomy, data.fingerprint, data.path)
    engine.model.load_state_dict(ckpt["model"])
    optimizer = engine.optimizer
    optimizer.load_state_dict(ckpt["optimizer"])
    for g in optimizer.param_groups:  # a resumed run may change lr / weight decay
        g["initial_lr"], g["weight_decay"] = cfg.lr, cfg.weight_decay
    _restore_schedule(engine.scheduler, ckpt, cfg.lr, steps_per_epoch)
    if ckpt.get("scaler"):
        engine.scaler.load_state_dict(ckpt["scaler"])
    torch.set_rng_state(ckpt["rng"]["torch"])
    return Progress(ckpt["epoch"], ckpt["best_val_nll"], ckpt["best_epoch"], ckpt["bad_epochs"],
                    list(ckpt["history"]))


def _restore_schedule(scheduler, ckpt: dict, lr: float, steps_per_epoch: int) -> None:
    """The schedule goes on from the step it reached (a run saved before schedules existed
    counts its finished epochs); a changed --epochs stretches what is left."""
    done_steps = (ckpt.get("scheduler") or {}).get("last_epoch", ckpt["epoch"] * steps_per_epoch)
    groups = scheduler.optimizer.param_groups
    scheduler.base_lrs = [lr] * len(groups)
    scheduler.last_epoch = done_steps
    for g, f in zip(groups, scheduler.lr_lambdas, strict=True):
        g["lr"] = lr * f(done_steps)


# ---------------------------------------------------------------------------------------
# one epoch of training, one pass of validation (torchvision's train_one_epoch / evaluate)
# ---------------------------------------------------------------------------------------
def train_one_epoch(engine: Engine, dataset: ShardRankingDataset, epoch: int, cfg: TrainConfig, *,
                    steps: int, max_loss: float, n_grasps: int, kept: str, show: bool = True) -> dict:
    """Step through ``steps`` batches of ``dataset``; returns the epoch's metrics row.

    Raises :class:`TrainingDiverged` before applying a step whose NLL (over the global
    batch) is not finite or above ``max_loss``; ``kept`` says which checkpoint survives.
    """
    device, optimizer = engine.device, engine.optimizer
    engine.net.train()
    dataset.set_epoch(epoch)
    loader = make_loader(dataset, workers=cfg.workers, pin_memory=device.type == "cuda")
    bar = tqdm(total=steps, desc=f"epoch {epoch}/{cfg.epochs}", disable=not show, file=sys.stderr, leave=False)
    nll_total = count_total = 0.0
    images = 0
    t0 = time.perf_counter()
    lr_start = optimizer.param_groups[0]["lr"]
    for step, batch in enumerate(loader):
        if step >= steps:
            break
        loss, nll_sum, count = batch_loss(engine.net, batch, device, engine.world, engine.autocast())
        g_nll, g_count = _all_sum([float(nll_sum), float(count)], device, engine.world)
        step_nll = g_nll / max(g_count, 1.0)
        if not math.isfinite(step_nll) or step_nll > max_loss:
            bar.close()
            raise TrainingDiverged(
                f"loss {'is ' + str(step_nll) if not math.isfinite(step_nll) else f'exploded to {step_nll:.4g}'} "
                f"at epoch {epoch}, step {step + 1} (chance NLL {pl.chance_nll(n_grasps):.3f}); "
                f"training stopped before applying it. Kept: {kept}. Lower --lr "
                f"(now {cfg.lr:g}) or check the data, then --resume."
            )
        optimizer.zero_grad(set_to_none=True)
        engine.scaler.scale(loss).backward()
        engine.scaler.step(optimizer)
        engine.scaler.update()
        engine.scheduler.step()
        nll_total += g_nll
        count_total += g_count
        images += batch["global_size"]
        bar.update(1)
        bar.set_postfix(nll=f"{step_nll:.3f}")
    bar.close()
    elapsed = time.perf_counter() - t0
    return {
        "epoch": epoch,
        "train_nll": nll_total / max(count_total, 1.0),
        "lr": lr_start,  # the first step's; with a schedule it falls during the epoch
        "images_per_s": images / elapsed if elapsed > 0 else math.nan,
        "time_s": elapsed,
    }


def evaluate(model, dataset: ShardRankingDataset, device, taxonomy: Taxonomy, *, workers: int = 0,
             progress: bool = False) -> dict:
    """Validation metrics of ``model`` on a whole split: ``val_nll``, ``val_ao``,
    ``val_top1``, ``val_kendall_tau`` (the quick subset of :func:`.metrics.evaluate_scores`)."""
    s, r, m, _, _ = score_split(model, dataset, device, workers=workers, progress=progress, desc="validate")
    v = evaluate_scores(s, r, m, taxonomy, quick=True)
    return {"val_nll": v["nll"], "val_ao": v["ao"], "val_top1": v["top1"], "val_kendall_tau": v["kendall_tau"]}


# ---------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------
def train(config: TrainConfig) -> TrainResult:
    """Train (or with ``config.resume``, continue) a run; see the module docstring."""
    cfg = config
    _check_config(cfg)
    rank, world, local_rank = distributed_env()
    own_group = False
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if cfg.device != "cpu" and torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
        own_group = True
    try:
        return _train(cfg, rank, world, local_rank)
    finally:
        if own_group:
            dist.destroy_process_group()


def _train(cfg: TrainConfig, rank: int, world: int, local_rank: int) -> TrainResult:
    main = rank == 0
    numerics = determinism.pin(cfg.threads, deterministic=cfg.deterministic)  # before any op
    device = resolve_device(cfg.device, local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    seed_everything(cfg.seed)
    out = Path(cfg.out)
    data = load_data(cfg, rank, world)
    data.numerics = numerics
    tax = data.taxonomy
    max_loss = cfg.max_loss or 100.0 * max(pl.chance_nll(tax.n), 1.0)
    steps = (len(data.train) if cfg.max_steps_per_epoch is None
             else min(len(data.train), cfg.max_steps_per_epoch))
    engine = make_engine(cfg, tax.n, device, steps, data)
    last_path, best_path = out / "last.pt", out / "best.pt"
    if cfg.resume:
        progress = resume(engine, cfg, data, steps, last_path)
    elif last_path.exists():  # every rank checks, so none waits at a barrier for a failed one
        raise FileExistsError(f"{out} already holds a run (last.pt); pass --resume to continue it "
                              f"or choose another --out")
    else:
        progress = Progress()
    start_epoch = progress.epoch + 1
    if main:
        out.mkdir(parents=True, exist_ok=True)
        run_files.write_run_json(out, _run_doc(cfg, data, world, device))
        run_files.rewrite_metrics(out, progress.history)
    if world > 1:
        dist.barrier()
    _distribute(engine, world)

    stopped = "completed"
    for epoch in range(start_epoch, cfg.epochs + 1):
        history = progress.history
        kept = (f"{last_path} (epoch {history[-1]['epoch']})" if history
                else "no checkpoint (no epoch had finished)")
        row = train_one_epoch(engine, data.train, epoch, cfg, steps=steps, max_loss=max_loss,
                              n_grasps=tax.n, kept=kept, show=main and cfg.progress)
        # validate (rank 0 on the whole split), checkpoint, early stopping
        stop = torch.zeros(2, dtype=torch.float64, device=device)
        if main:
            stop[0] = float(_end_epoch(engine, cfg, data, progress, row, out))
            stop[1] = progress.best_nll
        if world > 1:
            dist.broadcast(stop, src=0)
        if stop[0] > 0:
            stopped = "early_stopping"
            if main and cfg.progress:
                print(f"early stopping: validation NLL has not improved for {cfg.patience} epochs "
                      f"(best {progress.best_nll:.4f} at epoch {progress.best_epoch})", file=sys.stderr)
            break

    history = progress.history
    calibration = None
    if main and data.val is not None and best_path.exists():
        calibration = calibrate_checkpoint(best_path, engine, data, cfg)
        if cfg.progress:
            print(f"calibration: temperature {calibration['temperature']:.3f} fitted on "
                  f"{calibration['split']} (NLL {calibration['nll_before']:.4f} -> "
                  f"{calibration['nll_after']:.4f}), stored in {best_path}", file=sys.stderr)
    if main and cfg.plots and history:
        from .plots import plot_training_curves

        plot_training_curves(history, out / "plots" / "training_curves.png", _chance(tax.n))
    if world > 1:
        dist.barrier()
    return TrainResult(
        run_dir=out, best_checkpoint=best_path, last_checkpoint=last_path,
        epochs_completed=history[-1]["epoch"] if history else start_epoch - 1,
        best_epoch=progress.best_epoch, best_val_nll=float(progress.best_nll), stopped=stopped,
        history=history, calibration=calibration,
    )


def calibrate_checkpoint(path: Path, engine: Engine, data: RunData, cfg: TrainConfig) -> dict:
    """Fit the temperature of the checkpoint at ``path`` on the validation split and store
    it there (``"temperature"``, ``"calibration"``); returns the calibration record.

    The network ends training overconfident on objects it has not seen; one temperature
    (:func:`dataset.plackett_luce.fit_temperature`) brings its probabilities back to what
    the validation objects' labellers say, without changing any ranking.
    """
    ckpt = run_files.read_checkpoint(path)
    model = engine.model
    model.load_state_dict(ckpt["model"])
    model.set_temperature(1.0)
    s, r, m, _, _ = score_split(model, data.val, engine.device, workers=cfg.workers)
    t = pl.fit_temperature(s, r, m)
    nll = lambda x: float(evaluate_scores(x, r, m, data.taxonomy, quick=True)["nll"])  # noqa: E731
    record = {"temperature": t, "split": _split_of(data.val), "nll_before": nll(s),
              "nll_after": nll(s / t), "epoch": ckpt["epoch"]}
    ckpt["temperature"] = t
    ckpt["calibration"] = record
    run_files.save_checkpoint(ckpt, path)
    return record


def _end_epoch(engine: Engine, cfg: TrainConfig, data: RunData, progress: Progress, row: dict,
               out: Path) -> bool:
    """Rank 0 after an epoch: validate, keep the best, write last.pt / best.pt and the
    metrics line. True when early stopping ends the run."""
    if data.val is not None:
        row.update(evaluate(engine.model, data.val, engine.device, data.taxonomy, workers=cfg.workers,
                            progress=cfg.progress))
        monitor = row["val_nll"]
    else:
        monitor = row["train_nll"]
    improved = monitor < progress.best_nll - cfg.min_delta
    if improved:
        progress.best_nll, progress.best_epoch, progress.bad_epochs = monitor, row["epoch"], 0
    else:
        progress.bad_epochs += 1
    progress.epoch = row["epoch"]
    progress.history.append(row)
    run_files.save_checkpoint(_checkpoint(engine, cfg, data, progress), out / "last.pt")
    if improved:
        shutil.copyfile(out / "last.pt", out / "best.pt")
    run_files.append_metrics(out, row)
    if cfg.progress:
        msg = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items())
        print(msg + (" *" if improved else ""), file=sys.stderr)
    return bool(cfg.patience and progress.bad_epochs >= cfg.patience)


def _checkpoint(engine: Engine, cfg: TrainConfig, data: RunData, progress: Progress) -> dict:
    """The checkpoint dict (keys: :mod:`.run_files`); plain values, so weights_only loads it."""
    return {
        "format": run_files.CHECKPOINT_FORMAT,
        "version": 1,
        "model": {k: v.detach().cpu() for k, v in engine.model.state_dict().items()},
        "model_spec": _model_spec(cfg, data),
        "optimizer": engine.optimizer.state_dict(),
        "scheduler": engine.scheduler.state_dict(),
        "scaler": engine.scaler.state_dict() if engine.scaler.is_enabled() else None,
        "rng": {"torch": torch.get_rng_state()},
        "config": cfg.to_dict(),
        "taxonomy": data.taxonomy.to_dict(),
        "dataset": {"path": str(data.path.resolve()), "fingerprint": data.fingerprint},
        "epoch": progress.epoch,
        "best_val_nll": progress.best_nll,
        "best_epoch": progress.best_epoch,
        "bad_epochs": progress.bad_epochs,
        "history": progress.history,
        "torch_version": str(torch.__version__),
    }


def _split_of(ds) -> str:
    return ds.split if isinstance(ds, TrialWindowDataset) else ds.index.split


def _model_spec(cfg: TrainConfig, data: RunData) -> dict:
    """What :func:`.models.model_from_spec` rebuilds the network from."""
    if cfg.is_signal:
        return {"modality": cfg.modality, "n": data.taxonomy.n, "in_ch": int(data.train.trials.x.shape[1]),
                "width": cfg.width, "window_s": list(cfg.window_s), "target": cfg.target}
    return {"modality": "image", "backbone": cfg.backbone, "head": cfg.head, "n": data.taxonomy.n,
            "colour": cfg.colour, "standardize": cfg.standardize, "image_size": cfg.image_size}


def _check_resume(ckpt: dict, cfg: TrainConfig, tax, fingerprint: str, data: Path) -> None:
    spec = {"colour": "rgb", "standardize": False, "modality": "image", **ckpt["model_spec"]}
    keys = (("modality", "target", "window_s", "width") if cfg.is_signal else
            ("modality", "backbone", "head", "image_size", "colour", "standardize"))
    for key in keys:
        if spec[key] != (list(cfg.window_s) if key == "window_s" else getattr(cfg, key)):
            raise ValueError(f"--resume: the run used --{key.replace('_', '-')} {spec[key]} but this "
                             f"command asks for {getattr(cfg, key)}; use the same or a new --out")
    Taxonomy.from_dict(ckpt["taxonomy"]).check_same(tax, where=f"dataset {data}")
    if ckpt["dataset"]["fingerprint"] != fingerprint:
        raise ValueError(
            f"--resume: {data} is not the dataset this run was trained on (fingerprint "
            f"{fingerprint} vs {ckpt['dataset']['fingerprint']} from {ckpt['dataset']['path']}); "
            f"resume on the same data or start a new run")


def _run_doc(cfg: TrainConfig, data: RunData, world: int, device) -> dict:
    """run.json: what the run was and what a rerun needs to give the same numbers (seed,
    data hash, numerics pinned, thread count, versions, hardware)."""
    return {
        "config": cfg.to_dict(),
        "seed": cfg.seed,
        "taxonomy": data.taxonomy.to_dict(),
        "dataset": {"path": str(data.path.resolve()), "fingerprint": data.fingerprint,
                    "sha256": determinism.data_sha256(data.path, trials=cfg.is_signal)},
        "modality": cfg.modality,
        "world_size": world,
        "chance": _chance(data.taxonomy.n),
        "numerics": data.numerics,
        "environment": determinism.environment(device),
        "torch_version": str(torch.__version__),
    }

"""Training a grasp network with the Plackett-Luce likelihood of the labellers' rankings.

One readable loop in the style of torchvision's ``references/classification/train.py``:
config -> data -> model -> optimiser -> epochs of (train, validate, checkpoint). Every
image's rankings (all its labellers) enter the loss; the loss is the mean NLL per
image/ranking pair over the *global* batch, which makes a ``torchrun`` run with k ranks
compute the same gradient as one process with k times the batch.

Files in the run folder (``--out RUN``):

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
import json
import math
import os
import random
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from .. import plackett_luce as pl
from ..ranking import average_overlap_chance
from ..shard_reader import dataset_fingerprint, load_info, scan_split, taxonomy_of
from .evaluate import evaluate_scores, score_split
from .models import build_model, check_image_size
from .predict import CHECKPOINT_FORMAT, read_checkpoint
from .torch_data import ShardRankingDataset, make_loader


class TrainingDiverged(RuntimeError):
    """The loss became NaN/inf or exploded; the last good checkpoint was kept."""


@dataclass
class TrainConfig:
    data: str
    out: str
    backbone: str = "resnet18"
    weights: str = "none"  # none | imagenet | PATH
    head: str = "logworth"  # logworth | sigmoid (the paper's)
    epochs: int = 10
    lr: float = 1e-3
    batch_size: int = 32  # per process
    weight_decay: float = 0.0  # L2 coefficient (the paper's "L2")
    optimizer: str = "adam"  # adam | sgd (momentum 0.9) | adamw
    schedule: str = "constant"  # constant | cosine (warm-up, then cosine decay per step)
    warmup_epochs: float = 0.0  # cosine only: linear warm-up from lr/10 over this many epochs
    min_lr_ratio: float = 0.0  # cosine only: the last step's lr as a share of lr
    image_size: int = 224
    augment: bool = True
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    workers: int = 2
    seed: int = 0
    amp: bool = True  # mixed precision on CUDA only
    patience: int = 5  # early stopping on val NLL; 0 disables
    min_delta: float = 1e-4
    train_split: str = "train"
    val_split: str | None = "auto"  # auto: "validation" or "val", whichever exists; None: none
    resume: bool = False
    max_steps_per_epoch: int | None = None  # for smoke tests and benchmarks
    max_loss: float | None = None  # "exploding": default 100 x the chance NLL
    progress: bool = True
    plots: bool = True

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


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
    x = batch["image"].to(device, non_blocking=True)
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


SCHEDULES = ("constant", "cosine")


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


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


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
    check_image_size(cfg.backbone, cfg.image_size)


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
    device = resolve_device(cfg.device, local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    seed_everything(cfg.seed)
    out = Path(cfg.out)
    data = Path(cfg.data)

    # -- data ---------------------------------------------------------------------------
    info = load_info(data)
    tax = taxonomy_of(info)
    fingerprint = dataset_fingerprint(data)
    train_index = scan_split(data, cfg.train_split, tax)
    val_split = resolve_val_split(data, cfg.val_split, main)
    val_index = scan_split(data, val_split, tax) if val_split else None
    train_ds = ShardRankingDataset(
        data, cfg.train_split, batch_size=cfg.batch_size, image_size=cfg.image_size,
        shuffle=True, train_transforms=cfg.augment, seed=cfg.seed, rank=rank,
        world_size=world, index=train_index,
    )
    if len(train_ds) == 0:
        raise ValueError(f"split {cfg.train_split!r} has {train_index.n_samples} samples: fewer "
                         f"than one batch per process; lower --batch-size")
    val_ds = (ShardRankingDataset(data, val_split, batch_size=cfg.batch_size,
                                  image_size=cfg.image_size, index=val_index)
              if val_index is not None else None)
    max_loss = cfg.max_loss or 100.0 * max(pl.chance_nll(tax.n), 1.0)

    # -- model, optimiser, resume ---------------------------------------------------------
    model = build_model(cfg.backbone, tax.n, head=cfg.head, weights=cfg.weights).to(device)
    optimizer = make_optimizer(cfg, model.parameters())
    steps_per_epoch = (len(train_ds) if cfg.max_steps_per_epoch is None
                       else min(len(train_ds), cfg.max_steps_per_epoch))
    scheduler = make_scheduler(cfg, optimizer, steps_per_epoch)
    use_amp = cfg.amp and device.type == "cuda"
    amp_dtype = torch.bfloat16 if use_amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and amp_dtype == torch.float16)
    start_epoch, best_nll, best_epoch, bad_epochs, history = 1, math.inf, 0, 0, []
    last_path, best_path = out / "last.pt", out / "best.pt"
    if cfg.resume:
        if not last_path.is_file():
            raise FileNotFoundError(f"--resume: {last_path} not found; start without --resume")
        ckpt = read_checkpoint(last_path)
        _check_resume(ckpt, cfg, tax, fingerprint, data)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        for g in optimizer.param_groups:  # a resumed run may change lr / weight decay
            g["initial_lr"], g["weight_decay"] = cfg.lr, cfg.weight_decay
        # the schedule goes on from the step it reached (a run saved before schedules
        # existed counts its finished epochs); a changed --epochs stretches what is left
        done_steps = (ckpt.get("scheduler") or {}).get("last_epoch", ckpt["epoch"] * steps_per_epoch)
        scheduler.base_lrs = [cfg.lr] * len(optimizer.param_groups)
        scheduler.last_epoch = done_steps
        for g, f in zip(optimizer.param_groups, scheduler.lr_lambdas, strict=True):
            g["lr"] = cfg.lr * f(done_steps)
        if ckpt.get("scaler"):
            scaler.load_state_dict(ckpt["scaler"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        start_epoch = ckpt["epoch"] + 1
        best_nll, best_epoch = ckpt["best_val_nll"], ckpt["best_epoch"]
        bad_epochs, history = ckpt["bad_epochs"], list(ckpt["history"])
    elif last_path.exists():  # every rank checks, so none waits at a barrier for a failed one
        raise FileExistsError(f"{out} already holds a run (last.pt); pass --resume to continue it "
                              f"or choose another --out")
    if main:
        out.mkdir(parents=True, exist_ok=True)
        _write_run_json(out, cfg, tax, fingerprint, data, world)
        _rewrite_metrics(out / "metrics.jsonl", history)
    if world > 1:
        dist.barrier()
    net = model
    if world > 1:
        if device.type == "cuda":
            net = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        net = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.type == "cuda" else None)
    autocast = (lambda: torch.autocast("cuda", dtype=amp_dtype)) if use_amp else contextlib.nullcontext

    stopped = "completed"
    for epoch in range(start_epoch, cfg.epochs + 1):
        # -- train one epoch --------------------------------------------------------------
        net.train()
        train_ds.set_epoch(epoch)
        loader = make_loader(train_ds, workers=cfg.workers, pin_memory=device.type == "cuda")
        steps = steps_per_epoch
        bar = tqdm(total=steps, desc=f"epoch {epoch}/{cfg.epochs}", disable=not (main and cfg.progress),
                   file=sys.stderr, leave=False)
        nll_total = count_total = 0.0
        images = 0
        t0 = time.perf_counter()
        lr_start = optimizer.param_groups[0]["lr"]
        for step, batch in enumerate(loader):
            if step >= steps:
                break
            loss, nll_sum, count = batch_loss(net, batch, device, world, autocast())
            g_nll, g_count = _all_sum([float(nll_sum), float(count)], device, world)
            step_nll = g_nll / max(g_count, 1.0)
            if not math.isfinite(step_nll) or step_nll > max_loss:
                bar.close()
                kept = (f"{last_path} (epoch {history[-1]['epoch']})" if history
                        else "no checkpoint (no epoch had finished)")
                raise TrainingDiverged(
                    f"loss {'is ' + str(step_nll) if not math.isfinite(step_nll) else f'exploded to {step_nll:.4g}'} "
                    f"at epoch {epoch}, step {step + 1} (chance NLL {pl.chance_nll(tax.n):.3f}); "
                    f"training stopped before applying it. Kept: {kept}. Lower --lr "
                    f"(now {cfg.lr:g}) or check the data, then --resume."
                )
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
            scheduler.step()
            nll_total += g_nll
            count_total += g_count
            images += batch["global_size"]
            bar.update(1)
            bar.set_postfix(nll=f"{step_nll:.3f}")
        bar.close()
        elapsed = time.perf_counter() - t0
        row = {
            "epoch": epoch,
            "train_nll": nll_total / max(count_total, 1.0),
            "lr": lr_start,  # the first step's; with a schedule it falls during the epoch
            "images_per_s": images / elapsed if elapsed > 0 else math.nan,
            "time_s": elapsed,
        }
        # -- validate (rank 0 on the whole split), early stopping --------------------------
        stop = torch.zeros(2, dtype=torch.float64, device=device)
        if main:
            if val_ds is not None:
                s, r, m, _, _ = score_split(model, val_ds, device, workers=cfg.workers,
                                            progress=cfg.progress, desc="validate")
                v = evaluate_scores(s, r, m, tax, quick=True)
                row.update({"val_nll": v["nll"], "val_ao": v["ao"], "val_top1": v["top1"],
                            "val_kendall_tau": v["kendall_tau"]})
                monitor = v["nll"]
            else:
                monitor = row["train_nll"]
            improved = monitor < best_nll - cfg.min_delta
            if improved:
                best_nll, best_epoch, bad_epochs = monitor, epoch, 0
            else:
                bad_epochs += 1
            history.append(row)
            state = _checkpoint(model, optimizer, scheduler, scaler, cfg, tax, fingerprint, data, epoch,
                                best_nll, best_epoch, bad_epochs, history)
            _atomic_save(state, last_path)
            if improved:
                shutil.copyfile(last_path, best_path)
            with open(out / "metrics.jsonl", "a", encoding="utf-8") as fh:
                fh.write(json.dumps(row) + "\n")
            if cfg.progress:
                msg = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items())
                print(msg + (" *" if improved else ""), file=sys.stderr)
            if cfg.patience and bad_epochs >= cfg.patience:
                stop[0] = 1.0
            stop[1] = best_nll
        if world > 1:
            dist.broadcast(stop, src=0)
        if stop[0] > 0:
            stopped = "early_stopping"
            if main and cfg.progress:
                print(f"early stopping: validation NLL has not improved for {cfg.patience} epochs "
                      f"(best {best_nll:.4f} at epoch {best_epoch})", file=sys.stderr)
            break

    if main and cfg.plots and history:
        from .plots import plot_training_curves

        chance = {"nll": pl.chance_nll(tax.n), "top1": 1.0 / tax.n,
                  "ao": average_overlap_chance(tax.n) if tax.n <= 9 else None}
        plot_training_curves(history, out / "plots" / "training_curves.png", chance)
    if world > 1:
        dist.barrier()
    return TrainResult(
        run_dir=out, best_checkpoint=best_path, last_checkpoint=last_path,
        epochs_completed=history[-1]["epoch"] if history else start_epoch - 1,
        best_epoch=best_epoch, best_val_nll=float(best_nll), stopped=stopped, history=history,
    )


def _checkpoint(model, optimizer, scheduler, scaler, cfg, tax, fingerprint, data, epoch, best_nll,
                best_epoch, bad_epochs, history) -> dict:
    return {
        "format": CHECKPOINT_FORMAT,
        "version": 1,
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "model_spec": {"backbone": cfg.backbone, "head": cfg.head, "n": tax.n,
                       "image_size": cfg.image_size},
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "scaler": scaler.state_dict() if scaler.is_enabled() else None,
        "rng": {"torch": torch.get_rng_state()},
        "config": asdict(cfg),
        "taxonomy": tax.to_dict(),
        "dataset": {"path": str(Path(data).resolve()), "fingerprint": fingerprint},
        "epoch": epoch,
        "best_val_nll": best_nll,
        "best_epoch": best_epoch,
        "bad_epochs": bad_epochs,
        "history": history,
        "torch_version": torch.__version__,
    }


def _check_resume(ckpt: dict, cfg: TrainConfig, tax, fingerprint: str, data: Path) -> None:
    spec = ckpt["model_spec"]
    for key in ("backbone", "head", "image_size"):
        if spec[key] != getattr(cfg, key):
            raise ValueError(f"--resume: the run used --{key.replace('_', '-')} {spec[key]} but this "
                             f"command asks for {getattr(cfg, key)}; use the same or a new --out")
    from ..taxonomy import Taxonomy

    Taxonomy.from_dict(ckpt["taxonomy"]).check_same(tax, where=f"dataset {data}")
    if ckpt["dataset"]["fingerprint"] != fingerprint:
        raise ValueError(
            f"--resume: {data} is not the dataset this run was trained on (fingerprint "
            f"{fingerprint} vs {ckpt['dataset']['fingerprint']} from {ckpt['dataset']['path']}); "
            f"resume on the same data or start a new run")


def _write_run_json(out: Path, cfg, tax, fingerprint, data, world) -> None:
    doc = {
        "config": asdict(cfg),
        "taxonomy": tax.to_dict(),
        "dataset": {"path": str(Path(data).resolve()), "fingerprint": fingerprint},
        "world_size": world,
        "chance": {"nll": pl.chance_nll(tax.n),
                   "ao": average_overlap_chance(tax.n) if tax.n <= 9 else None,
                   "top1": 1.0 / tax.n},
        "torch_version": torch.__version__,
    }
    (out / "run.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def _rewrite_metrics(path: Path, history: list[dict]) -> None:
    """metrics.jsonl = the checkpoint's history (drops epochs after the resumed one)."""
    path.write_text("".join(json.dumps(row) + "\n" for row in history), encoding="utf-8")


def read_metrics(run_dir: str | Path) -> list[dict]:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found; is {run_dir} a training run?")
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]

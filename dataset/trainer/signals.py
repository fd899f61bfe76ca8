"""Training on the trials config: EMG / IMU windows, and late fusion with an image model.

``graspkit train --modality emg|imu|image+emg`` comes here (``image`` stays with
:mod:`dataset.trainer.train`). The loss is the same Plackett-Luce NLL of every labeller's
ranking of the trial's eye still (:func:`dataset.plackett_luce.nll_loss`).

* **Windows.** Each trial's signals are resampled onto a fixed grid relative to the cue
  (``window_s``, default 0 .. 1.5 s): EMG rectified and scaled (|x| / 64, 8 channels,
  200 Hz), IMU quaternion, accelerometer (g) and gyroscope / 100 (10 channels, 50 Hz);
  lost samples are zeros, and a validity channel says which they are.
* **Model.** :class:`SignalNet`: three strided 1-D conv blocks (GroupNorm, ReLU), global
  average pooling, a linear layer to n grasp log-worths (~20 k parameters).
* **Late fusion** (``image+emg``): the image model's log-worths of the trial's hand-view
  image (the mean over its augmented copies, from a trained image run, ``--image-run``;
  without one an image model is trained first into ``OUT/image``) plus the EMG model's,
  ``s = w_img * s_img + w_emg * s_emg`` with both weights learnt; the image scores are fixed.

Files: ``OUT/run.json`` (config, modality, taxonomy), ``OUT/metrics.jsonl``, ``OUT/best.pt``.
:func:`evaluate_trials_run` scores a split and reports the modalities side by side.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import plackett_luce as pl
from ..folder import open_info, taxonomy_of
from ..schema_trials import TRIALS_DIR
from . import run_files
from .config import MODALITIES, SignalTrainConfig
from .metrics import evaluate_scores
from .run_files import SIGNAL_CHECKPOINT_FORMAT

SIGNAL_COLUMNS = ["capture_id", "hand_image_id", "split", "emg", "emg_time_s", "emg_valid",
                  "imu_quaternion", "imu_accel_g", "imu_gyro_dps", "imu_time_s", "imu_valid",
                  "rankings"]
FORMAT = SIGNAL_CHECKPOINT_FORMAT


# ---------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------
def trial_files(data: str | Path, split: str) -> list[Path]:
    return sorted((Path(data) / "data" / TRIALS_DIR).glob(f"{split}-*.parquet"))


def _resample(t: np.ndarray, x: np.ndarray, valid: np.ndarray, grid: np.ndarray, rate: float):
    """Nearest sample within half a period for each grid time; zeros + invalid elsewhere."""
    out = np.zeros((grid.size, x.shape[1] if x.ndim == 2 else 1), np.float32)
    ok = np.zeros(grid.size, np.float32)
    if t.size == 0:
        return out, ok
    k = np.clip(np.searchsorted(t, grid), 1, max(t.size - 1, 1))
    k0 = np.where(np.abs(t[k - 1] - grid) <= np.abs(t[np.minimum(k, t.size - 1)] - grid), k - 1, k)
    k0 = np.clip(k0, 0, t.size - 1)
    near = np.abs(t[k0] - grid) <= 0.5 / rate + 1e-9
    use = near & valid[k0]
    out[use] = x[k0[use]]
    ok[use] = 1.0
    return out, ok


def signal_window(row: dict, modality: str, window_s=(0.0, 1.5)) -> np.ndarray:
    """(channels, samples) float32 input of one trial row for ``emg`` or ``imu``."""
    a, b = window_s
    if modality == "emg":
        rate = 200.0
        grid = np.arange(a, b, 1 / rate)
        x = np.asarray(row["emg"], dtype=np.float32).reshape(-1, 8)
        w, ok = _resample(np.asarray(row["emg_time_s"]), np.abs(x) / 64.0,
                          np.asarray(row["emg_valid"], bool), grid, rate)
    elif modality == "imu":
        rate = 50.0
        grid = np.arange(a, b, 1 / rate)
        parts = [np.asarray(row[c], np.float32).reshape(-1, n) for c, n in
                 (("imu_quaternion", 4), ("imu_accel_g", 3), ("imu_gyro_dps", 3))]
        parts[2] = parts[2] / 100.0
        w, ok = _resample(np.asarray(row["imu_time_s"]), np.concatenate(parts, axis=1),
                          np.asarray(row["imu_valid"], bool), grid, rate)
    else:
        raise ValueError(f"no signal window for modality {modality!r}")
    return np.concatenate([w, ok[:, None]], axis=1).T.copy()


@dataclass
class TrialSet:
    ids: list[str]
    hand_ids: list[str]
    x: dict[str, np.ndarray]  # modality -> (N, C, T)
    rankings: np.ndarray  # (N, R, n) int64, -1 padded
    mask: np.ndarray  # (N, R) bool


def load_trials(data: str | Path, split: str, modalities, n: int, window_s=(0.0, 1.5)) -> TrialSet:
    """The split's windows and rankings (one row group at a time; trials without rankings
    are left out)."""
    import pyarrow.parquet as pq

    files = trial_files(data, split)
    if not files:
        raise ValueError(f"{data} has no trials of split {split!r} (data/{TRIALS_DIR}/); build the dataset "
                         "from trial MCAP files (not --no-trials)")
    ids, hand, xs, ranks = [], [], {m: [] for m in modalities}, []
    for f in files:
        pf = pq.ParquetFile(f)
        for batch in pf.iter_batches(batch_size=8, columns=SIGNAL_COLUMNS):
            for row in batch.to_pylist():
                if not row["rankings"]:
                    continue
                ids.append(row["capture_id"])
                hand.append(row["hand_image_id"])
                for m in modalities:
                    xs[m].append(signal_window(row, m, window_s))
                ranks.append(row["rankings"])
    R = max((len(r) for r in ranks), default=1)
    rk = np.full((len(ranks), R, n), -1, np.int64)
    mask = np.zeros((len(ranks), R), bool)
    for i, r in enumerate(ranks):
        rk[i, : len(r)] = np.asarray(r, np.int64)
        mask[i, : len(r)] = True
    return TrialSet(ids, hand, {m: np.stack(v) if v else np.zeros((0, 1, 1), np.float32) for m, v in xs.items()},
                    rk, mask)


# ---------------------------------------------------------------------------------------
# models
# ---------------------------------------------------------------------------------------
def _torch():
    import torch
    from torch import nn

    return torch, nn


def build_signal_net(in_ch: int, n: int, width: int = 32):
    torch, nn = _torch()

    class SignalNet(nn.Module):
        """Three strided 1-D conv blocks, global average pooling, n log-worths."""

        def __init__(self):
            super().__init__()
            chans = [in_ch, width, width, width]
            layers = []
            for a, b in zip(chans[:-1], chans[1:], strict=True):
                layers += [nn.Conv1d(a, b, 7, stride=2, padding=3, bias=False), nn.GroupNorm(4, b), nn.ReLU()]
            self.features = nn.Sequential(*layers)
            self.fc = nn.Linear(2 * width, n)

        def forward(self, x):
            h = self.features(x)
            return self.fc(torch.cat([h.mean(-1), h.amax(-1)], dim=1))

    return SignalNet()


class _Fusion:
    """s = w_img * s_img + w_sig * s_sig (late fusion of log-worths)."""

    def __init__(self, net):
        torch, _ = _torch()
        self.net = net
        self.w = torch.nn.Parameter(torch.tensor([1.0, 1.0]))

    def parameters(self):
        return [*self.net.parameters(), self.w]

    def __call__(self, x, s_img):
        return self.w[0] * s_img + self.w[1] * self.net(x)


# ---------------------------------------------------------------------------------------
# image scores per trial (for fusion and the side-by-side report)
# ---------------------------------------------------------------------------------------
def image_scores_by_capture(image_run: str | Path, data: str | Path, split: str, device="cpu") -> dict[str, np.ndarray]:
    """hand image id -> the image run's log-worths, averaged over its augmented copies."""
    from ..taxonomy import Taxonomy
    from .evaluate import score_split
    from .predict import load_checkpoint
    from .torch_data import ShardRankingDataset

    model, ckpt = load_checkpoint(image_run, device=device)
    ds = ShardRankingDataset(data, split, batch_size=64, image_size=ckpt["config"]["image_size"],
                             taxonomy=Taxonomy.from_dict(ckpt["taxonomy"]))
    scores, _r, _m, ids, _ = score_split(model, ds, device)
    acc: dict[str, list] = {}
    for sid, s in zip(ids, scores, strict=True):
        acc.setdefault(sid.rsplit("--c", 1)[0], []).append(s)
    return {k: np.mean(v, axis=0) for k, v in acc.items()}


def _image_matrix(by_id: dict, hand_ids: list[str], n: int) -> tuple[np.ndarray, np.ndarray]:
    s = np.zeros((len(hand_ids), n), np.float32)
    have = np.zeros(len(hand_ids), bool)
    for i, h in enumerate(hand_ids):
        if h in by_id:
            s[i], have[i] = by_id[h], True
    return s, have


# ---------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------
def _signal_of(modality: str) -> str:
    return "emg" if modality == "image+emg" else modality


def _train_image(cfg: SignalTrainConfig, out: Path) -> Path:
    from .train import TrainConfig, train

    run = out / "image"
    train(TrainConfig(data=cfg.data, out=str(run), backbone=cfg.image_backbone, epochs=cfg.image_epochs,
                      image_size=64, batch_size=16, workers=0, device=cfg.device, seed=cfg.seed,
                      progress=cfg.progress, plots=False, amp=False))
    return run


def train_signals(cfg: SignalTrainConfig) -> dict:
    """Train ``cfg.modality`` on the trials config; returns the run summary."""
    torch, _nn = _torch()
    if cfg.modality not in MODALITIES[1:]:
        raise ValueError(f"--modality for trials must be one of {MODALITIES[1:]}, got {cfg.modality!r}")
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    info = open_info(cfg.data)
    tax = taxonomy_of(info)
    sig = _signal_of(cfg.modality)
    tr = load_trials(cfg.data, "train", [sig], tax.n, cfg.window_s)
    val_split = next((s for s in ("validation", "val") if trial_files(cfg.data, s)), None)
    va = load_trials(cfg.data, val_split, [sig], tax.n, cfg.window_s) if val_split else None
    fusion = cfg.modality == "image+emg"
    image_run = None
    img_tr = img_va = None
    if fusion:
        image_run = Path(cfg.image_run) if cfg.image_run else _train_image(cfg, out)
        by_id = image_scores_by_capture(image_run, cfg.data, "train", cfg.device)
        img_tr = _image_matrix(by_id, tr.hand_ids, tax.n)[0]
        if va is not None:
            img_va = _image_matrix(image_scores_by_capture(image_run, cfg.data, val_split, cfg.device),
                                   va.hand_ids, tax.n)[0]
    net = build_signal_net(tr.x[sig].shape[1], tax.n, cfg.width)
    model = _Fusion(net) if fusion else None
    params = model.parameters() if fusion else list(net.parameters())
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

    def forward(x, s_img):
        return model(x, s_img) if fusion else net(x)

    def nll(ts: TrialSet, s_img) -> float:
        net.eval()
        with torch.no_grad():
            s = forward(torch.from_numpy(ts.x[sig]), None if s_img is None else torch.from_numpy(s_img))
            v = pl.nll_loss(s, torch.from_numpy(ts.rankings), torch.from_numpy(ts.mask)).item()
        net.train()
        return v

    rng = np.random.default_rng(cfg.seed)
    best, best_epoch, history, since = math.inf, -1, [], 0
    run_files.rewrite_metrics(out, [])
    for epoch in range(cfg.epochs):
        order = rng.permutation(len(tr.ids))
        total, count = 0.0, 0
        for i in range(0, len(order), cfg.batch_size):
            b = order[i : i + cfg.batch_size]
            x = torch.from_numpy(tr.x[sig][b])
            x = x * torch.exp(0.1 * torch.randn(x.shape[0], x.shape[1], 1))  # per-channel gain jitter
            s = forward(x, None if img_tr is None else torch.from_numpy(img_tr[b]))
            loss = pl.nll_loss(s, torch.from_numpy(tr.rankings[b]), torch.from_numpy(tr.mask[b]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
            count += len(b)
        rec = {"epoch": epoch, "train_nll": total / max(count, 1)}
        if va is not None and len(va.ids):
            rec["val_nll"] = nll(va, img_va)
        key = rec.get("val_nll", rec["train_nll"])
        history.append(rec)
        run_files.append_metrics(out, rec)
        if key < best - 1e-4:
            best, best_epoch, since = key, epoch, 0
            run_files.save_checkpoint({"format": FORMAT, "state": net.state_dict(),
                        "fusion_w": model.w.detach().clone() if fusion else None,
                        "in_ch": tr.x[sig].shape[1], "n": tax.n, "epoch": epoch}, out / "best.pt")
        else:
            since += 1
            if cfg.patience and since >= cfg.patience:
                break
        if cfg.progress:
            print(f"epoch {epoch}: " + ", ".join(f"{k} {v:.4f}" for k, v in rec.items() if k != "epoch"),
                  file=sys.stderr)
    run = {"format": FORMAT, "modality": cfg.modality, "config": cfg.to_dict(),
           "taxonomy": tax.to_dict(), "data": str(Path(cfg.data).resolve()),
           "image_run": str(image_run.resolve()) if image_run else None,
           "best_epoch": best_epoch, "best_nll": best, "epochs_completed": len(history)}
    run_files.write_run_json(out, run)
    return run


def is_signal_run(run_dir: str | Path) -> bool:
    try:
        return run_files.read_run_json(run_dir).get("format") == FORMAT
    except ValueError:
        return False


# ---------------------------------------------------------------------------------------
# evaluation: the modalities side by side
# ---------------------------------------------------------------------------------------
def blind_baseline_scores(data: str | Path, n: int) -> np.ndarray:
    """The image-blind baseline: one PL fit of every training trial's rankings, used for
    every trial (what a model that ignores its input can reach)."""
    import pyarrow.parquet as pq

    rs = []
    for f in trial_files(data, "train"):
        for r in pq.read_table(f, columns=["rankings"]).column("rankings").to_pylist():
            rs.extend(r)
    if not rs:
        return np.zeros(n)
    return pl.fit(np.asarray(rs, np.int64), n)


def evaluate_trials_run(run_dir: str | Path, split: str = "test", data: str | Path | None = None,
                        device: str = "cpu", write: bool = True) -> dict:
    """AO (and the other metrics) of every modality the run has, beside chance, the
    image-blind baseline and the labellers' ceiling, on the trials of ``split``."""
    torch, _ = _torch()
    from ..taxonomy import Taxonomy

    run_dir = Path(run_dir)
    run = run_files.read_run_json(run_dir)
    if not run:
        raise FileNotFoundError(f"{run_dir / run_files.RUN_JSON} not found; is {run_dir} a training run?")
    data = Path(data or run["data"])
    tax = Taxonomy.from_dict(run["taxonomy"])
    cfg = run["config"]
    sig = _signal_of(run["modality"])
    ts = load_trials(data, split, [sig], tax.n, tuple(cfg["window_s"]))
    ck = run_files.load_checkpoint_file(run_dir / "best.pt", expect=FORMAT)
    net = build_signal_net(ck["in_ch"], ck["n"], cfg["width"])
    net.load_state_dict(ck["state"])
    net.eval()
    with torch.no_grad():
        s_sig = net(torch.from_numpy(ts.x[sig])).numpy().astype(np.float64)
    rows: dict[str, np.ndarray] = {}
    base = blind_baseline_scores(data, tax.n)
    rows["image-blind baseline"] = np.broadcast_to(base, s_sig.shape).copy()
    if run.get("image_run"):
        by_id = image_scores_by_capture(run["image_run"], data, split, device)
        s_img, have = _image_matrix(by_id, ts.hand_ids, tax.n)
        rows["image"] = s_img.astype(np.float64)
        rows[sig] = s_sig
        w = ck["fusion_w"].numpy()
        rows["image+" + sig] = w[0] * s_img + w[1] * s_sig
    else:
        rows[sig] = s_sig
    res = {}
    for name, s in rows.items():
        res[name] = evaluate_scores(s, ts.rankings, ts.mask, tax)
    first = next(iter(res.values()))
    out = {
        "split": split, "run": str(run_dir), "modality": run["modality"], "n_trials": len(ts.ids),
        "n_rankings": int(ts.mask.sum()), "chance_ao": first["chance_ao"], "ceiling_ao": first["ceiling_ao"],
        "consensus_ao": first["consensus_ao"],
        "modalities": {k: {m: v[m] for m in ("ao", "top1", "kendall_tau", "nll", "kl")} for k, v in res.items()},
    }
    if write:
        d = run_dir / "eval" / split
        d.mkdir(parents=True, exist_ok=True)
        (d / "metrics.json").write_text(json.dumps(out, indent=2, default=float) + "\n")
    return out


def format_modalities(m: dict) -> str:
    def pct(x):
        return "   n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:6.2f}"

    lines = [f"{m['split']}: {m['n_trials']} trials, {m['n_rankings']} rankings (run {m['modality']})",
             f"{'predictor':<24}{'AO %':>8}{'top-1 %':>9}{'tau':>7}{'NLL':>7}",
             f"{'chance':<24}{pct(m['chance_ao']):>8}"]
    for name, v in m["modalities"].items():
        lines.append(f"{name:<24}{pct(v['ao']):>8}{pct(v['top1']):>9}{v['kendall_tau']:>7.3f}{v['nll']:>7.3f}")
    lines.append(f"{'labellers ceiling':<24}{pct(m['ceiling_ao']):>8}"
                 f"   (consensus oracle {pct(m['consensus_ao']).strip()})")
    return "\n".join(lines)

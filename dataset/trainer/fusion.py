"""Late fusion of the image model with an EMG (or IMU) model, as the paper proposes.

Both models output Plackett-Luce log-worths. Evidence from independent sources combines by
multiplying worths, so the fused log-worths are a weighted sum,

    s = w_image * s_image + w_signal * s_signal,

with the two weights fitted on the *validation* trials (the NLL of the chosen target is
convex in the weights; L-BFGS finds its minimum). A flat image distribution adds nothing
to the sum and defers to the signal, and the other way round, which is the behaviour the
paper asks of a probabilistic classifier. The image model scores a trial by its hand-view
photo (the mean log-worths over the photo's augmented copies in the dataset).

Files: a fusion folder holds ``fusion.json`` (``format``, the two runs, the weights, the
target and split they were fitted on, the fit's NLL before and after); the signal run it
trained (``OUT/emg``) and, without ``--image-run``, an image run (``OUT/image``).
:func:`compare_on_trials` scores every modality on the same held-out trials, beside the
predictors that never look at the data (:mod:`dataset.baselines`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import plackett_luce as pl
from ..agreement import labeller_ceiling_ao
from ..atomic_files import write_atomic
from ..baselines import group_lookup, label_frequency, object_kind
from ..folder import open_info, taxonomy_of
from ..taxonomy import Taxonomy
from .metrics import evaluate_scores, performed_grasp_metrics
from .trial_data import TrialSet, has_performed_grasps, load_trials, trial_splits, window_coverage

FORMAT = "graspkit.fusion"
FUSION_JSON = "fusion.json"
NO_DATA_COVERAGE = 0.05  # below this share of recorded samples a window says nothing
PARTIAL_COVERAGE = 0.9  # below this the report notes that the window is only partly recorded


# ---------------------------------------------------------------------------------------
# the maths (pure)
# ---------------------------------------------------------------------------------------
def fit_weights(s_image: np.ndarray, s_signal: np.ndarray, rankings: np.ndarray,
                mask: np.ndarray | None = None) -> tuple[float, float]:
    """(w_image, w_signal) minimising the mean PL NLL of ``w_image * s_image + w_signal *
    s_signal`` on ``rankings`` (N, R, n) / ``mask`` (N, R); weights may not go below 0
    (evidence is not turned into counter-evidence)."""
    import torch

    a = torch.as_tensor(np.asarray(s_image, np.float64))
    b = torch.as_tensor(np.asarray(s_signal, np.float64))
    r = torch.as_tensor(np.asarray(rankings, np.int64))
    m = torch.as_tensor(np.ones(r.shape[:2], bool) if mask is None else np.asarray(mask, bool))
    if not bool(m.any()):
        raise ValueError("no rankings to fit the fusion weights on")
    raw = torch.zeros(2, dtype=torch.float64, requires_grad=True)  # softplus(raw) = weights
    opt = torch.optim.LBFGS([raw], lr=0.5, max_iter=200, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        w = torch.nn.functional.softplus(raw) / math.log(2)  # raw 0 -> weight 1
        loss = pl.nll_loss(w[0] * a + w[1] * b, r, m)
        loss.backward()
        return loss

    opt.step(closure)
    w = (torch.nn.functional.softplus(raw) / math.log(2)).detach().numpy()
    return float(w[0]), float(w[1])


def fuse(s_image: np.ndarray, s_signal: np.ndarray, weights: tuple[float, float]) -> np.ndarray:
    return weights[0] * np.asarray(s_image, np.float64) + weights[1] * np.asarray(s_signal, np.float64)


# ---------------------------------------------------------------------------------------
# scores per trial
# ---------------------------------------------------------------------------------------
def image_scores_by_capture(image_run: str | Path, data: str | Path, split: str, device="cpu") -> dict[str, np.ndarray]:
    """hand image id -> the image run's (calibrated) log-worths, averaged over its copies."""
    from ..object_crop import CropSpec
    from .evaluate import score_split
    from .predict import load_checkpoint
    from .torch_data import ShardRankingDataset

    model, ckpt = load_checkpoint(image_run, device=device)
    ds = ShardRankingDataset(data, split, batch_size=64, image_size=ckpt["config"]["image_size"],
                             taxonomy=Taxonomy.from_dict(ckpt["taxonomy"]),
                             crop=CropSpec.from_config(ckpt["config"]))
    scores, _r, _m, ids, _ = score_split(model, ds, device)
    acc: dict[str, list] = {}
    for sid, s in zip(ids, scores, strict=True):
        acc.setdefault(sid.rsplit("--c", 1)[0], []).append(s)
    return {k: np.mean(v, axis=0) for k, v in acc.items()}


def signal_scores(signal_run: str | Path, trials: TrialSet, device="cpu") -> np.ndarray:
    import torch

    from .predict import load_checkpoint

    model, _ = load_checkpoint(signal_run, device=device)
    with torch.no_grad():
        return model(torch.from_numpy(trials.x).to(device)).double().cpu().numpy()


def _image_matrix(by_id: dict, hand_ids: list[str], n: int) -> tuple[np.ndarray, np.ndarray]:
    s = np.zeros((len(hand_ids), n))
    have = np.zeros(len(hand_ids), bool)
    for i, h in enumerate(hand_ids):
        if h in by_id:
            s[i], have[i] = by_id[h], True
    return s, have


def _signal_spec(signal_run: str | Path) -> dict:
    from .run_files import checkpoint_path, read_checkpoint

    return read_checkpoint(checkpoint_path(signal_run))["model_spec"]


# ---------------------------------------------------------------------------------------
# fitting a fusion
# ---------------------------------------------------------------------------------------
@dataclass
class FusionConfig:
    """``graspkit train --modality image+emg``: fuse a trained image run with a signal run."""

    data: str
    out: str
    image_run: str | None = None  # None: train one into OUT/image (from `image` below)
    signal_run: str | None = None  # None: train one into OUT/<modality> (from `signal` below)
    modality: str = "emg"  # the signal: emg | imu
    target: str = "auto"  # what the weights are fitted to: grasp_performed | rankings | auto
    split: str = "auto"  # the trials the weights are fitted on (auto: validation or val)
    device: str = "cpu"


def fit_fusion(cfg: FusionConfig, image: dict | None = None, signal: dict | None = None,
               progress: bool = True) -> dict:
    """Train what is missing, fit the weights on the validation trials, write fusion.json.

    ``image`` / ``signal``: TrainConfig fields for the runs trained here (data, out and
    modality are set by this function). Returns the fusion record.
    """
    from .config import TrainConfig
    from .train import train

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    tax = taxonomy_of(open_info(cfg.data))
    image_run = cfg.image_run
    if image_run is None:
        image_run = str(out / "image")
        train(TrainConfig(**{"progress": progress, **(image or {}), "data": cfg.data, "out": image_run,
                             "modality": "image"}))
    signal_run = cfg.signal_run
    if signal_run is None:
        signal_run = str(out / cfg.modality)
        target = cfg.target if cfg.target != "auto" else "grasp_performed" if has_performed_grasps(
            cfg.data, tax) else "rankings"
        train(TrainConfig(**{"progress": progress, "target": target, **(signal or {}), "data": cfg.data,
                             "out": signal_run, "modality": cfg.modality}))
    spec = _signal_spec(signal_run)
    split = cfg.split
    if split == "auto":
        split = next((s for s in ("validation", "val") if s in trial_splits(cfg.data)), None)
        if split is None:
            raise ValueError(f"{cfg.data} has no validation trials to fit the fusion weights on")
    trials = load_trials(cfg.data, split, spec["modality"], tax, tuple(spec["window_s"]))
    target = cfg.target
    if target == "auto":
        target = "grasp_performed" if (trials.performed >= 0).any() else "rankings"
    s_img, have = _image_matrix(image_scores_by_capture(image_run, cfg.data, split, cfg.device),
                                trials.hand_ids, tax.n)
    s_sig = signal_scores(signal_run, trials, cfg.device)
    r, m = trials.target(target)
    keep = have & m.any(axis=1)
    if not keep.any():
        raise ValueError(f"no {split} trial has both a hand image and a {target!r} target")
    w = fit_weights(s_img[keep], s_sig[keep], r[keep], m[keep])

    def nll(s):
        return float(evaluate_scores(s[keep], r[keep], m[keep], tax, quick=True)["nll"])

    record = {
        "format": FORMAT, "config": asdict(cfg), "image_run": str(Path(image_run).resolve()),
        "signal_run": str(Path(signal_run).resolve()), "modality": spec["modality"],
        "window_s": spec["window_s"], "weights": {"image": w[0], spec["modality"]: w[1]},
        "target": target, "split": split, "n_trials": int(keep.sum()),
        "nll": {"image": nll(s_img), spec["modality"]: nll(s_sig), "fused": nll(fuse(s_img, s_sig, w))},
        "taxonomy": tax.to_dict(), "data": str(Path(cfg.data).resolve()),
    }
    write_atomic(out / FUSION_JSON, json.dumps(record, indent=2) + "\n")
    return record


def read_fusion(path: str | Path) -> dict | None:
    """The fusion record of a fusion folder (or its fusion.json); None if it is none."""
    p = Path(path)
    p = p / FUSION_JSON if p.is_dir() else p
    if not p.is_file():
        return None
    rec = json.loads(p.read_text(encoding="utf-8"))
    return rec if rec.get("format") == FORMAT else None


# ---------------------------------------------------------------------------------------
# the modalities side by side, on the same held-out trials
# ---------------------------------------------------------------------------------------
def compare_on_trials(data: str | Path, split: str = "test", *, image_run=None, signal_runs: dict | None = None,
                      fusion: dict | None = None, device: str = "cpu") -> dict:
    """Every modality on the same ``split`` trials: against the labellers' rankings (AO, NLL,
    ...) and against the grasp performed (top-1, NLL, mean rank), beside chance, the
    image-blind baseline, the kind and kind+orientation lookups and the labellers' ceiling.

    ``signal_runs``: modality -> run; ``fusion``: a :func:`fit_fusion` record (its runs are
    added). A modality whose window holds (almost) no data, the recording ending before it
    begins, is marked ``"informative": False`` with the reason; one whose window is only
    partly recorded keeps its numbers with a note saying so (the start of a reach already
    tells grasps apart: the paper-scale demo's 0.36 s after the cue, 24 % of the window, gave
    EMG a performed-grasp top-1 of 0.89).
    """
    tax = taxonomy_of(open_info(data))
    runs = dict(signal_runs or {})
    if fusion is not None:
        image_run = image_run or fusion["image_run"]
        runs.setdefault(fusion["modality"], fusion["signal_run"])
    first = next(iter(runs.values()), None)
    spec = _signal_spec(first) if first else {"modality": "emg", "window_s": [0.0, 1.5]}
    base = load_trials(data, split, spec["modality"], tax, tuple(spec["window_s"]))
    keep = base.mask.any(axis=1)
    scores: dict[str, np.ndarray] = {}
    notes: dict[str, str] = {}
    silent: set[str] = set()  # modalities with no data in their window
    if image_run is not None:
        s_img, have = _image_matrix(image_scores_by_capture(image_run, data, split, device), base.hand_ids, tax.n)
        keep &= have
        scores["image"] = s_img
    for mod, run in runs.items():
        sp = _signal_spec(run)
        ts = base if sp["modality"] == base.modality and list(sp["window_s"]) == list(base.window_s) else \
            load_trials(data, split, sp["modality"], tax, tuple(sp["window_s"]))
        scores[mod] = signal_scores(run, ts, device)
        cov = window_coverage(ts.x)
        win = f"the {sp['modality'].upper()} window {sp['window_s'][0]:g}-{sp['window_s'][1]:g} s after the cue"
        if cov < NO_DATA_COVERAGE:
            notes[mod] = (f"{win} holds data for {100 * cov:.0f} % of its samples: the recordings end before it "
                          "begins, so this modality cannot help by construction")
            silent.add(mod)
        elif cov < PARTIAL_COVERAGE:
            notes[mod] = (f"{win} holds data for {100 * cov:.0f} % of its samples (the recordings end before the "
                          "window does): the model sees only the start of the reach")
    if fusion is not None:
        w = (fusion["weights"]["image"], fusion["weights"][fusion["modality"]])
        scores[f"image+{fusion['modality']}"] = fuse(scores["image"], scores[fusion["modality"]], w)
    if not keep.any():
        raise ValueError(f"no {split} trial has rankings (and a hand image) to compare on")
    sel = base.select(keep)
    train = load_trials(data, "train", base.modality, tax, base.window_s)
    tr_r = [_rows(train.rankings[i], train.mask[i]) for i in range(len(train))]
    te_r = [_rows(sel.rankings[i], sel.mask[i]) for i in range(len(sel))]
    kinds = [object_kind(o) for o in train.object_ids], [object_kind(o) for o in sel.object_ids]
    table: dict[str, dict] = {}
    for name, s in scores.items():
        ss = s[keep]
        m = evaluate_scores(ss, sel.rankings, sel.mask, tax)
        table[name] = {
            "rankings": m,
            "grasp_performed": performed_grasp_metrics(ss, sel.performed),
            "informative": name not in silent, **({"note": notes[name]} if name in notes else {}),
        }
    ref = evaluate_scores(np.zeros((len(sel), tax.n)), sel.rankings, sel.mask, tax)
    baselines = {
        "chance": ref["chance_ao"],
        "image-blind": label_frequency(tr_r, te_r, tax.n),
        "kind lookup": group_lookup(kinds[0], tr_r, kinds[1], te_r, tax.n),
        "kind+orientation lookup": group_lookup(list(zip(kinds[0], train.orientations, strict=True)), tr_r,
                                                list(zip(kinds[1], sel.orientations, strict=True)), te_r, tax.n),
        "labellers' ceiling": float(np.mean([labeller_ceiling_ao(np.asarray(r)) for r in te_r if len(r) > 1])),
        "consensus": ref["consensus_ao"],
    }
    return {"split": split, "n_trials": int(keep.sum()),
            "n_trials_with_grasp_performed": int((sel.performed >= 0).sum()),
            "modalities": table, "baselines_ao": baselines,
            "fusion": {k: fusion[k] for k in ("weights", "target", "split")} if fusion else None}


def _rows(r: np.ndarray, m: np.ndarray) -> list[list[int]]:
    return [list(map(int, x)) for x in r[m]]


def format_comparison(c: dict) -> str:
    def pct(x):
        return "   n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:6.2f}"

    with_g = c.get("n_trials_with_grasp_performed")
    lines = [f"{c['split']}: {c['n_trials']} trials" + (f" ({with_g} with the grasp performed)" if with_g is not None else ""),
             f"{'predictor':<26}{'AO %':>8}{'NLL':>7}{'performed top-1 %':>19}{'rank':>6}"]
    for name, v in c["modalities"].items():
        g = v["grasp_performed"] or {}
        lines.append(f"{name:<26}{pct(v['rankings']['ao']):>8}{v['rankings']['nll']:>7.3f}"
                     f"{pct(g.get('top1')):>19}{g.get('mean_rank', math.nan):>6.2f}"
                     + ("   (cannot help: see note)" if not v["informative"] else ""))
    for name, ao in c["baselines_ao"].items():
        lines.append(f"{name:<26}{pct(ao):>8}")
    for name, v in c["modalities"].items():
        if "note" in v:
            lines.append(f"note ({name}): {v['note']}")
    if c.get("fusion"):
        f = c["fusion"]
        lines.append("fusion weights " + ", ".join(f"{k} {w:.3f}" for k, w in f["weights"].items())
                     + f" (fitted on {f['split']} against {f['target']})")
    return "\n".join(lines)

"""Exporting a trained run as a self-describing model for ONNX Runtime or TorchScript.

What a controller on a small computer needs from a model file, and how it gets it here:

* **The same numbers as the run.** The whole :class:`~.models.GraspNet` forward is exported
  (``prepare``'s grey/standardise steps, the backbone, the head, the division by the
  temperature fitted on the validation split), plus the softmax, so the file's
  ``probabilities`` output is the calibrated P(grasp ranked first) that ``graspkit predict``
  prints. :func:`export_run` checks it on the test split (max abs difference against torch).
* **Any batch size.** The batch dimension is dynamic (a live loop runs 1, a test split 64).
* **What the numbers mean, inside the file.** :func:`export_metadata` writes the grasp ids and
  names, the input size, the preprocessing done *outside* the model
  (:func:`dataset.shard_reader.preprocess`), the head, the temperature and the run's
  provenance (dataset fingerprint, config) as JSON: ONNX ``metadata_props["graspkit"]``,
  TorchScript's extra file ``graspkit.json``. :mod:`.exported` reads it back.
* **int8 where it pays.** :func:`quantize_onnx` uses ONNX Runtime's static (QDQ, calibrated
  on validation images) or dynamic quantisation; :func:`export_run` measures the AO the
  quantised file loses on the test split and records both numbers in its metadata.

ONNX goes through torch's ``torch.export``-based exporter (``dynamo=True``, which needs
``onnxscript``); torch has marked TorchScript deprecated, so ONNX is the format to deploy
and TorchScript is there for C++/LibTorch users who want it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..object_crop import CropSpec
from ..plackett_luce import top1_probabilities
from ..shard_reader import MEAN, STD
from .exported import (
    EXPORT_FORMAT,
    INPUT_NAME,
    METADATA_KEY,
    OUTPUT_NAMES,
    TORCHSCRIPT_EXTRA,
    open_exported,
)

FORMATS = ("onnx", "torchscript")
INT8_METHODS = ("static", "dynamic")
SUFFIX = {"onnx": ".onnx", "torchscript": ".pt"}
OPSET = 18
#: the exported probabilities must match torch's within this on the test split
TOLERANCE = 1e-5


@dataclass
class ExportResult:
    path: Path
    format: str
    metadata: dict
    checks: dict = field(default_factory=dict)

    def summary(self) -> str:
        lines = [f"wrote {self.path} ({self.format}{', int8 ' + self.metadata['int8']['method'] if self.metadata.get('int8') else ''}, "
                 f"{self.path.stat().st_size / 1e6:.2f} MB, input {self.metadata['input']['image_size']} px)"]
        c = self.checks
        if c.get("skipped"):
            lines.append(f"not checked: {c['skipped']}")
        elif c:
            if "max_abs_diff" in c:
                what = "the float model's" if self.metadata.get("int8") else "max"
                lines.append(f"checked on the {c['split']} split ({c['images']} images): {what} |p_exported - p_torch| = "
                             f"{c['max_abs_diff']:.2e} ({'within' if c['max_abs_diff'] <= TOLERANCE else 'ABOVE'} "
                             f"the {TOLERANCE:g} tolerance)")
            if "ao_int8" in c:
                lines.append(f"int8 cost on the {c['split']} split: AO {c['ao_float']:.4f} (float) -> "
                             f"{c['ao_int8']:.4f} (int8), {c['ao_int8'] - c['ao_float']:+.4f}; max |p_int8 - p_torch| = "
                             f"{c['max_abs_diff_int8']:.3f}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# the model as exported and what the file says about it
# ---------------------------------------------------------------------------------------
def exportable(model):
    """``model`` (a GraspNet) with the softmax added: image -> (log_worths, probabilities)."""
    import torch
    from torch import nn

    class WithProbabilities(nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, image):
            s = self.net(image)
            return s, torch.softmax(s, dim=1)

    return WithProbabilities(model).eval()


def export_metadata(ckpt: dict, *, run: str | Path, checkpoint: str, fmt: str) -> dict:
    """The JSON an exported file carries (see the module doc); plain values only."""
    spec = ckpt["model_spec"]
    tax = ckpt["taxonomy"]
    size = int(ckpt["config"]["image_size"])
    crop = CropSpec.from_config(ckpt["config"])
    temperature = float(ckpt.get("temperature") or 1.0)
    try:
        from importlib.metadata import version

        gk_version = version("graspkit")
    except Exception:  # noqa: BLE001 - a source checkout without an installed graspkit
        gk_version = "unknown"
    grasps = tax["grasps"]
    return {
        "format": EXPORT_FORMAT,
        "version": 1,
        "runtime_format": fmt,
        "grasp_ids": [g["id"] for g in grasps],
        "grasp_names": [g.get("name", g["id"]) for g in grasps],
        "taxonomy": tax,
        "input": {
            "name": INPUT_NAME, "shape": ["batch", 3, size, size], "dtype": "float32", "layout": "NCHW",
            "image_size": size,
            # the picture cut to the object's square first (dataset.object_crop.apply_crop)
            "crop": crop.to_dict(),
            "preprocessing": {
                "function": "dataset.shard_reader.preprocess",
                "steps": ["RGB uint8 (H, W, 3)",
                          *([f"cut to the square around the object's box, side {crop.margin:g} x its longer "
                             "side, filled with the picture's border median outside it"] if crop.active else []),
                          f"resize to {size}x{size} (cv2.INTER_AREA when shrinking, cv2.INTER_LINEAR when enlarging)",
                          "divide by 255", "subtract mean, divide by std (per channel, RGB order)",
                          "transpose to CHW float32"],
                "mean": [float(v) for v in MEAN], "std": [float(v) for v in STD],
            },
        },
        "inside_model": {"colour": spec.get("colour", "rgb"), "standardize": bool(spec.get("standardize", False)),
                         "temperature": temperature},
        "outputs": {
            OUTPUT_NAMES[0]: "Plackett-Luce log-worths, one per grasp (taxonomy order), already divided by the temperature",
            OUTPUT_NAMES[1]: "softmax(log_worths): P(grasp ranked first) under the Plackett-Luce model, calibrated",
        },
        "head": spec["head"],
        "backbone": spec["backbone"],
        "temperature": temperature,
        "calibrated": bool(ckpt.get("temperature")),
        "calibration": ckpt.get("calibration"),
        "provenance": {
            "run": str(run), "checkpoint": checkpoint, "epoch": ckpt.get("epoch"),
            "best_epoch": ckpt.get("best_epoch"), "best_val_nll": ckpt.get("best_val_nll"),
            "dataset": ckpt.get("dataset"), "config": ckpt.get("config"),
            "torch_version": str(ckpt.get("torch_version", "")),
            "exported_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "graspkit_version": gk_version,
        },
        "int8": None,
        "checks": {},
    }


# ---------------------------------------------------------------------------------------
# writers
# ---------------------------------------------------------------------------------------
def write_onnx(model, meta: dict, path: str | Path, opset: int = OPSET) -> Path:
    """``model`` (a GraspNet) as ONNX with a dynamic batch and ``meta`` in its metadata."""
    import torch

    try:
        import onnx  # noqa: F401 - the metadata is written with it
        import onnxscript  # noqa: F401 - torch's exporter needs it; say so before it starts
    except ImportError as exc:
        raise ValueError(f"exporting to ONNX needs the `export` extra ({exc}): "
                         "pip install 'graspkit[export]'") from None
    path = Path(path)
    size = int(meta["input"]["image_size"])
    net = exportable(model)
    example = torch.zeros(2, 3, size, size)
    batch = torch.export.Dim("batch", min=1, max=4096)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's own chatter; failures still raise
        program = torch.onnx.export(net, (example,), input_names=[INPUT_NAME], output_names=list(OUTPUT_NAMES),
                                    dynamic_shapes={"image": {0: batch}}, opset_version=opset, dynamo=True,
                                    verbose=False)
    program.save(str(path))
    set_onnx_metadata(path, meta)
    return path


def set_onnx_metadata(path: str | Path, meta: dict) -> None:
    """Write ``meta`` into the ONNX file's ``metadata_props`` (and the handy plain keys)."""
    import onnx

    m = onnx.load(str(path))
    props = {METADATA_KEY: json.dumps(meta), "grasp_ids": ",".join(meta["grasp_ids"]),
             "image_size": str(meta["input"]["image_size"])}
    keep = [p for p in m.metadata_props if p.key not in props]
    del m.metadata_props[:]
    for p in keep:
        m.metadata_props.add(key=p.key, value=p.value)
    for k, v in props.items():
        m.metadata_props.add(key=k, value=v)
    m.producer_name = "graspkit"
    onnx.save(m, str(path))


def write_torchscript(model, meta: dict, path: str | Path) -> Path:
    """``model`` traced to TorchScript, ``meta`` as its extra file ``graspkit.json``."""
    import torch

    path = Path(path)
    size = int(meta["input"]["image_size"])
    net = exportable(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit's deprecation notice (module doc) and tracer notes
        traced = torch.jit.trace(net, torch.zeros(2, 3, size, size), check_trace=False)
        torch.jit.save(traced, str(path), _extra_files={TORCHSCRIPT_EXTRA: json.dumps(meta)})
    return path


def quantize_onnx(src: str | Path, dst: str | Path, method: str = "static", calibration: np.ndarray | None = None) -> Path:
    """int8 copy of the float ONNX file ``src``: ``static`` (QDQ, per-channel weights, activations
    calibrated on ``calibration`` images (N, 3, S, S)) or ``dynamic`` (weights int8, activations
    quantised per batch at run time; no images needed)."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quant_pre_process,
        quantize_dynamic,
        quantize_static,
    )

    if method not in INT8_METHODS:
        raise ValueError(f"--int8 {method!r}: choose one of {', '.join(INT8_METHODS)}")
    dst = Path(dst)
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        with warnings.catch_warnings(), _quiet_root_logger():
            warnings.simplefilter("ignore")
            quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        if method == "dynamic":
            with _quiet_root_logger():
                quantize_dynamic(str(pre), str(dst), weight_type=QuantType.QInt8)
            return dst
        if calibration is None or len(calibration) == 0:
            raise ValueError("static int8 quantisation needs calibration images (the run's validation split)")

        class Reader(CalibrationDataReader):
            def __init__(self, x: np.ndarray):
                self._it = iter([{INPUT_NAME: x[i : i + 1]} for i in range(len(x))])

            def get_next(self):
                return next(self._it, None)

        with _quiet_root_logger():
            quantize_static(str(pre), str(dst), Reader(np.asarray(calibration, dtype=np.float32)),
                            quant_format=QuantFormat.QDQ, per_channel=True, weight_type=QuantType.QInt8,
                            activation_type=QuantType.QUInt8)
    return dst


@contextlib.contextmanager
def _quiet_root_logger():
    """ONNX Runtime's quantiser logs notes through the root logger (e.g. per-channel axes of
    1-D weights it keeps per-tensor); the export's summary says what matters."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)


# ---------------------------------------------------------------------------------------
# checking on a split
# ---------------------------------------------------------------------------------------
def split_batches(data: str | Path, split: str, image_size: int, taxonomy, batch_size: int = 32,
                  limit: int | None = None, crop=None):
    """(images (B, 3, S, S) float32, rankings, mask) batches of a split, preprocessed as the
    trainer does (``crop``: the run's :class:`~dataset.object_crop.CropSpec`); ``limit``: stop
    after about that many images."""
    from .torch_data import ShardRankingDataset

    ds = ShardRankingDataset(data, split, batch_size=batch_size, image_size=image_size, taxonomy=taxonomy,
                             crop=crop)
    seen = 0
    for b in ds:
        yield b["image"].numpy(), b["rankings"].numpy(), b["mask"].numpy()
        seen += len(b["image"])
        if limit is not None and seen >= limit:
            return


def _split_available(data: Path | None, split: str) -> str | None:
    """None when ``data`` has ``split``; else why not (for the 'not checked' line)."""
    from ..folder import list_shards

    if data is None:
        return "the run records no dataset path; give --data"
    if not (Path(data) / "meta" / "info.json").is_file():
        return f"the run's dataset {data} is not on this computer; give --data"
    try:
        list_shards(data, split)
    except (FileNotFoundError, ValueError) as exc:
        return f"no {split} split in {data} ({exc})"
    return None


def compare_on_split(torch_model, files: dict[str, Path], data: Path, split: str, image_size: int, taxonomy,
                     crop=None) -> dict:
    """Run torch and every file of ``files`` (label -> path) over ``split``: the max abs
    difference of each file's probabilities from torch's, and each one's AO."""
    import torch

    from .metrics import evaluate_scores

    runners = {label: open_exported(p) for label, p in files.items()}
    scores: dict[str, list[np.ndarray]] = {"torch": [], **{k: [] for k in runners}}
    ranks, masks = [], []
    with torch.no_grad():
        for x, r, m in split_batches(data, split, image_size, taxonomy, crop=crop):
            scores["torch"].append(torch_model(torch.from_numpy(x)).numpy())
            for label, ex in runners.items():
                scores[label].append(ex.log_worths(x))
            ranks.append(r)
            masks.append(m)
    R = max(r.shape[1] for r in ranks)
    rankings = np.concatenate([np.pad(r, ((0, 0), (0, R - r.shape[1]), (0, 0)), constant_values=-1) for r in ranks])
    mask = np.concatenate([np.pad(m, ((0, 0), (0, R - m.shape[1]))) for m in masks])
    out: dict = {"split": split, "images": int(len(rankings))}
    probs = {}
    for label, parts in scores.items():
        s = np.concatenate(parts).astype(np.float64)
        probs[label] = top1_probabilities(s)
        out[f"ao_{label}"] = float(evaluate_scores(s, rankings, mask, taxonomy, quick=True)["ao"])
    for label in runners:
        out[f"max_abs_diff_{label}"] = float(np.abs(probs[label] - probs["torch"]).max())
    return out


# ---------------------------------------------------------------------------------------
# the one entry point
# ---------------------------------------------------------------------------------------
def default_out(run: str | Path, fmt: str, int8: str | None) -> Path:
    run = Path(run)
    folder = run if run.is_dir() else run.parent
    name = "model" + (".int8" if int8 else "") + SUFFIX[fmt]
    return folder / "export" / name


def export_run(
    run: str | Path,
    fmt: str = "onnx",
    out: str | Path | None = None,
    *,
    int8: str | None = None,
    checkpoint: str = "best",
    data: str | Path | None = None,
    check: bool = True,
    check_split: str = "test",
    calibration_split: str = "val",
    calibration_images: int = 128,
    opset: int = OPSET,
) -> ExportResult:
    """Write ``run``'s model as ``fmt`` (``onnx``/``torchscript``) to ``out`` (default
    ``RUN/export/model[.int8].onnx|.pt``); ``int8``: ``static``/``dynamic`` quantisation
    (ONNX only). With ``check`` the file is run on ``check_split`` of the run's dataset (or
    ``data``): the max abs difference of its probabilities from torch's, and for int8 the AO
    of the float and the int8 model, go into the file's metadata and the result."""
    from .predict import load_checkpoint

    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    if int8 is not None and fmt != "onnx":
        raise ValueError("--int8 quantises with ONNX Runtime: use it with --format onnx")
    if int8 is not None and int8 not in INT8_METHODS:
        raise ValueError(f"--int8 {int8!r}: choose one of {', '.join(INT8_METHODS)}")
    model, ckpt = load_checkpoint(run, which=checkpoint)
    from ..taxonomy import Taxonomy

    tax = Taxonomy.from_dict(ckpt["taxonomy"])
    size = int(ckpt["config"]["image_size"])
    crop = CropSpec.from_config(ckpt["config"])
    out = Path(out) if out is not None else default_out(run, fmt, int8)
    if out.suffix != SUFFIX[fmt]:
        raise ValueError(f"--out {out}: a {fmt} file ends in {SUFFIX[fmt]}")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = export_metadata(ckpt, run=run, checkpoint=checkpoint, fmt=fmt)
    data_path = Path(data) if data is not None else (Path(ckpt["dataset"]["path"]) if ckpt.get("dataset") else None)
    checks: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        if fmt == "torchscript":
            target = write_torchscript(model, meta, Path(tmp) / "model.pt")
        else:
            target = write_onnx(model, meta, Path(tmp) / "float.onnx", opset=opset)
        files = {"exported": target}
        if int8 is not None:
            calib = None
            if int8 == "static":
                why = _split_available(data_path, calibration_split)
                if why is not None:
                    raise ValueError(f"static int8 calibrates on the {calibration_split} split's images, but {why}; "
                                     "or use --int8 dynamic (no images needed)")
                calib = np.concatenate([x for x, _, _ in split_batches(data_path, calibration_split, size, tax,
                                                                       limit=calibration_images, crop=crop)]
                                       )[:calibration_images]
            qpath = quantize_onnx(target, Path(tmp) / "int8.onnx", int8, calib)
            meta["int8"] = {"method": int8, "calibration": (
                {"split": calibration_split, "images": int(len(calib)), "method": "MinMax, per-channel weights (QDQ)"}
                if calib is not None else None)}
            files["int8"] = qpath
        if check:
            why = _split_available(data_path, check_split)
            if why is not None:
                checks = {"skipped": why}
            else:
                checks = compare_on_split(model, files, data_path, check_split, size, tax, crop=crop)
                checks["max_abs_diff"] = checks.pop("max_abs_diff_exported")
                checks["ao_float"] = checks.pop("ao_exported")
                checks["dataset_fingerprint"] = _fingerprint(data_path)
        meta["checks"] = checks
        final = files.get("int8", target)
        if fmt == "onnx":
            set_onnx_metadata(final, meta)
        else:
            write_torchscript(model, meta, final)
        shutil.move(str(final), out)
    return ExportResult(out, fmt, meta, checks)


def _fingerprint(data: Path) -> str | None:
    from ..folder import dataset_fingerprint

    try:
        return dataset_fingerprint(data)
    except (OSError, ValueError):
        return None

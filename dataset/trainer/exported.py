"""Running an exported model file (``graspkit export``): ONNX through ONNX Runtime,
TorchScript through torch.

Torch-free for ONNX on purpose: the small computer in a prosthesis needs ``onnxruntime``,
NumPy and OpenCV (:func:`dataset.shard_reader.preprocess`), not torch. The file says what
it is (:func:`read_metadata`), so a model file handed over alone is enough to predict.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from pathlib import Path

import numpy as np

from ..object_crop import CropSpec
from ..taxonomy import Taxonomy

EXPORT_FORMAT = "graspkit.exported-model"
METADATA_KEY = "graspkit"  # ONNX metadata_props key holding the JSON
TORCHSCRIPT_EXTRA = "graspkit.json"  # TorchScript extra file holding the JSON
INPUT_NAME = "image"
OUTPUT_NAMES = ("log_worths", "probabilities")


def _torchscript_extra(path: Path) -> str | None:
    """The zip member name of a TorchScript file's ``graspkit.json``; None for other files."""
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError):
        return None
    hits = [n for n in names if n.endswith("/extra/" + TORCHSCRIPT_EXTRA)]
    return hits[0] if hits and any("/code/" in n for n in names) else None


def exported_kind(path: str | Path) -> str | None:
    """``"onnx"`` or ``"torchscript"`` for a file ``graspkit export`` wrote; None otherwise
    (a run folder, a checkpoint)."""
    path = Path(path)
    if not path.is_file():
        return None
    if path.suffix.lower() == ".onnx":
        return "onnx"
    return "torchscript" if _torchscript_extra(path) else None


def _ort(path: Path):
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise ValueError(f"{path}: running an ONNX model needs ONNX Runtime ({exc}); "
                         "pip install 'graspkit[deploy]'") from None
    return ort


def _onnx_session(path: Path, opts=None, providers=("CPUExecutionProvider",)):
    ort = _ort(path)
    try:
        return ort.InferenceSession(str(path), sess_options=opts, providers=list(providers))
    except Exception as exc:  # noqa: BLE001 - ORT raises its own types; re-raised with the file named
        raise ValueError(f"{path} is not a readable ONNX model ({str(exc).splitlines()[0]})") from None


def _checked(meta_text: str | bytes | None, path: Path) -> dict:
    if meta_text is None:
        raise ValueError(f"{path} has no graspkit metadata: export it with `graspkit export RUN`")
    meta = json.loads(meta_text)
    if meta.get("format") != EXPORT_FORMAT:
        raise ValueError(f"{path}: its metadata is not {EXPORT_FORMAT!r}")
    return meta


def read_metadata(path: str | Path) -> dict:
    """The JSON an exported file carries (:func:`dataset.trainer.export.export_metadata`)."""
    path = Path(path)
    kind = exported_kind(path)
    if kind == "torchscript":
        with zipfile.ZipFile(path) as z:
            return _checked(z.read(_torchscript_extra(path)), path)
    if kind == "onnx":
        return _checked(_onnx_session(path).get_modelmeta().custom_metadata_map.get(METADATA_KEY), path)
    raise ValueError(f"{path} is not a model file of `graspkit export` (.onnx or TorchScript .pt)")


class ExportedModel:
    """An exported file, ready to run. ``log_worths(x)`` / ``probabilities(x)`` take
    preprocessed images (B, 3, S, S) float32 (:func:`dataset.shard_reader.preprocess`).

    ``threads``: intra-op threads (ONNX Runtime's ``intra_op_num_threads``, torch's
    ``set_num_threads``); None leaves the runtime's default (all cores). ``device``:
    ``cpu`` or ``cuda`` (ONNX Runtime's CUDA execution provider, where installed)."""

    def __init__(self, path: str | Path, *, device: str = "cpu", threads: int | None = None):
        self.path = Path(path)
        self.kind = exported_kind(self.path)
        if self.kind is None:
            raise ValueError(f"{path} is not a model file of `graspkit export` (.onnx or TorchScript .pt)")
        self.device = device
        if self.kind == "onnx":
            ort = _ort(self.path)
            opts = ort.SessionOptions()
            if threads is not None:
                opts.intra_op_num_threads = int(threads)
                opts.inter_op_num_threads = 1
            providers = ["CPUExecutionProvider"]
            if device.startswith("cuda"):
                if "CUDAExecutionProvider" not in ort.get_available_providers():
                    raise ValueError(f"--device {device}: this ONNX Runtime has no CUDA execution provider "
                                     "(pip install onnxruntime-gpu)")
                providers = ["CUDAExecutionProvider", "CPUExecutionProvider"]
            self._sess = _onnx_session(self.path, opts, providers)
            self.providers = self._sess.get_providers()
            self.meta = _checked(self._sess.get_modelmeta().custom_metadata_map.get(METADATA_KEY), self.path)
        else:
            import torch

            if threads is not None:
                torch.set_num_threads(int(threads))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # torch.jit's deprecation notice (see dataset.trainer.export)
                self._module = torch.jit.load(str(self.path), map_location=device).eval()
            self.providers = [f"torch.jit ({device})"]
            self.meta = read_metadata(self.path)
        self.taxonomy = Taxonomy.from_dict(self.meta["taxonomy"])
        self.image_size = int(self.meta["input"]["image_size"])
        self.crop = CropSpec.from_config(self.meta["input"].get("crop"))

    @property
    def name(self) -> str:
        int8 = self.meta.get("int8")
        return f"{self.path.name} ({self.kind}{', int8' if int8 else ''})"

    def log_worths(self, x: np.ndarray) -> np.ndarray:
        """(B, n) float32 calibrated log-worths."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if self.kind == "onnx":
            return self._sess.run([OUTPUT_NAMES[0]], {INPUT_NAME: x})[0]
        import torch

        with torch.no_grad():
            s, _p = self._module(torch.from_numpy(x).to(self.device))
        return s.float().cpu().numpy()

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """(B, n) P(grasp ranked first), the file's own softmax output."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if self.kind == "onnx":
            return self._sess.run([OUTPUT_NAMES[1]], {INPUT_NAME: x})[0]
        import torch

        with torch.no_grad():
            _s, p = self._module(torch.from_numpy(x).to(self.device))
        return p.float().cpu().numpy()


def open_exported(path: str | Path, *, device: str = "cpu", threads: int | None = None) -> ExportedModel:
    return ExportedModel(path, device=device, threads=threads)

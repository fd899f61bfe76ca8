"""Live grasp prediction from a camera of the devices file (``graspkit predict MODEL --live``).

The loop, on one thread:

1. wait for a frame from the camera's queue, then take every frame that is waiting and keep
   only the newest (:func:`take_newest`): the model never works through a backlog, so what
   it says is about now; the older ones are counted (``stale``);
2. decode and preprocess it as ``graspkit predict`` does a photo, run the model (a run, an
   ONNX or a TorchScript file: :func:`dataset.trainer.predictor.open_model`);
3. publish ``/model/grasp_probabilities`` (:mod:`.messages`) to the Foxglove live view and,
   with ``out``, into an MCAP file (the recorder's writer) beside the frame it saw, both on
   the recorder's clock (host monotonic time mapped to UTC by a :class:`ClockAnchor`);
4. hand the prediction to every hook (:class:`PredictionHook`): a hook may publish topics of
   its own with the same timestamps (the EMG fusion is meant to be one) or drive a
   controller in-process.

The camera comes from the devices file through the device factory, so a webcam, a video file
played as one, or a simulated camera (``simulate``) are the same to the loop.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acquisition import mcap_io as mio
from acquisition.config import DevicesConfig, load_config
from acquisition.devices.base import Device, DeviceError, Frame, FrameSource, host_now_ns
from acquisition.factory import build_device
from augment.segment import object_box
from dataset.taxonomy import Taxonomy
from dataset.trainer.predictor import frame_input_cut, open_model
from dataset.trial_files import device_topic

from .config import LivePredictConfig
from .messages import GRASP_SCHEMA, GRASP_TOPIC, grasp_message
from .stats import LiveStats

IMAGE_SCHEMA = "foxglove.CompressedImage"


@dataclass
class FramePrediction:
    """One prediction, as hooks see it. Times are host monotonic ns (``host_now_ns``);
    ``log_ns`` is the capture time on the file's UTC axis, the message's log time."""

    seq: int
    device: str
    frame: Frame
    capture_ns: int  # receipt minus the camera's latency (devices file latency_ms)
    ready_ns: int  # probabilities ready
    log_ns: int
    taxonomy: Taxonomy
    log_worths: np.ndarray
    probabilities: np.ndarray
    message: dict


class PredictionHook:
    """Something that acts on each prediction: publishes more topics (e.g. the image
    probabilities fused with the armband's EMG evidence), or drives a controller.

    ``devices``: further devices of the devices file it reads (opened with the camera, and
    simulated with it under ``simulate``); ``topics()``: the ``(topic, JSON schema)`` it
    publishes; ``start`` gets the opened devices by name; ``on_prediction`` returns the
    messages to publish now, as ``(topic, dict)``, stamped like the prediction. It runs on the
    loop's thread: keep it short, or hand the work to a thread of its own."""

    devices: tuple[str, ...] = ()

    def topics(self) -> Sequence[tuple[str, dict]]:
        return ()

    def start(self, devices: dict[str, Device]) -> None:
        return None

    def on_prediction(self, p: FramePrediction) -> Iterable[tuple[str, dict]]:
        return ()

    def close(self) -> None:
        return None


class CallbackHook(PredictionHook):
    """``fn(prediction)`` on every prediction; what it returns (``(topic, dict)`` pairs or None)
    is published, on the topics ``topics`` declares."""

    def __init__(self, fn: Callable[[FramePrediction], Iterable[tuple[str, dict]] | None],
                 topics: Sequence[tuple[str, dict]] = (), devices: Sequence[str] = ()):
        self._fn = fn
        self._topics = tuple(topics)
        self.devices = tuple(devices)

    def topics(self) -> Sequence[tuple[str, dict]]:
        return self._topics

    def on_prediction(self, p: FramePrediction) -> Iterable[tuple[str, dict]]:
        return self._fn(p) or ()


def take_newest(cam: FrameSource, timeout: float) -> tuple[Frame | None, list[Frame]]:
    """The newest frame waiting (waiting up to ``timeout`` s for one) and the older ones it
    replaced, which the model will not see."""
    f = cam.read(timeout)
    if f is None:
        return None, []
    older: list[Frame] = []
    while True:
        g = cam.read(0)
        if g is None:
            return f, older
        older.append(f)
        f = g


def pick_device(config: DevicesConfig, name: str | None, type_: str, option: str, none_message: str) -> str:
    """Device ``name`` of the devices file (named by ``option`` in the error), or its only
    device of type ``type_``; ``none_message`` (formatted with ``n`` and ``names``) otherwise."""
    if name is not None:
        if name not in config.devices:
            raise ValueError(f"{option} {name}: the devices file has no such device (devices: "
                             f"{', '.join(config.devices)})")
        return name
    found = [n for n, c in config.devices.items() if c.type == type_]
    if len(found) != 1:
        raise ValueError(none_message.format(n="no" if not found else len(found), names=", ".join(config.devices)))
    return found[0]


def pick_armband(config: DevicesConfig, name: str | None) -> str:
    """The armband for the fusion: ``name``, or the devices file's only myo-type device."""
    return pick_device(config, name, "myo", "--armband", "--fusion needs an armband: the devices file has {n} "
                       "myo-type devices (devices: {names}); name one with --armband")


def pick_camera(config: DevicesConfig, name: str | None) -> str:
    """The camera to read: ``name``, or the devices file's only webcam-type device."""
    return pick_device(config, name, "webcam", "--device", "say which camera to read with --device NAME (the "
                       "devices file has {n} webcam-type devices: {names})")


def _open(name: str, config: DevicesConfig, simulate: bool) -> Device:
    dev = build_device(name, config, simulated=simulate)
    dev.connect()
    return dev


def _not_a_stream(name: str, dev: Device, config: DevicesConfig) -> str:
    typ = config.devices[name].type
    return (f"--device {name} is a {typ} ({type(dev).__name__}): it takes photos on command and gives no "
            "video stream graspkit can read, so it cannot feed a live model. Put the palm camera in the devices "
            f"file as a webcam-type device (a USB/UVC camera, or a video file to replay), e.g. [devices.{name}] "
            'type = "webcam", device = "0"')


class _Publisher:
    """The MCAP file (which passes every message on to the live view) or the live view alone."""

    def __init__(self, writer: mio.TrialWriter | None, live, anchor: mio.ClockAnchor):
        self.writer, self.live, self.anchor = writer, live, anchor

    def image(self, topic: str, f: Frame, log_mono: int, frame_id: str) -> None:
        if self.writer is not None:
            self.writer.image(topic, f.data, log_mono, f.host_ns, frame_id=frame_id, fmt=f.format, seq=f.seq or 0)
        elif self.live is not None:
            self.live.image(topic, f.data, self.anchor.to_utc(log_mono), frame_id, f.format)

    def json(self, topic: str, obj: dict, log_mono: int, pub_mono: int, seq: int = 0) -> None:
        if self.writer is not None:
            self.writer.json(topic, obj, log_mono, pub_mono, seq)
        elif self.live is not None:
            self.live.message(topic, json.dumps(obj, separators=(",", ":")).encode(), self.anchor.to_utc(log_mono))

    def event(self, type_: str, mono_ns: int, **fields: Any) -> None:
        self.json(mio.EVENTS, {"type": type_, **fields}, mono_ns, mono_ns)


@dataclass
class LiveResult:
    summary: dict
    out: Path | None
    model: str
    device: str
    stopped: str  # "seconds", "interrupted", "camera ended", "stop event"
    view_url: str | None = None
    messages: int = 0


def _start_view(address: str | None, topics):
    from acquisition.live import LiveSettings, LiveSink, parse_address

    host, port = parse_address(address)
    return LiveSink(host, port, settings=LiveSettings(), topics=topics, name="graspkit predict --live")


def run_live(model_path: str | Path, cfg: LivePredictConfig, *, hooks: Sequence[PredictionHook] = (),
             checkpoint: str = "best", device: str = "cpu", stop: threading.Event | None = None,
             progress: Callable[[str], None] | None = None, on_view: Callable[[str], None] | None = None,
             config: DevicesConfig | None = None) -> LiveResult:
    """Run the loop (module doc) until ``cfg.seconds``, ``stop``, Ctrl-C or the camera's end.

    ``progress`` gets a status line every ``cfg.status_interval_s``; ``on_view`` the live
    view's URL once it serves. ``config`` overrides ``cfg.config`` (tests, scripts).
    Nothing already written is lost on an error: the MCAP file is closed with its summary."""
    config = config if config is not None else load_config(cfg.config)
    cam_name = pick_camera(config, cfg.camera)
    model = open_model(model_path, checkpoint=checkpoint, device=device, threads=cfg.threads)
    if cfg.fusion is not None:  # the image and the armband's evidence, as the fitted fusion adds them
        from .fusion import SignalFusionHook

        band = pick_armband(config, cfg.armband)
        hooks = [*hooks, SignalFusionHook(cfg.fusion, band, latency_ms=config.value(band, "latency_ms", 0.0),
                                          device=device)]
    elif cfg.armband is not None:
        raise ValueError("--armband is the armband for --fusion; give --fusion FUSION as well")
    tax, size = model.taxonomy, model.image_size
    mio.register_json_schema(GRASP_SCHEMA)
    hook_topics = [(t, s) for h in hooks for t, s in h.topics()]
    for _t, schema in hook_topics:
        mio.register_json_schema(schema)
    image_topic = device_topic(cam_name, "image")
    topics = [(image_topic, IMAGE_SCHEMA), (GRASP_TOPIC, GRASP_SCHEMA["title"]),
              *((t, s["title"]) for t, s in hook_topics)]
    out = Path(cfg.out) if cfg.out else None
    if out is not None:
        if out.suffix != ".mcap":
            raise ValueError(f"--out {out}: give an .mcap file")
        if out.exists():
            raise FileExistsError(f"--out {out} exists; give a new file name (nothing is overwritten)")
        out.parent.mkdir(parents=True, exist_ok=True)
    latency_ms_cfg = config.value(cam_name, "latency_ms", 0.0)
    opened: dict[str, Device] = {}
    live = writer = None
    started_hooks: list[PredictionHook] = []
    stats = LiveStats(camera_fps=config.value(cam_name, "fps", 0.0))
    stopped = "camera ended"
    messages = 0
    try:
        cam = _open(cam_name, config, cfg.simulate)
        opened[cam_name] = cam
        if not isinstance(cam, FrameSource):
            raise ValueError(_not_a_stream(cam_name, cam, config))
        for h in hooks:
            for n in h.devices:
                if n not in opened:
                    if n not in config.devices:
                        raise ValueError(f"a prediction hook needs device {n!r}, which the devices file lacks")
                    opened[n] = _open(n, config, cfg.simulate)
        if not cfg.no_view:
            live = _start_view(cfg.view, topics)
            if on_view is not None:
                on_view(live.url)
        anchor = mio.ClockAnchor.now()
        if out is not None:
            writer = mio.TrialWriter(out, anchor, topics=topics, sinks=(live,) if live is not None else ())
            writer.metadata("model", _flat_model_info(model))
            writer.metadata(f"device.{cam_name}", cam.info())
        pub = _Publisher(writer, live, anchor)
        for h in hooks:
            h.start(dict(opened))
            started_hooks.append(h)
        st0 = cam.stats()
        drop0, lost0 = st0.dropped_queue_full, int(st0.extra.get("dropped_frames", 0))
        stats.started_ns = host_now_ns()
        pub.event("live_predict_start", stats.started_ns, stream=cam_name, detail=model.name)
        deadline = None if cfg.seconds is None else time.monotonic() + float(cfg.seconds)
        last_status = time.monotonic()
        seq = 0
        try:
            while True:
                if stop is not None and stop.is_set():
                    stopped = "stop event"
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    stopped = "seconds"
                    break
                wait = 0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic()))
                f, older = take_newest(cam, wait)
                for o in older:
                    stats.seen(o.host_ns, stale=True)
                if f is None:
                    if cam.error:
                        raise DeviceError(str(cam.error))
                    if not cam.is_connected:
                        stopped = "camera ended"
                        break
                    continue
                stats.seen(f.host_ns, stale=False)
                x, how = frame_input_cut(f.data, size, what=f"{cam_name} frame {f.seq}", crop=model.crop,
                                         find_box=object_box)
                if how.get("why"):  # a box model, and no object the segmenter trusts in this frame
                    stats.whole_frames += 1
                t1 = host_now_ns()
                s = np.asarray(model.log_worths(x), dtype=np.float64)[0]
                ready = host_now_ns()
                capture = int(f.host_ns - latency_ms_cfg * 1e6)
                latency = (ready - f.host_ns) / 1e6
                msg = grasp_message(seq=seq, device=cam_name, frame_seq=f.seq, taxonomy=tax, log_worths=s,
                                    latency_ms=latency, inference_ms=(ready - t1) / 1e6,
                                    age_ms=(ready - capture) / 1e6, stale_frames=len(older), model=model.name)
                pub.image(image_topic, f, capture, cam_name)
                pub.json(GRASP_TOPIC, msg, capture, ready, seq)
                messages += 1
                stats.predicted_one(latency, (ready - t1) / 1e6, (ready - capture) / 1e6)
                pred = FramePrediction(seq, cam_name, f, capture, ready, anchor.to_utc(capture), tax, s,
                                       np.array([msg["probabilities"][g] for g in tax.ids]), msg)
                for h in started_hooks:
                    for topic, obj in h.on_prediction(pred) or ():
                        pub.json(topic, obj, capture, host_now_ns(), seq)
                        messages += 1
                seq += 1
                if writer is not None:
                    writer.maybe_flush()
                if progress is not None and time.monotonic() - last_status >= cfg.status_interval_s:
                    last_status = time.monotonic()
                    progress(_status_line(cam_name, stats, msg))
        except KeyboardInterrupt:
            stopped = "interrupted"
        stats.ended_ns = host_now_ns()
        st1 = cam.stats()
        summary = stats.summary(device_dropped=st1.dropped_queue_full - drop0,
                                camera_lost=int(st1.extra.get("dropped_frames", 0)) - lost0)
        summary["stopped"] = stopped
        pub.event("live_predict_stop", stats.ended_ns, stream=cam_name, detail=summary["verdict"])
        if writer is not None:
            writer.metadata("live_summary", summary)
        return LiveResult(summary, out, model.name, cam_name, stopped, live.url if live is not None else None,
                          messages)
    finally:
        for h in started_hooks:
            try:
                h.close()
            except Exception as exc:  # noqa: BLE001 - reported; the file and devices must still close
                print(f"graspkit predict --live: a hook failed to close ({exc})", file=sys.stderr)
        if writer is not None:
            writer.close()
        if live is not None:
            live.close()
        for dev in opened.values():
            try:
                dev.close()
            except Exception as exc:  # noqa: BLE001 - reported; closing the others goes on
                print(f"graspkit predict --live: closing {dev.name} failed ({exc})", file=sys.stderr)


def _status_line(cam: str, stats: LiveStats, msg: dict) -> str:
    lat = stats.latency_ms[-30:]
    return (f"{cam}: {stats.predicted} predicted, {stats.stale} stale skipped, latency "
            f"{np.median(lat):.1f} ms; {msg['best_name']} {100 * msg['probabilities'][msg['best']]:.0f} %")


def _flat_model_info(model) -> dict[str, str]:
    meta = getattr(model, "meta", None)
    info = {"model": model.name, "path": str(model.path), "image_size": str(model.image_size),
            "grasp_ids": ",".join(model.taxonomy.ids)}
    if meta is not None:
        info["export_metadata"] = json.dumps(meta)
    else:
        ck = model.ckpt
        info.update({"temperature": str(ck.get("temperature") or 1.0), "epoch": str(ck.get("epoch")),
                     "dataset_fingerprint": str((ck.get("dataset") or {}).get("fingerprint")),
                     "model_spec": json.dumps(ck.get("model_spec")), "config": json.dumps(ck.get("config"))})
    return info

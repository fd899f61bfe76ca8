"""Is the model keeping up with the camera? The live loop's numbers and its summary (pure).

A controller must know how old the probabilities it acts on are. The loop records, per
prediction, the frame's receipt time and when the probabilities were ready, and counts
every frame it did not predict: the older frames it skipped for a newer one (``stale``,
the loop never works through a backlog) and the ones the camera's own queue dropped.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


def percentile(values, q: float) -> float | None:
    v = np.asarray(values, dtype=np.float64)
    return float(np.percentile(v, q)) if v.size else None


@dataclass
class LiveStats:
    """Filled by the loop; :meth:`summary` turns it into the report."""

    camera_fps: float = 0.0  # the devices file's nominal rate (0: unknown)
    predicted: int = 0
    stale: int = 0  # frames taken from the camera but skipped for a newer one
    whole_frames: int = 0  # a box model's frames in which no object box was found (seen whole)
    latency_ms: list[float] = field(default_factory=list)  # receipt -> probabilities
    inference_ms: list[float] = field(default_factory=list)
    age_ms: list[float] = field(default_factory=list)  # capture estimate -> probabilities
    receipts_ns: list[int] = field(default_factory=list)  # every frame seen (predicted or stale)
    started_ns: int = 0
    ended_ns: int = 0

    def seen(self, receipt_ns: int, stale: bool) -> None:
        self.receipts_ns.append(int(receipt_ns))
        if stale:
            self.stale += 1

    def predicted_one(self, latency_ms: float, inference_ms: float, age_ms: float) -> None:
        self.predicted += 1
        self.latency_ms.append(float(latency_ms))
        self.inference_ms.append(float(inference_ms))
        self.age_ms.append(float(age_ms))

    def frame_interval_ms(self) -> float | None:
        """The camera's measured frame interval (median gap between the frames it delivered);
        the nominal one when too few frames came."""
        r = np.diff(np.sort(np.asarray(self.receipts_ns, dtype=np.int64)))
        if r.size >= 3:
            return float(np.median(r)) / 1e6
        return 1000.0 / self.camera_fps if self.camera_fps > 0 else None

    def summary(self, *, device_dropped: int = 0, camera_lost: int = 0) -> dict:
        """The report: counts, latency p50/p99, and whether the model kept up.

        ``device_dropped``: frames the camera's full queue dropped during the run;
        ``camera_lost``: frames the camera itself lost (gaps in its numbering)."""
        interval = self.frame_interval_ms()
        seconds = max(0.0, (self.ended_ns - self.started_ns) / 1e9)
        delivered = len(self.receipts_ns) + int(device_dropped)
        not_predicted = self.stale + int(device_dropped)
        p50, p99 = percentile(self.latency_ms, 50), percentile(self.latency_ms, 99)
        inf50 = percentile(self.inference_ms, 50)
        keeps_up = self.predicted > 0 and not_predicted == 0
        out = {
            "seconds": round(seconds, 3),
            "frames_delivered": delivered,
            "frames_predicted": self.predicted,
            "frames_stale_skipped": self.stale,
            "frames_dropped_by_device_queue": int(device_dropped),
            "frames_lost_by_camera": int(camera_lost),
            "frames_without_object_box": self.whole_frames,
            "frame_interval_ms": None if interval is None else round(interval, 3),
            "predictions_per_s": round(self.predicted / seconds, 3) if seconds > 0 else None,
            "latency_ms_p50": _r(p50), "latency_ms_p99": _r(p99), "latency_ms_max": _r(max(self.latency_ms, default=None)),
            "inference_ms_p50": _r(inf50), "inference_ms_p99": _r(percentile(self.inference_ms, 99)),
            "age_ms_p50": _r(percentile(self.age_ms, 50)), "age_ms_p99": _r(percentile(self.age_ms, 99)),
            "keeps_up": keeps_up,
            "predicted_fraction": round(self.predicted / delivered, 4) if delivered else None,
        }
        out["verdict"] = verdict(out)
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def _r(v: float | None) -> float | None:
    return None if v is None else round(float(v), 3)


def verdict(s: dict) -> str:
    """One sentence: keeps up, or how far behind."""
    if not s["frames_predicted"]:
        return "no frame was predicted: the camera delivered nothing"
    iv = s["frame_interval_ms"]
    iv_text = f"{iv:.1f} ms frame interval" if iv else "unknown frame interval"
    lat = f"latency p50 {s['latency_ms_p50']:.1f} ms, p99 {s['latency_ms_p99']:.1f} ms"
    if s["keeps_up"]:
        return f"keeps up: every frame predicted ({lat}, against a {iv_text})"
    skipped = s["frames_stale_skipped"] + s["frames_dropped_by_device_queue"]
    ratio = s["frames_delivered"] / s["frames_predicted"]
    return (f"behind: predicted {s['frames_predicted']} of {s['frames_delivered']} frames (1 in {ratio:.1f}; "
            f"{skipped} skipped for newer ones), {lat} against a {iv_text}; the probabilities are "
            f"{s['age_ms_p50']:.0f} ms old (p50) when ready")


def format_summary(s: dict) -> str:
    def ms(v):
        return "-" if v is None else f"{v:.1f} ms"

    lines = [
        f"{s['seconds']:.1f} s: {s['frames_delivered']} frames from the camera, {s['frames_predicted']} predicted, "
        f"{s['frames_stale_skipped']} stale frames skipped, {s['frames_dropped_by_device_queue']} dropped by the "
        f"device queue, {s['frames_lost_by_camera']} lost by the camera",
        f"latency (frame receipt -> probabilities): p50 {ms(s['latency_ms_p50'])}, p99 {ms(s['latency_ms_p99'])}, "
        f"max {ms(s['latency_ms_max'])}; model alone p50 {ms(s['inference_ms_p50'])}; frame interval "
        f"{ms(s['frame_interval_ms'])}",
        s["verdict"],
    ]
    if s.get("frames_without_object_box"):
        lines.append(f"{s['frames_without_object_box']} of {s['frames_predicted']} frames showed no object the "
                     "segmenter trusts (it expects the study's black curtain): the model saw them whole, at "
                     "another scale than it learned")
    return "\n".join(lines)

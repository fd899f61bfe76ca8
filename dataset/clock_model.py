"""The stored clock correction of a stream: what the recorder's sync fits and the trial file
keeps (``clock.<device>/<stream>.*`` metadata), and what the dataset's trials reader
applies. A shared format, so it lives in ``dataset``; the fitting is in
``acquisition.sync``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Segment:
    """One unbroken stretch: ``host_ns(index) = intercept_ns + period_ns * (index - start_index)``."""

    start_index: int
    end_index: int
    intercept_ns: float
    period_ns: float
    n: int


@dataclass
class Gap:
    """Items missing from a stream: ``missing`` of them after index ``after_index``, noticed
    when the next one arrived at ``time_ns``. The one gap type of graspkit: the clock fit's
    gaps, a camera's dropped frames and a driver's own counts (lost notifications, a
    disconnect) alike."""

    stream: str  # <device>/<stream>, e.g. myo/emg
    after_index: int
    missing: int
    time_ns: int  # receipt time of the first item after the gap
    kind: str = "lost"  # lost | dropped_frame | segment_break | disconnect
    start_ns: int | None = None  # receipt time of the last item before it, where known


@dataclass
class ClockModel:
    """The fitted mapping of one stream's sample indices onto the host clock.

    ``offset_ns`` is the median of (raw receipt - corrected time): how late the stream
    arrives on average (transport latency plus burst buffering). ``drift_ppm`` is how much
    faster than nominal the device's sample clock runs as seen from the host.
    """

    stream: str
    nominal_rate_hz: float
    latency_ns: float = 0.0
    segments: list[Segment] = field(default_factory=list)
    offset_ns: float = 0.0
    drift_ppm: float = 0.0
    residual_median_ns: float = 0.0
    residual_p99_ns: float = 0.0
    residual_max_ns: float = 0.0
    n_received: int = 0
    n_lost: int = 0
    n_gaps: int = 0
    method: str = "index-vs-receipt lower-envelope fit"
    # where the offline numbering differs from the index written online: [written, delta]
    # change points, ``index = written + delta`` from ``written`` on (see ``index_of``)
    renumbered: list = field(default_factory=list)

    def index_of(self, written) -> np.ndarray:
        """The offline index of items written online with index ``written``."""
        w = np.asarray(written, dtype=np.int64)
        if not self.renumbered:
            return w
        pts = np.asarray(self.renumbered, dtype=np.int64).reshape(-1, 2)
        k = np.searchsorted(pts[:, 0], w, side="right") - 1
        return w + np.where(k >= 0, pts[np.maximum(k, 0), 1], 0)

    def time_of(self, index) -> np.ndarray:
        """Corrected host time (ns) of item ``index`` (array or scalar)."""
        idx = np.asarray(index, dtype=np.float64)
        out = np.empty_like(idx)
        if not self.segments:
            raise ValueError(f"clock model of {self.stream} has no segments")
        starts = np.array([s.start_index for s in self.segments])
        which = np.clip(np.searchsorted(starts, idx, side="right") - 1, 0, len(starts) - 1)
        for k, s in enumerate(self.segments):
            m = which == k
            out[m] = s.intercept_ns + s.period_ns * (idx[m] - s.start_index) - self.latency_ns
        return out

    def to_metadata(self) -> dict[str, str]:
        """Flat string map for an MCAP metadata record (MCAP metadata values are strings)."""
        d = asdict(self)
        segs = d.pop("segments")
        ren = d.pop("renumbered")
        out = {k: (f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in d.items()}
        out["segments"] = json.dumps(segs)
        out["renumbered"] = json.dumps(ren)
        return out

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> ClockModel:
        segs = [Segment(**s) for s in json.loads(md.get("segments", "[]"))]
        kw = {"renumbered": json.loads(md.get("renumbered", "[]"))}
        for f in cls.__dataclass_fields__.values():
            if f.name in ("segments", "renumbered") or f.name not in md:
                continue
            typ = f.type if isinstance(f.type, str) else f.type.__name__
            kw[f.name] = int(md[f.name]) if typ == "int" else float(md[f.name]) if typ == "float" else md[f.name]
        return cls(segments=segs, **kw)

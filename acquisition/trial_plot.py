"""One trial on one time axis, as a PNG, for those without Foxglove: ``graspkit inspect FILE --plot out.png``.

Rows, top to bottom: the trial's events (labelled, and drawn as lines through every row),
every EMG channel of every armband, its accelerometer and gyroscope, and the frame times
of every camera (one tick per frame; stills as triangles). Lost data (``gap`` events) is
shaded red where it belongs; the caption gives the clock model fitted for each stream (offset, drift,
residual jitter, lost items). Times are seconds from ``trial_start`` (or the first message).
Reads any trial file the recorder wrote, with any number of devices; matplotlib (Agg).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from acquisition.inspect import clock_summary, inspect_file

_EVENT_COLORS = {"trial_start": "tab:green", "trial_stop": "tab:green", "cue": "tab:blue",
                 "sync_flash": "gold", "marker": "gold", "static_capture": "tab:purple",
                 "grasp_done": "tab:blue", "gap": "tab:red", "device_lost": "tab:red", "error": "tab:red"}
_PERIOD_S = {"emg": 0.01, "imu": 0.02}  # one packet of each stream


def _read(path: Path):
    emg: dict[str, tuple[list, list]] = {}
    imu: dict[str, tuple[list, list, list]] = {}
    frames: dict[str, list[int]] = {}
    stills: dict[str, list[int]] = {}
    events: list[tuple[int, dict]] = []
    with open(path, "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(log_time_order=True):
            name = schema.name if schema else ""
            dev = ch.topic.strip("/").split("/")[0]
            if name == "graspkit.MyoEmg":
                d = json.loads(m.data)
                t, x = emg.setdefault(dev, ([], []))
                rate = float(d.get("sample_rate_hz", 200.0))
                for k, s in enumerate(d["samples"]):
                    t.append(m.log_time + k * 1e9 / rate)
                    x.append(s)
            elif name == "graspkit.MyoImu":
                d = json.loads(m.data)
                t, a, g = imu.setdefault(dev, ([], [], []))
                t.append(m.log_time)
                a.append(d["accel_g"])
                g.append(d["gyro_dps"])
            elif name == "foxglove.CompressedImage":
                (stills if ch.topic.endswith("/still") else frames).setdefault(dev, []).append(m.log_time)
            elif name == "graspkit.Event":
                try:
                    events.append((m.log_time, json.loads(m.data)))
                except ValueError:
                    pass
    return emg, imu, frames, stills, events


def _caption(info) -> str:
    lines = []
    for stream, c in sorted(info.clock.items()):
        lines.append(f"{stream}: {clock_summary(c)}")
    head = ("clock model (host receipt -> corrected time, fitted per stream; log_time = corrected host "
            "monotonic time on the session's UTC anchor)")
    return head + ":\n" + ("\n".join(lines) if lines else "none in this file's metadata")


def plot_trial(path: str | Path, out: str | Path, *, dpi: int = 110) -> Path:
    """Draw the trial file ``path`` into the PNG ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path, out = Path(path), Path(out)
    info = inspect_file(path)
    emg, imu, frames, stills, events = _read(path)
    starts = [t for t, e in events if e.get("type") == "trial_start"]
    t0 = starts[0] if starts else (info.start_ns or 0)

    def sec(ts) -> np.ndarray:
        return (np.asarray(ts, dtype=np.float64) - t0) / 1e9

    rows: list[tuple[str, str, float]] = [("events", "", 1.2)]  # (kind, device, height)
    for dev in emg:
        rows += [("emg", dev, 0.55)] * 8
    for dev in imu:
        rows += [("accel", dev, 1.1), ("gyro", dev, 1.1)]
    cams = sorted(set(frames) | set(stills))
    if cams:
        rows.append(("frames", "", 0.45 * len(cams) + 0.5))
    heights = [h for _k, _d, h in rows]
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(13, sum(heights) + 2.6),
                             gridspec_kw={"height_ratios": heights, "hspace": 0.12})
    axes = np.atleast_1d(axes)
    summary = info.metadata.get("trial_summary", {})
    trial = info.metadata.get("trial", {})
    fig.suptitle(f"{trial.get('capture_id', path.stem)}: {summary.get('status', '?')}, "
                 f"{info.duration_s:.1f} s  ({path.name})", fontsize=12, x=0.01, ha="left")
    gaps = [(t, e) for t, e in events if e.get("type") == "gap"]
    emg_i = 0
    for ax, (kind, dev, _h) in zip(axes, rows, strict=True):
        ax.tick_params(labelsize=7)
        ax.grid(axis="x", alpha=0.25)
        if kind == "events":
            ax.set_ylim(0, 1)
            ax.set_yticks([])
            ax.set_ylabel("events", rotation=0, ha="right", va="center", fontsize=8)
            shown = sorted(((t, e) for t, e in events if e.get("type") != "gap"), key=lambda te: te[0])
            span = max(1e-9, (max(t for t, _e in events) - min(t for t, _e in events)) / 1e9) if events else 1.0
            level, last_at = 0, -1e18
            for t, e in shown:
                typ = str(e.get("type"))
                who = f" ({e['stream']})" if e.get("stream") else ""
                # labels of events close in time go one above the other
                level = level + 1 if (t - last_at) / 1e9 < 0.12 * span and level < 4 else 0
                last_at = t if level == 0 else last_at
                ax.axvline(sec(t), color=_EVENT_COLORS.get(typ, "0.4"), lw=1.2)
                ax.text(sec(t), 0.1 + 0.18 * level, f" {typ}{who}", fontsize=7, va="bottom",
                        color=_EVENT_COLORS.get(typ, "0.25"))
            for t, _e in gaps:
                ax.plot([sec(t)], [0.05], marker="v", color="tab:red", ms=5)
            if gaps:
                ax.text(0.995, 0.9, f"{len(gaps)} gap event(s), lost " +
                        ", ".join(f"{k} {v}" for k, v in sorted(info.lost.items())),
                        transform=ax.transAxes, ha="right", va="top", fontsize=7, color="tab:red")
        elif kind == "emg":
            t, x = emg[dev]
            c = emg_i % 8
            emg_i += 1
            x = np.asarray(x, dtype=np.float32).reshape(-1, 8)
            ax.plot(sec(t), x[:, c], lw=0.5, color=f"C{c}")
            ax.set_ylim(-128, 128)
            ax.set_yticks([-100, 0, 100])
            ax.set_ylabel(f"{dev}\nEMG {c + 1}" if c == 0 else f"EMG {c + 1}", rotation=0, ha="right",
                          va="center", fontsize=8)
            rms = float(np.sqrt((x[:, c] ** 2).mean())) if len(x) else 0.0
            ax.text(1.002, 0.5, f"rms {rms:.0f}", transform=ax.transAxes, fontsize=7, va="center")
            _shade(ax, sec, gaps, f"{dev}/emg")
        elif kind in ("accel", "gyro"):
            t, a, g = imu[dev]
            v = np.asarray(a if kind == "accel" else g, dtype=np.float64).reshape(-1, 3)
            for k, axis_name in enumerate("xyz"):
                ax.plot(sec(t), v[:, k], lw=0.7, label=axis_name)
            ax.set_ylabel(f"{dev}\n{'accel g' if kind == 'accel' else 'gyro deg/s'}", rotation=0, ha="right",
                          va="center", fontsize=8)
            ax.legend(loc="upper right", fontsize=6, ncol=3, frameon=False)
            _shade(ax, sec, gaps, f"{dev}/imu")
        elif kind == "frames":
            for k, cam in enumerate(cams):
                ft = frames.get(cam, [])
                if ft:
                    ax.eventplot([sec(ft)], lineoffsets=k, linelengths=0.7, linewidths=0.6, colors=f"C{k}")
                    d = np.diff(np.sort(np.asarray(ft, dtype=np.int64))) / 1e9
                    if d.size:
                        med = float(np.median(d))
                        ax.text(1.002, (k + 0.5) / len(cams), f"{1 / med:.1f}/s" if med > 0 else "",
                                transform=ax.transAxes, fontsize=7, va="center")
                for ts in stills.get(cam, []):
                    ax.plot([sec(ts)], [k + 0.45], marker="v", color="black", ms=7)
                _shade(ax, sec, gaps, f"{cam}/image", ymin=k / len(cams), ymax=(k + 1) / len(cams))
            ax.set_yticks(range(len(cams)))
            ax.set_yticklabels([f"{c} frames" if frames.get(c) else f"{c} (stills)" for c in cams], fontsize=8)
            if any(stills.values()):
                ax.text(0.002, 0.97, "\u25bc still", transform=ax.transAxes, fontsize=7, va="top")
            ax.set_ylim(-0.6, len(cams) - 0.2)
    for ax, (kind, _d, _h) in zip(axes, rows, strict=True):
        if kind != "events":  # every event through every row, faintly
            for t, e in events:
                if e.get("type") != "gap":
                    ax.axvline(sec(t), color=_EVENT_COLORS.get(str(e.get("type")), "0.4"), lw=0.6, alpha=0.35)
    axes[-1].set_xlabel("seconds from trial_start" if starts else "seconds from the first message", fontsize=9)
    caption = _caption(info)
    fig.text(0.01, 0.004, caption, fontsize=7.5, va="bottom", family="monospace")
    height = sum(heights) + 0.9 + 0.13 * (caption.count("\n") + 1)
    fig.set_size_inches(13, height)
    fig.subplots_adjust(left=0.1, right=0.95, top=1 - 0.45 / height,
                        bottom=(0.5 + 0.13 * (caption.count("\n") + 1)) / height)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _shade(ax, sec, gaps, stream: str, ymin: float = 0.0, ymax: float = 1.0) -> None:
    """Red spans where ``stream`` lost data: from the gap's start to the next item received."""
    kind = stream.rsplit("/", 1)[-1]
    for t, e in gaps:
        if e.get("stream") != stream:
            continue
        period = _PERIOD_S.get(kind, 1 / 30)
        t1 = float(sec(t))
        ax.axvspan(t1 - max(1, int(e.get("missing", 1))) * period, t1, ymin=ymin, ymax=ymax,
                   color="tab:red", alpha=0.35, lw=0)

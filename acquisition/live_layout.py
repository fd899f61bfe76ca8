"""The Foxglove layout for a recorder's topics (``docs/foxglove/graspkit-layout.json`` is the
study's three devices): Image panels for every camera's video and stills, a Plot of the 8 EMG
channels and one each of the accelerometer and gyroscope per armband, a Log of the live
view's events and warnings, and the raw ``/events`` and ``/<device>/status`` messages.

The file is a layout as Foxglove exports it (``configById`` + the ``layout`` tree), so
"Layouts > Import from file" loads it; it works on the live view and on trial files alike.

    python -m acquisition.live_layout [--config devices.toml] [-o my-layout.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from acquisition.config import DevicesConfig, load_config
from dataset.trial_files import EVENTS, device_topic

LAYOUT_FILE = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "graspkit-layout.json"
_CAMERA, _STILLS, _ARMBAND = ("webcam",), ("gopro", "gopro-legacy"), ("myo",)


def _split(first, second, direction: str, pct: float) -> dict:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": pct}


def _chain(ids: list, direction: str):
    """Panels side by side (or one above the other) with equal shares."""
    if not ids:
        return None
    if len(ids) == 1:
        return ids[0]
    return _split(ids[0], _chain(ids[1:], direction), direction, round(100 / len(ids), 1))


def _series(value: str, label: str) -> dict:
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(paths: list[dict], title: str, ymin=None, ymax=None) -> dict:
    cfg: dict[str, Any] = {"paths": paths, "showLegend": True, "legendDisplay": "floating",
                           "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
                           "xAxisVal": "timestamp", "timeWindowMode": "sliding", "followingViewWidth": 10,
                           "foxglovePanelTitle": title}
    if ymin is not None:
        cfg["minYValue"], cfg["maxYValue"] = ymin, ymax
    return cfg


def layout_for(config: DevicesConfig | None = None) -> dict[str, Any]:
    config = config or DevicesConfig()
    by: dict[str, Any] = {}
    cams = [n for n, c in config.devices.items() if c.type in _CAMERA]
    stills = [n for n, c in config.devices.items() if c.type in _CAMERA + _STILLS]
    bands = [n for n, c in config.devices.items() if c.type in _ARMBAND]
    video = []
    for n in cams:
        by[f"Image!{n}-video"] = {"imageMode": {"imageTopic": device_topic(n, "image")}, "foxglovePanelTitle": f"{n} video"}
        video.append(f"Image!{n}-video")
    still_ids = []
    for n in stills:
        by[f"Image!{n}-still"] = {"imageMode": {"imageTopic": device_topic(n, "still")}, "foxglovePanelTitle": f"{n} still"}
        still_ids.append(f"Image!{n}-still")
    signals = []
    for n in bands:
        by[f"Plot!{n}-emg"] = _plot([_series(f"/{n}/emg.samples[0][{c}]", f"EMG {c + 1}") for c in range(8)],
                                    f"{n} EMG (8 channels, raw int8)", -128, 127)
        by[f"Plot!{n}-accel"] = _plot([_series(f"/{n}/imu.accel_g[{k}]", f"accel {a} (g)")
                                       for k, a in enumerate("xyz")], f"{n} accelerometer (g)")
        by[f"Plot!{n}-gyro"] = _plot([_series(f"/{n}/imu.gyro_dps[{k}]", f"gyro {a} (deg/s)")
                                      for k, a in enumerate("xyz")], f"{n} gyroscope (deg/s)")
        signals.append(_split(f"Plot!{n}-emg", _split(f"Plot!{n}-accel", f"Plot!{n}-gyro", "row", 50),
                              "column", 62))
    by["Log!live"] = {"topicToRender": "/live/log", "minLogLevel": 1, "fontSize": 11,
                      "foxglovePanelTitle": "events and warnings"}
    by["RawMessages!events"] = {"topicPath": EVENTS, "diffEnabled": False, "diffMethod": "custom",
                                "diffTopicPath": "", "showFullMessageForDiff": False, "expansion": "all",
                                "foxglovePanelTitle": "last event"}
    status_ids = []
    for n in config.devices:
        pid = f"RawMessages!{n}-status"
        by[pid] = {"topicPath": device_topic(n, "status"), "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "",
                   "showFullMessageForDiff": False, "expansion": "all", "foxglovePanelTitle": f"{n} status"}
        status_ids.append(pid)
    left = _split(_chain(video, "row"), _chain(still_ids, "row"), "column", 60) if video and still_ids else (
        _chain(video, "row") or _chain(still_ids, "row"))
    logs = _split("Log!live", _split("RawMessages!events", _chain(status_ids, "row"), "column", 35), "row", 45)
    right = _split(_chain(signals, "column"), logs, "column", 62) if signals else logs
    tree = _split(left, right, "row", 50) if left else right
    return {"configById": by, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": tree}


def layout_json(config: DevicesConfig | None = None) -> str:
    return json.dumps(layout_for(config), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m acquisition.live_layout", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", help="devices TOML file (default: the study's eye, hand, myo)")
    ap.add_argument("-o", "--out", help="write here (default: print)")
    a = ap.parse_args(argv)
    text = layout_json(load_config(a.config))
    if a.out:
        Path(a.out).write_text(text)
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`graspkit record --preview`: every stream to the live view, no trial file written.

The devices are drained and their times corrected exactly as in a trial (the same
:class:`~.trial_writer._Trial`), but the messages go only to the live sink: the
experimenter frames the object, checks that the armband streams and that every electrode
touches, then records. Every camera that takes stills (the GoPro) takes one at the start
and again at each Enter, on a helper thread, so the streams keep flowing.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any

from acquisition import mcap_io as mio
from acquisition.config import DevicesConfig
from acquisition.devices.base import DeviceError, host_now_ns
from acquisition.factory import DeviceSet
from dataset.trial_files import device_topic

from .status_line import _status
from .trial import _Call, trial_topics
from .trial_writer import _Trial


class _NoFile:
    """What :class:`_Trial` writes to, minus the file: every message goes to the sinks."""

    def __init__(self, sinks, anchor: mio.ClockAnchor | None = None):
        self.sinks = tuple(sinks)
        self.anchor = anchor or mio.ClockAnchor.now()
        self.counts: dict[str, int] = {}

    def image(self, topic: str, jpeg: bytes, log_mono: float, pub_mono: float, *, frame_id: str,
              fmt: str = "jpeg", seq: int = 0) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        for s in self.sinks:
            s.image(topic, jpeg, self.anchor.to_utc(log_mono), frame_id, fmt)

    def json_text(self, topic: str, text: str, log_mono: float, pub_mono: float, seq: int = 0) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        data = text.encode()
        for s in self.sinks:
            s.message(topic, data, self.anchor.to_utc(log_mono))

    def json(self, topic: str, obj: dict[str, Any], log_mono: float, pub_mono: float, seq: int = 0) -> None:
        self.json_text(topic, json.dumps(obj, separators=(",", ":")), log_mono, pub_mono, seq)

    def event(self, type_: str, mono_ns: float, **fields: Any) -> None:
        self.json(mio.EVENTS, {"type": type_, **fields}, mono_ns, mono_ns)


def preview(devices: DeviceSet, live, *, config: DevicesConfig | None = None, duration_s: float | None = None,
            progress: bool = True, prompt: Callable[[str], str] = input) -> dict[str, int]:
    """Stream every device to ``live`` until Ctrl-C (or ``duration_s``); returns the count
    of messages per topic. With a prompt, Enter takes a still from every still camera (and
    the webcams' latest frame as their still); ``q`` + Enter ends."""
    config = config or DevicesConfig()
    rs = config.recorder
    live.advertise(trial_topics(devices), devices)
    live.label = "preview"
    w = _NoFile((live,))
    st = _Trial(w, devices, config)
    unattended = duration_s is not None
    t0 = time.monotonic()
    last_status = 0.0
    pending: list[tuple[str, _Call]] = []
    drop0 = {n: d.stats().dropped_queue_full for n, d in devices}

    def take_stills() -> None:
        for n, cam in devices.cameras:
            f = cam.latest()
            if f is not None:
                w.image(device_topic(n, "still"), f.data, f.host_ns, f.host_ns, frame_id=n, fmt=f.format)
        for n, d in devices.still_cameras:
            pending.append((n, _Call(d.capture)))
        w.event("static_capture", host_now_ns(), detail="preview: stills asked")

    asked = _Call(prompt, "\n[preview] Enter: stills from every camera; q + Enter: stop ") if not unattended else None
    first_stills = time.monotonic() + 0.5  # once the webcams have a frame
    try:
        while True:
            n = st.pump()
            bad = st.check_devices(rs.device_timeout_s)
            if bad:
                raise DeviceError(bad)
            now = time.monotonic()
            if first_stills and now >= first_stills:
                first_stills = 0.0
                take_stills()
            for item in list(pending):
                name, call = item
                if call.done.is_set():
                    pending.remove(item)
                    try:
                        s = call.result()
                        w.image(device_topic(name, "still"), s.data, s.capture_ns or s.host_ns, s.host_ns, frame_id=name,
                                fmt=s.format)
                    except Exception as exc:  # noqa: BLE001 - a missed still is only a warning
                        w.event("error", host_now_ns(), stream=name, detail=f"preview still failed: {exc}")
            if asked is not None and asked.done.is_set():
                answer = (asked.result() or "").strip().lower()
                if answer in ("q", "quit", "stop"):
                    break
                take_stills()
                asked = _Call(prompt, "[preview] Enter: stills; q + Enter: stop ")
            live.tick(st.streams, devices, drop0, "preview", now - t0)
            if progress and now - last_status >= rs.status_interval_s:
                last_status = now
                sys.stderr.write(_status(st.streams, devices, now - t0, f"preview {live.url}", drop0))
                sys.stderr.flush()
            if unattended and now - t0 >= duration_s:
                break
            if n == 0:
                time.sleep(0.002)
    except KeyboardInterrupt:
        pass
    finally:
        st.flush_all()
        if progress:
            sys.stderr.write("\n")
    return dict(w.counts)

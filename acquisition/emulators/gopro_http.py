"""An Open GoPro HTTP camera on 127.0.0.1: the endpoints graspkit's GoPro driver uses.

It answers with the documented response shapes (``/gopro/camera/state`` status/settings maps
keyed by id strings, ``/gopro/media/list`` directories of ``{"n", "cre", "mod", "s"}``), keeps
the *System Busy* (8) and *Encoding* (10) flags set for realistic times after a shutter or a
preset change, rejects commands while they are set (HTTP 503 ``{"message": "Camera is busy"}``,
as cameras do), fires the shutter a configurable latency after the request and serves real JPEG
stills and MP4 clips under ``/videos/DCIM/100GOPRO/``.

Use it from tests (``with GoProEmulator() as emu: GoProConfig(host="127.0.0.1", port=emu.port)``)
or by hand::

    python -m acquisition.emulators.gopro_http --port 8080 --photos my_jpegs/

A ``flash`` callable (host monotonic ns -> bool) lets a test draw a sync flash into the photos,
lit when the emulated exposure falls inside it, to exercise shutter-latency calibration.
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acquisition.devices.base import host_now_ns

FOLDER = "100GOPRO"
PHOTO_PRESETS = {65536, 65537, 65538, 65539, 262144}
VIDEO_PRESETS = {0, 1, 2, 4, 5, 196608, 524288, 524289, 524290, 524291, 589824, 589825}
TIMELAPSE_PRESETS = {131072, 131073, 131074, 327680}
GROUP_OF = {**{p: 1001 for p in PHOTO_PRESETS}, **{p: 1000 for p in VIDEO_PRESETS},
            **{p: 1002 for p in TIMELAPSE_PRESETS}}
DEFAULT_OF_GROUP = {1000: 0, 1001: 65536, 1002: 131073}
_DATE = re.compile(r"^(\d{4})_(\d{1,2})_(\d{1,2})$")
_TIME = re.compile(r"^(\d{1,2})_(\d{1,2})_(\d{1,2})$")


@dataclass
class EmulatorSettings:
    """Timings and picture sizes; the defaults are quick (tests), the CLI uses real sizes."""

    photo_size: tuple[int, int] = (640, 480)
    video_size: tuple[int, int] = (320, 240)
    shutter_latency_s: float = 0.12  # request received -> exposure
    ack_delay_s: float = 0.01  # extra time before the shutter request is answered
    photo_encode_s: float = 0.15  # exposure -> file in the media list (encoding flag set)
    preset_busy_s: float = 0.05  # busy flag after a preset change
    video_finalize_s: float = 0.1  # encoding stays set this long after shutter/stop
    require_host_header: bool = False  # USB cameras answer 403 without a Host header
    serial: str = "C3441324567890"
    model: str = "HERO11 Black"
    firmware: str = "H22.01.02.32.00"
    photos_dir: str | None = None  # serve these JPEGs (cycled) instead of drawn ones


@dataclass
class _MediaItem:
    name: str
    cre: int
    data: bytes


@dataclass
class _Pending:
    due: float
    kind: str  # "photo" | "video"
    exposure_ns: int
    duration_s: float = 0.0


@dataclass
class EmulatorState:
    busy_until: float = 0.0
    encoding_until: float = 0.0
    recording: bool = False
    record_start: float = 0.0
    preset: int = 0
    usb_controlled: int = 0
    clock: dict[str, Any] = field(default_factory=dict)
    media: list[_MediaItem] = field(default_factory=list)
    pending: list[_Pending] = field(default_factory=list)
    next_number: int = 1
    keep_alives: int = 0


class GoProEmulator:
    """The emulated camera plus a real HTTP server thread (``werkzeug.serving.make_server``)."""

    def __init__(self, settings: EmulatorSettings | None = None, host: str = "127.0.0.1",
                 port: int = 0, flash: Callable[[int], bool] | None = None):
        self.settings = settings or EmulatorSettings()
        self.flash = flash
        self.state = EmulatorState()
        self.requests: list[tuple[str, dict[str, str], int]] = []  # (path, args, host_ns)
        self.exposures: list[int] = []  # true exposure instants (host ns), for tests
        self.fail_next: dict[str, tuple[int, Any]] = {}  # path -> (status, json body) once
        self._lock = threading.RLock()
        self._host, self._port = host, port
        self._server = None
        self._thread: threading.Thread | None = None
        self._base: np.ndarray | None = None
        self._photo_files = sorted(Path(self.settings.photos_dir).glob("*.[jJ][pP][gG]")) \
            if self.settings.photos_dir else []
        self.app = self._make_app()

    # -- server -----------------------------------------------------------------------
    def start(self) -> GoProEmulator:
        from werkzeug.serving import WSGIRequestHandler, make_server

        class _Quiet(WSGIRequestHandler):
            def log_request(self, *args, **kwargs):  # no access log on the console
                pass

        self._server = make_server(self._host, self._port, self.app, threaded=True,
                                   request_handler=_Quiet)
        self._port = self._server.server_port
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="gopro-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def __enter__(self) -> GoProEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def port(self) -> int:
        return self._port

    @property
    def url(self) -> str:
        return f"http://{self._host}:{self._port}"

    # -- camera model -----------------------------------------------------------------
    def _tick(self, now: float) -> None:
        """Turn due pending captures into files."""
        st = self.state
        for p in [p for p in st.pending if p.due <= now]:
            st.pending.remove(p)
            if p.kind == "photo":
                self._add(f"GOPR{st.next_number:04d}.JPG", self._photo(p.exposure_ns))
            else:
                self._add(f"GX01{st.next_number:04d}.MP4", self._video(p.duration_s))
            st.next_number += 1

    def _add(self, name: str, data: bytes) -> None:
        self.state.media.append(_MediaItem(name, int(time.time()), data))

    def busy(self, now: float) -> bool:
        return now < self.state.busy_until

    def encoding(self, now: float) -> bool:
        return self.state.recording or now < self.state.encoding_until

    def _photo(self, exposure_ns: int) -> bytes:
        import cv2

        if self._photo_files:
            src = self._photo_files[(self.state.next_number - 1) % len(self._photo_files)]
            if self.flash is None:
                return src.read_bytes()
            img = cv2.imread(str(src))
        else:
            w, h = self.settings.photo_size
            if self._base is None:  # a colour ramp, drawn once (10 Mpx take a while)
                ramp_x = np.linspace(0, 255, w, dtype=np.float32).astype(np.uint8)
                ramp_y = np.linspace(0, 255, h, dtype=np.float32).astype(np.uint8)
                base = np.empty((h, w, 3), np.uint8)
                base[..., 0] = ramp_x[None, :]
                base[..., 1] = ramp_y[:, None]
                base[..., 2] = 60
                self._base = base
            img = self._base.copy()
            cv2.putText(img, f"GoPro emulator #{self.state.next_number}", (10, h // 2),
                        cv2.FONT_HERSHEY_SIMPLEX, max(w / 640, 0.5), (255, 255, 255), 2)
        if self.flash is not None:
            h, w = img.shape[:2]
            lit = self.flash(exposure_ns)
            img[: h // 4, : w // 4] = 255 if lit else 0  # the flash sits top-left (roi 0..0.25)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        return buf.tobytes()

    def _video(self, duration_s: float) -> bytes:
        import cv2

        w, h = self.settings.video_size
        n = max(2, min(int(round(duration_s * 30)), 90))
        with tempfile.TemporaryDirectory() as d:
            path = str(Path(d) / "clip.mp4")
            vw = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 30, (w, h))
            for i in range(n):
                frame = np.full((h, w, 3), (i * 7) % 255, np.uint8)
                cv2.putText(frame, str(i), (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 1, (255, 255, 255), 2)
                vw.write(frame)
            vw.release()
            return Path(path).read_bytes()

    def status_map(self, now: float) -> dict[str, Any]:
        st = self.state
        photos = sum(m.name.endswith(".JPG") for m in st.media)
        return {
            "1": 1, "2": 3, "6": 0,
            "8": int(self.busy(now)), "10": int(self.encoding(now)),
            "13": int(now - st.record_start) if st.recording else 0,
            "29": "", "30": "GP" + self.settings.serial[-8:], "32": 0, "33": 0,
            "34": 999, "35": 3600, "38": photos, "39": len(st.media) - photos,
            "54": 60_000_000, "70": 87, "82": int(not self.busy(now)),
            "89": 17 if GROUP_OF.get(st.preset) == 1001 else 12,
            "96": GROUP_OF.get(st.preset, 1000), "97": st.preset,
            "114": 2 if st.usb_controlled else 0, "115": 1, "116": st.usb_controlled,
        }

    # -- HTTP -------------------------------------------------------------------------
    def _make_app(self):
        from werkzeug.exceptions import HTTPException
        from werkzeug.routing import Map, Rule
        from werkzeug.wrappers import Request, Response

        def js(obj: Any, status: int = 200) -> Response:
            return Response(json.dumps(obj), status=status, mimetype="application/json")

        urls = Map([
            Rule("/gopro/version", endpoint="version"),
            Rule("/gopro/camera/info", endpoint="info"),
            Rule("/gopro/camera/state", endpoint="state"),
            Rule("/gopro/camera/keep_alive", endpoint="keep_alive"),
            Rule("/gopro/camera/control/wired_usb", endpoint="wired_usb"),
            Rule("/gopro/camera/set_date_time", endpoint="set_date_time"),
            Rule("/gopro/camera/get_date_time", endpoint="get_date_time"),
            Rule("/gopro/camera/presets/load", endpoint="preset_load"),
            Rule("/gopro/camera/presets/set_group", endpoint="preset_group"),
            Rule("/gopro/camera/shutter/<any(start, stop):mode>", endpoint="shutter"),
            Rule("/gopro/media/list", endpoint="media_list"),
            Rule("/videos/DCIM/<folder>/<name>", endpoint="download"),
        ])
        never_busy = {"version", "info", "state", "keep_alive", "wired_usb", "get_date_time"}

        def handle(request: Request, endpoint: str, values: dict[str, str]) -> Response:
            now = time.monotonic()
            args = request.args
            st = self.state
            with self._lock:
                self._tick(now)
                if endpoint not in never_busy and not (endpoint == "shutter" and st.recording):
                    if self.busy(now) or self.encoding(now):
                        return js({"message": "Camera is busy"}, 503)
                if endpoint == "version":
                    return js({"version": "2.0"})
                if endpoint == "info":
                    s = self.settings
                    return js({"info": {"model_number": 58, "model_name": s.model,
                                        "firmware_version": s.firmware, "serial_number": s.serial,
                                        "ap_ssid": "GP" + s.serial[-8:], "ap_mac_addr": "0641b2c3d4e5"}})
                if endpoint == "state":
                    return js({"status": self.status_map(now),
                               "settings": {"2": 1, "3": 8, "59": 7, "121": 0, "122": 101}})
                if endpoint == "keep_alive":
                    st.keep_alives += 1
                    return js({})
                if endpoint == "wired_usb":
                    if args.get("p") not in ("0", "1"):
                        return js({"error": 2, "message": "p must be 0 or 1"}, 400)
                    st.usb_controlled = int(args["p"])
                    return js({})
                if endpoint == "set_date_time":
                    d, t = _DATE.match(args.get("date", "")), _TIME.match(args.get("time", ""))
                    if not d or not t:
                        return js({"error": 2, "message": "date=YYYY_M_D&time=H_M_S required"}, 400)
                    st.clock = {"date": args["date"], "time": args["time"],
                                "tzone": int(args.get("tzone", 0)), "dst": int(args.get("dst", 0))}
                    return js({})
                if endpoint == "get_date_time":
                    return js({"date": st.clock.get("date", "2026_1_1"),
                               "time": st.clock.get("time", "0_0_0"),
                               "tzone": st.clock.get("tzone", 0), "dst": st.clock.get("dst", 0)})
                if endpoint in ("preset_load", "preset_group"):
                    try:
                        pid = int(args.get("id", ""))
                    except ValueError:
                        return js({"error": 2, "message": "id must be an integer"}, 400)
                    table = GROUP_OF if endpoint == "preset_load" else DEFAULT_OF_GROUP
                    if pid not in table:
                        return js({"error": 2, "message": f"unknown preset{' group' if endpoint == 'preset_group' else ''} {pid}"}, 400)
                    st.preset = pid if endpoint == "preset_load" else DEFAULT_OF_GROUP[pid]
                    st.busy_until = now + self.settings.preset_busy_s
                    return js({})
                if endpoint == "shutter":
                    return self._shutter(values["mode"], now, js)
                if endpoint == "media_list":
                    return js({"id": "1554375628411872255", "media": [{
                        "d": FOLDER,
                        "fs": [{"n": m.name, "cre": str(m.cre), "mod": str(m.cre), "s": str(len(m.data))}
                               for m in st.media],
                    }]})
                if endpoint == "download":
                    item = next((m for m in st.media if m.name == values["name"]), None)
                    if values["folder"] != FOLDER or item is None:
                        return js({"error": 1, "message": "file not found"}, 404)
                    mt = "image/jpeg" if item.name.endswith(".JPG") else "video/mp4"
                    return Response(item.data, mimetype=mt)
            return js({"error": 1}, 404)  # pragma: no cover

        def app(environ, start_response):
            request = Request(environ)
            adapter = urls.bind_to_environ(environ)
            self.requests.append((request.path, dict(request.args), host_now_ns()))
            if self.settings.require_host_header and not request.headers.get("Host"):
                resp = Response("Error 403: Forbidden\nConnection forbidden", status=403,
                                mimetype="text/plain")
                return resp(environ, start_response)
            with self._lock:
                injected = self.fail_next.pop(request.path, None)
            if injected is not None:
                status, body = injected
                return js(body, status)(environ, start_response)
            try:
                endpoint, values = adapter.match()
                resp = handle(request, endpoint, values)
            except HTTPException as exc:
                resp = js({"error": exc.code, "message": exc.description}, exc.code or 500)
            return resp(environ, start_response)

        return app

    def _shutter(self, mode: str, now: float, js):
        st, s = self.state, self.settings
        group = GROUP_OF.get(st.preset, 1000)
        exposure_ns = host_now_ns() + int(s.shutter_latency_s * 1e9)
        if mode == "start":
            if group == 1001:
                self.exposures.append(exposure_ns)
                st.encoding_until = now + s.shutter_latency_s + s.photo_encode_s
                st.busy_until = st.encoding_until
                st.pending.append(_Pending(st.encoding_until, "photo", exposure_ns))
            else:
                if st.recording:
                    return js({"error": 2, "message": "already recording"}, 409)
                self.exposures.append(exposure_ns)
                st.recording = True
                st.record_start = now + s.shutter_latency_s
        else:
            if st.recording:
                st.recording = False
                st.encoding_until = now + s.video_finalize_s
                st.pending.append(_Pending(st.encoding_until, "video", exposure_ns,
                                           duration_s=max(now + s.shutter_latency_s - st.record_start, 0.0)))
        if s.ack_delay_s:
            time.sleep(s.ack_delay_s)
        return js({})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m acquisition.emulators.gopro_http",
        description="Serve an emulated Open GoPro HTTP camera (for trying graspkit without one).",
    )
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--photos", help="folder of JPEGs to serve as stills (default: drawn 3648x2736)")
    p.add_argument("--latency", type=float, default=0.12, help="shutter latency in seconds")
    args = p.parse_args(argv)
    settings = EmulatorSettings(photo_size=(3648, 2736), video_size=(640, 480),
                                shutter_latency_s=args.latency, photo_encode_s=0.6,
                                preset_busy_s=0.3, video_finalize_s=0.8, photos_dir=args.photos)
    emu = GoProEmulator(settings, host=args.host, port=args.port).start()
    print(f"GoPro emulator on {emu.url}. In devices.toml:\n\n[hand]\nhost = \"{args.host}\"\n"
          f"port = {emu.port}\nconnection = \"wifi\"\n\nCtrl-C stops it.", flush=True)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

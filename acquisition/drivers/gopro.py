"""GoPro driver over the Open GoPro HTTP API (HERO9 and later; USB or Wi-Fi).

The camera is a web server: on Wi-Fi at ``10.5.5.9:8080``, on USB at ``172.2X.1YZ.51:8080``
where X, Y, Z are the last three digits of the serial number. Every command is an HTTP GET
answered with JSON. This driver uses ``requests`` (one keep-alive ``Session``) rather than the
official ``open_gopro`` SDK: the study needs a dozen GET endpoints, exact timestamps around the
shutter request and a synchronous API the recorder thread can call; the SDK brings an asyncio
BLE + Wi-Fi stack, its own Wi-Fi driver shims and tight Python version pins for that
(docs/devices.md says more).

Endpoints used (Open GoPro HTTP spec 2.0):

====================================== ==================================================
``/gopro/version``                      ``{"version": "2.0"}``: is anyone there
``/gopro/camera/info``                  model, serial, firmware (newer firmware; optional)
``/gopro/camera/control/wired_usb?p=1`` take USB control (USB only)
``/gopro/camera/state``                 ``{"status": {"8": busy, "10": encoding, ...},
                                        "settings": {...}}``
``/gopro/camera/presets/load?id=N``     load a preset (65536 = Photo)
``/gopro/camera/presets/set_group?id=`` 1000 video, 1001 photo, 1002 time lapse
``/gopro/camera/shutter/start|stop``    fire / stop
``/gopro/media/list``                   ``{"id": .., "media": [{"d": "100GOPRO", "fs":
                                        [{"n": "GOPR0001.JPG", "cre": .., "mod": .., "s":
                                        ..}]}]}``
``/videos/DCIM/<dir>/<file>``           the file itself
``/gopro/camera/keep_alive``            resets the auto power-off timer (< 120 s apart)
``/gopro/camera/set_date_time``         ``?date=YYYY_M_D&time=H_M_S&tzone=min&dst=0|1``
====================================== ==================================================

The camera rejects commands while *System Busy* (status 8) or *Encoding* (status 10) is set
(503 ``{"message": "Camera is busy"}``), so the driver waits for both to clear first.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import re
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from acquisition.config import GoProConfig
from acquisition.devices.base import (
    DeviceError,
    DeviceStats,
    Still,
    StillSource,
    VideoClip,
    host_now_ns,
)

from .jpeg import jpeg_size
from .shutter_timing import ShutterLatency, estimate_capture_time

WIFI_HOST = "10.5.5.9"
DEFAULT_PORT = 8080
STATUS_BATTERY_BARS = 2
STATUS_BUSY = 8
STATUS_ENCODING = 10
STATUS_VIDEO_SECONDS = 13
STATUS_PHOTOS = 38
STATUS_VIDEOS = 39
STATUS_BATTERY_PERCENT = 70
STATUS_PRESET_GROUP = 96
STATUS_PRESET = 97
PRESET_GROUP_VIDEO = 1000
PRESET_GROUP_PHOTO = 1001
PRESET_PHOTO = 65536


def usb_host(serial: str) -> str:
    """USB address from the serial number: ``172.2X.1YZ.51`` with X, Y, Z its last 3 digits."""
    digits = "".join(c for c in str(serial) if c.isdigit())
    if len(digits) < 3:
        raise ValueError(
            f"GoPro serial {serial!r} has fewer than 3 digits; the USB address is built from the "
            "last three (see the sticker in the battery door or Preferences > About)"
        )
    x, y, z = digits[-3:]
    return f"172.2{x}.1{y}{z}.51"


GOPRO_USB_NET = re.compile(r"^172\.2\d\.1\d\d\.\d+$")
GOPRO_WIFI_NET = ipaddress.ip_network("10.5.5.0/24")


def local_ipv4_addresses() -> list[str]:
    """This host's IPv4 addresses (psutil if present, else ``ip -o -4 addr``)."""
    try:
        import psutil

        return [a.address for addrs in psutil.net_if_addrs().values() for a in addrs
                if a.family.name == "AF_INET"]
    except ImportError:  # pragma: no cover - psutil is normally there
        pass
    try:  # pragma: no cover
        out = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True, timeout=2).stdout
    except (OSError, subprocess.TimeoutExpired):  # pragma: no cover
        return []
    return re.findall(r"inet (\d+\.\d+\.\d+\.\d+)", out)  # pragma: no cover


def gopro_candidates(addresses: list[str]) -> list[tuple[str, str]]:
    """``(host, how)`` GoPro addresses implied by the host's own addresses (nothing is probed).

    On USB the camera runs a DHCP server on 172.2X.1YZ.0/24 and is .51 there; on its Wi-Fi
    access point it is 10.5.5.9.
    """
    out: list[tuple[str, str]] = []
    for a in addresses:
        if GOPRO_USB_NET.match(a):
            cam = ".".join(a.split(".")[:3] + ["51"])
            if cam != a and (cam, "usb") not in out:
                out.append((cam, "usb"))
        elif ipaddress.ip_address(a) in GOPRO_WIFI_NET and (WIFI_HOST, "wifi") not in out:
            out.append((WIFI_HOST, "wifi"))
    return out


def configured_host(cfg: GoProConfig) -> str | None:
    """The camera's address from ``host``, else ``serial`` (USB), else Wi-Fi's; None = discover."""
    if cfg.host:
        return cfg.host
    if cfg.serial:
        return usb_host(cfg.serial)
    if cfg.connection == "wifi":
        return WIFI_HOST
    return None


def shutter_latency(cfg: GoProConfig) -> ShutterLatency:
    return ShutterLatency(cfg.shutter_latency_ms / 1e3, cfg.shutter_uncertainty_ms / 1e3,
                          calibrated=cfg.shutter_latency_calibrated)


@dataclass(frozen=True)
class MediaFile:
    folder: str
    name: str
    size: int = 0
    created: int = 0  # camera clock, seconds

    @property
    def path(self) -> str:
        return f"{self.folder}/{self.name}"

    @property
    def is_photo(self) -> bool:
        return self.name.upper().endswith(".JPG")

    @property
    def is_video(self) -> bool:
        return self.name.upper().endswith(".MP4")


def parse_media_list(doc: dict[str, Any]) -> list[MediaFile]:
    """Flatten ``/gopro/media/list`` JSON into files (group/burst entries count as one)."""
    out: list[MediaFile] = []
    for d in doc.get("media", []):
        folder = d.get("d", "")
        for f in d.get("fs", []):
            out.append(MediaFile(folder, f["n"], int(f.get("s", 0) or 0), int(f.get("cre", 0) or 0)))
    return out


def parse_state(doc: dict[str, Any]) -> dict[str, dict[int, Any]]:
    """``/gopro/camera/state`` with integer keys: ``{"status": {8: 0, ...}, "settings": {...}}``."""
    return {
        part: {int(k): v for k, v in (doc.get(part) or {}).items()} for part in ("status", "settings")
    }


@dataclass
class _Video:
    trigger_ns: int
    ack_ns: int
    before: set[str] = field(default_factory=set)


class GoProCamera(StillSource):
    """A :class:`StillSource` for one GoPro; see the module docstring."""

    def __init__(self, config: GoProConfig | None = None):
        self.config = config or GoProConfig()
        self.name = self.config.name
        self._session = None
        self._lock = threading.RLock()  # one request at a time (keep-alive thread + caller)
        self._ka_stop = threading.Event()
        self._ka_thread: threading.Thread | None = None
        self._stats = DeviceStats()
        self._info: dict[str, str] = {}
        self._video: _Video | None = None
        self.latency = shutter_latency(self.config)
        self._host = configured_host(self.config)

    @property
    def base_url(self) -> str:
        if self._host is None:
            raise DeviceError(
                f"GoPro {self.name!r}: no address yet; set `host` or `serial` in devices.toml or "
                "let connect() discover it"
            )
        return f"http://{self._host}:{self.config.port}"

    # -- HTTP -------------------------------------------------------------------------
    def _get(self, endpoint: str, params: dict | None = None, *, timeout: float | None = None,
             stream: bool = False, ok_404: bool = False, retry_busy: bool = True):
        import requests

        if self._session is None:
            raise DeviceError(f"GoPro {self.name!r} is not connected; call connect() first")
        url = f"{self.base_url}/{endpoint.lstrip('/')}"
        deadline = time.monotonic() + self.config.ready_timeout_s
        while True:
            try:
                with self._lock:
                    r = self._session.get(url, params=params, timeout=timeout or self.config.timeout_s,
                                          stream=stream)
            except requests.RequestException as exc:
                raise DeviceError(
                    f"GoPro {self.name!r}: no answer from {url} ({type(exc).__name__}: {exc}). "
                    + self._reach_hint()
                ) from None
            if r.status_code == 503 and retry_busy and time.monotonic() < deadline:
                r.close()  # "Camera is busy": wait for it and try again
                time.sleep(self.config.poll_s)
                continue
            break
        if r.status_code == 404 and ok_404:
            return None
        if r.status_code >= 400:
            body = r.text[:200].strip()
            hint = {
                400: "the camera rejected a parameter; check the preset id / setting in devices.toml",
                403: "the camera refused control: on USB, set the camera's USB connection to "
                     "GoPro Connect and let graspkit take wired control (connection = \"usb\")",
                404: "this camera's firmware does not have that endpoint; update the firmware",
                500: "the camera's web server is in a bad state; power-cycle the camera",
                503: f"the camera stayed busy for {self.config.ready_timeout_s:g} s; stop any "
                     "recording on the camera itself and try again",
            }.get(r.status_code, "see the camera's reply")
            raise DeviceError(
                f"GoPro {self.name!r}: GET /{endpoint.lstrip('/')} answered HTTP {r.status_code} "
                f"{body!r}: {hint}."
            )
        return r

    def _json(self, endpoint: str, params: dict | None = None, **kw) -> dict[str, Any]:
        r = self._get(endpoint, params, **kw)
        if r is None:
            return {}
        try:
            return r.json() if r.content else {}
        except ValueError:
            raise DeviceError(
                f"GoPro {self.name!r}: /{endpoint} did not answer JSON ({r.text[:80]!r}); is "
                f"{self.base_url} really a GoPro?"
            ) from None

    def _reach_hint(self) -> str:
        if self.config.connection == "wifi":
            return ("Join the camera's Wi-Fi network (its SSID and password are under "
                    "Preferences > Wireless Connections), then retry.")
        return ("Check the USB-C cable, that the camera is on and shows 'USB connected', and "
                "that `serial`/`host` in devices.toml match the camera (USB address "
                "172.2X.1YZ.51 from the serial's last three digits).")

    # -- connection -------------------------------------------------------------------
    def _discover(self) -> str:
        """Find the camera from this host's network interfaces (``host`` and ``serial`` empty)."""
        import requests

        cands = gopro_candidates(local_ipv4_addresses())
        for host, _how in cands:
            try:
                r = requests.get(f"http://{host}:{self.config.port}/gopro/version", timeout=0.7)
                if r.ok:
                    return host
            except requests.RequestException:
                continue
        tried = ", ".join(f"{h}:{self.config.port}" for h, _ in cands) or "nothing (no GoPro network)"
        raise DeviceError(
            f"GoPro {self.name!r}: no `host` or `serial` in devices.toml and no camera found "
            f"(tried {tried}). Plug it in by USB (Preferences > Connections > USB Connection: "
            "GoPro Connect) or join its Wi-Fi, or set `serial` (USB) / `host` in devices.toml."
        )

    def probe(self) -> dict[str, Any]:
        """Ask who is there without taking control or changing anything (for discovery).

        Returns version, model/serial where the firmware tells, and the ready/battery state.
        """
        import requests

        if self._host is None:
            self._host = self._discover()
        own = self._session is None
        if own:
            self._session = requests.Session()
        try:
            version = self._json("gopro/version", retry_busy=False).get("version", "?")
            info = self._json("gopro/camera/info", ok_404=True, retry_busy=False).get("info", {})
            st = self.state()
        finally:
            if own:
                self._session.close()
                self._session = None
        return {"version": version, "model": info.get("model_name", "GoPro"),
                "serial": info.get("serial_number", ""), "ready": self.is_ready(st),
                "battery_percent": st["status"].get(STATUS_BATTERY_PERCENT),
                "photos": st["status"].get(STATUS_PHOTOS)}

    def connect(self) -> None:
        import requests

        if self._session is not None:
            return
        if self._host is None:
            self._host = self._discover()
        self._session = requests.Session()
        try:
            if self.config.connection == "usb":
                self._json("gopro/camera/control/wired_usb", {"p": 1})
            version = self._json("gopro/version").get("version", "?")
            info = self._json("gopro/camera/info", ok_404=True).get("info", {})
            self._info = {
                "open_gopro_version": str(version),
                "model": str(info.get("model_name", "GoPro")),
                "serial": str(info.get("serial_number", self.config.serial)),
                "firmware": str(info.get("firmware_version", "")),
                "url": self.base_url,
            }
            if self.config.set_clock:
                self.set_clock()
            if self.config.photo_preset >= 0:
                self.wait_ready()
                self._json("gopro/camera/presets/load", {"id": self.config.photo_preset})
        except DeviceError:
            self._session.close()
            self._session = None
            raise
        if self.config.keep_alive_s > 0:
            self._ka_stop.clear()
            self._ka_thread = threading.Thread(target=self._keep_alive, name=f"gopro-{self.name}-ka",
                                               daemon=True)
            self._ka_thread.start()

    def close(self) -> None:
        self._ka_stop.set()
        if self._ka_thread is not None:
            self._ka_thread.join(timeout=self.config.timeout_s + 1)
            self._ka_thread = None
        if self._session is not None:
            if self._video is not None:
                try:
                    self.shutter(False)
                except DeviceError:
                    pass
                self._video = None
            self._session.close()
            self._session = None

    @property
    def is_connected(self) -> bool:
        return self._session is not None

    def _keep_alive(self) -> None:
        ex = self._stats.extra
        while not self._ka_stop.wait(self.config.keep_alive_s):
            try:
                self._get("gopro/camera/keep_alive", retry_busy=False)
                ex["keep_alive_ok"] = ex.get("keep_alive_ok", 0) + 1
            except DeviceError as exc:
                ex["keep_alive_failed"] = ex.get("keep_alive_failed", 0) + 1
                ex["last_error"] = str(exc)

    # -- commands ---------------------------------------------------------------------
    def state(self) -> dict[str, dict[int, Any]]:
        return parse_state(self._json("gopro/camera/state", retry_busy=False))

    def is_ready(self, state: dict[str, dict[int, Any]] | None = None) -> bool:
        st = (state or self.state())["status"]
        return not st.get(STATUS_BUSY, 0) and not st.get(STATUS_ENCODING, 0)

    def wait_ready(self, timeout: float | None = None) -> dict[str, dict[int, Any]]:
        """Poll the state until System Busy (8) and Encoding (10) are both clear."""
        timeout = self.config.ready_timeout_s if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while True:
            st = self.state()
            if self.is_ready(st):
                return st
            if time.monotonic() > deadline:
                raise DeviceError(
                    f"GoPro {self.name!r} stayed busy/encoding for {timeout:g} s (status 8 = "
                    f"{st['status'].get(STATUS_BUSY)}, 10 = {st['status'].get(STATUS_ENCODING)}). "
                    "Stop any recording on the camera, free SD card space, or power-cycle it."
                )
            time.sleep(self.config.poll_s)

    def set_clock(self, when: _dt.datetime | None = None) -> None:
        """Set the camera's date/time (local time + UTC offset in minutes, DST flag)."""
        now = (when or _dt.datetime.now().astimezone())
        offset = now.utcoffset() or _dt.timedelta(0)
        dst = bool(now.dst()) if now.tzinfo is not None and now.dst() is not None else False
        self._json("gopro/camera/set_date_time", {
            "date": f"{now.year}_{now.month}_{now.day}",
            "time": f"{now.hour}_{now.minute}_{now.second}",
            "tzone": int(offset.total_seconds() // 60),
            "dst": int(dst),
        })

    def load_preset(self, preset_id: int) -> None:
        self.wait_ready()
        self._json("gopro/camera/presets/load", {"id": int(preset_id)})

    def load_preset_group(self, group_id: int) -> None:
        self.wait_ready()
        self._json("gopro/camera/presets/set_group", {"id": int(group_id)})

    def shutter(self, on: bool) -> tuple[int, int]:
        """Send shutter start/stop; returns ``(sent_ns, acknowledged_ns)`` on the host clock."""
        endpoint = "gopro/camera/shutter/" + ("start" if on else "stop")
        t0 = host_now_ns()
        self._get(endpoint, retry_busy=False)
        t1 = host_now_ns()
        return t0, t1

    def media_list(self) -> list[MediaFile]:
        return parse_media_list(self._json("gopro/media/list"))

    def download(self, media: MediaFile | str) -> bytes:
        path = media.path if isinstance(media, MediaFile) else str(media)
        r = self._get(f"videos/DCIM/{path}", timeout=self.config.download_timeout_s, stream=True)
        data = b"".join(r.iter_content(1 << 20))
        expected = r.headers.get("Content-Length")
        if expected is not None and int(expected) != len(data):
            raise DeviceError(
                f"GoPro {self.name!r}: download of {path} stopped at {len(data)} of {expected} "
                "bytes; check the cable and retry (the file stays on the camera)."
            )
        if self.config.keep_copies_in:
            out = Path(self.config.keep_copies_in) / path.replace("/", "_")
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
        return data

    def _wait_new_file(self, before: set[str], want_photo: bool) -> MediaFile:
        deadline = time.monotonic() + self.config.capture_timeout_s
        while True:
            st = self.state()
            if self.is_ready(st):
                new = [m for m in self.media_list() if m.path not in before
                       and (m.is_photo if want_photo else m.is_video)]
                if new:
                    return max(new, key=lambda m: (m.created, m.name))
            if time.monotonic() > deadline:
                raise DeviceError(
                    f"GoPro {self.name!r}: no new {'photo' if want_photo else 'video'} appeared in "
                    f"the media list {self.config.capture_timeout_s:g} s after the shutter. Check "
                    "the SD card (inserted, not full) and that the camera is in the right mode."
                )
            time.sleep(self.config.poll_s)

    # -- StillSource ------------------------------------------------------------------
    def capture(self) -> Still:
        """Fire the shutter in photo mode, wait for the JPEG, download it, estimate its time."""
        st = self.wait_ready()
        if st["status"].get(STATUS_PRESET_GROUP, PRESET_GROUP_PHOTO) != PRESET_GROUP_PHOTO:
            self.load_preset_group(PRESET_GROUP_PHOTO)
            self.wait_ready()
        before = {m.path for m in self.media_list()}
        trigger_ns, ack_ns = self.shutter(True)
        media = self._wait_new_file(before, want_photo=True)
        data = self.download(media)
        host_ns = host_now_ns()
        est = estimate_capture_time(trigger_ns, ack_ns, self.latency)
        try:
            width, height = jpeg_size(data)
        except ValueError:
            raise DeviceError(
                f"GoPro {self.name!r}: {media.path} is not a JPEG; set a photo preset "
                "(photo_preset = 65536) in devices.toml"
            ) from None
        self._stats.received += 1
        return Still(
            data=data, host_ns=host_ns, width=width, height=height,
            capture_ns=est.capture_ns, capture_uncertainty_ns=est.uncertainty_ns,
            trigger_ns=trigger_ns, ack_ns=ack_ns, filename=media.path,
        )

    def start_video(self) -> None:
        if self._video is not None:
            raise DeviceError(f"GoPro {self.name!r} is already recording video")
        st = self.wait_ready()
        if st["status"].get(STATUS_PRESET_GROUP) != PRESET_GROUP_VIDEO:
            self.load_preset_group(PRESET_GROUP_VIDEO)
            self.wait_ready()
        before = {m.path for m in self.media_list()}
        t0, t1 = self.shutter(True)
        self._video = _Video(t0, t1, before)

    def stop_video(self) -> VideoClip | None:
        if self._video is None:
            return None
        video, self._video = self._video, None
        s0, s1 = self.shutter(False)
        media = self._wait_new_file(video.before, want_photo=False)
        data = self.download(media)
        start = estimate_capture_time(video.trigger_ns, video.ack_ns, self.latency)
        stop = estimate_capture_time(s0, s1, self.latency)
        self._stats.received += 1
        if self.config.photo_preset >= 0:
            self.load_preset(self.config.photo_preset)
        return VideoClip(
            data=data, media_type="video/mp4", name=media.name, start_ns=start.capture_ns,
            duration_s=(stop.capture_ns - start.capture_ns) / 1e9,
        )

    # -- Device -----------------------------------------------------------------------
    def info(self) -> dict[str, str]:
        d = super().info()
        d.update(self._info)
        lat = self.latency
        d["shutter_latency"] = (f"{lat.mean_s * 1e3:.0f} ± {lat.sd_s * 1e3:.0f} ms "
                                f"({'calibrated' if lat.calibrated else 'uncalibrated default'})")
        return d

    def stats(self) -> DeviceStats:
        return self._stats

    def battery_percent(self) -> int | None:
        v = self.state()["status"].get(STATUS_BATTERY_PERCENT)
        return int(v) if v is not None else None

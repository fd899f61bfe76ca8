"""``session.json``: the session's participant, devices, settings, clock anchor and trials.

Written atomically (temporary file, fsync, ``os.replace``) so a reader or a crash sees the
old file or the new one, never half of one."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from acquisition import mcap_io as mio
from acquisition.factory import DeviceSet
from dataset.atomic_files import write_atomic
from dataset.ids import CaptureKey

from .results import TrialResult

SESSION_FILE = "session.json"


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Replace ``path`` with ``data`` as JSON, whole or not at all (a full disk leaves the old
    file and no temporary one): :func:`dataset.atomic_files.write_atomic` with fsync."""
    write_atomic(path, json.dumps(data, indent=2), fsync=True)


def load_session(session_dir: Path, session_id: str, devices: DeviceSet | None = None,
                 settings: dict[str, Any] | None = None, participant: str | None = None
                 ) -> tuple[dict[str, Any], mio.ClockAnchor]:
    """Read (or start) ``session.json``; the clock anchor is reused unless the host rebooted."""
    path = session_dir / SESSION_FILE
    if path.exists():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not valid JSON ({exc}); fix or move it, trial files are untouched") from exc
    else:
        data = {"session_id": session_id, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "participant": participant or "", "trials": []}
    if data.get("session_id", session_id) != session_id:
        raise ValueError(f"{path} belongs to session {data.get('session_id')!r}, not {session_id!r}")
    clock = data.get("clock") or {}
    if clock.get("boot_id") == _boot_id() and "wall_ns0" in clock:
        anchor = mio.ClockAnchor(int(clock["wall_ns0"]), int(clock["mono_ns0"]))
    else:
        anchor = mio.ClockAnchor.now()
        data.setdefault("clock_history", []).append(clock) if clock else None
        data["clock"] = {"wall_ns0": anchor.wall_ns0, "mono_ns0": anchor.mono_ns0, "boot_id": _boot_id()}
    if participant:
        data["participant"] = participant
    if devices is not None:
        data["devices"] = {n: d.info() for n, d in devices}
        data["simulated"] = sorted(devices.simulated)
    if settings is not None:
        data["settings"] = settings
    return data, anchor


def next_trial_index(session: dict[str, Any], session_dir: Path, session_id: str, object_id: str,
                     orientation: str) -> int:
    """Next free trial number for this object and orientation: never overwrites a file."""
    used = {int(t["trial"]) for t in session.get("trials", [])
            if t.get("object_id") == object_id and t.get("orientation") == orientation}
    k = 0
    while k in used or (session_dir / f"{CaptureKey(session_id, object_id, orientation, k).file_stem}.mcap").exists():
        k += 1
    return k


def record_in_session(session_dir: Path, session_id: str, r: TrialResult,
                      extra: dict[str, Any] | None = None) -> None:
    """List the trial in ``session.json`` (replacing an entry with its capture id). Status is
    ``complete``, ``incomplete`` (a device stopped, Ctrl-C, a write error) or ``disk_full``
    (then ``kept_s`` says how many seconds the repaired file holds); ``extra`` adds keys."""
    session, _ = load_session(session_dir, session_id)
    entry = {"capture_id": r.key.capture_id, "file": r.path.name, "object_id": r.key.object_id,
             "orientation": r.key.orientation, "trial": r.key.trial, "status": r.status, "reason": r.reason,
             "duration_s": round(r.duration_s, 3), "counts": r.counts, "gaps": r.gaps, **(extra or {})}
    session["trials"] = [t for t in session.get("trials", []) if t.get("capture_id") != r.key.capture_id]
    session["trials"].append(entry)
    write_json_atomic(session_dir / SESSION_FILE, session)

"""Secrets generated on first run and kept in the instance folder (never in the repo).

``secrets.json`` holds the session-signing key and the admin password's hash (PBKDF2 via
Werkzeug); the plain admin password exists only in the output of the command that made it.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from werkzeug.security import check_password_hash, generate_password_hash

FILENAME = "secrets.json"


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)


def load_or_create(instance_path: str | Path, admin_password: str | None = None) -> tuple[dict, str | None]:
    """Return ``(secrets, new_password)``; ``new_password`` is set only when one was made now.

    Passing ``admin_password`` sets (or replaces) the admin password.
    """
    path = Path(instance_path) / FILENAME
    data: dict = {}
    if path.exists():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not valid JSON ({exc}); fix it or delete it to make new secrets "
                             "(labellers will need to sign in again)") from exc
    changed, shown = False, None
    if "secret_key" not in data:
        data["secret_key"] = secrets.token_hex(32)
        changed = True
    if admin_password is not None:
        if len(admin_password) < 8:
            raise ValueError("the admin password must have at least 8 characters")
        data["admin_password_hash"] = generate_password_hash(admin_password)
        changed = True
    elif "admin_password_hash" not in data:
        shown = secrets.token_urlsafe(12)
        data["admin_password_hash"] = generate_password_hash(shown)
        changed = True
    if changed:
        _write(path, data)
    return data, shown


def check_admin_password(stored_hash: str, password: str) -> bool:
    return bool(stored_hash) and check_password_hash(stored_hash, password)

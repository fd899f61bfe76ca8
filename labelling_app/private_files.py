"""Files only the account running the study may read: secrets, the database, a new password.

The session-signing key forges any session, the database names the labellers, and a
generated admin password is the admin page. They are created private (files 600, folders
700) and checked at every start: group or other permissions are removed (with a warning,
because someone may have read the file already); a file owned by another account, or a
secrets file that is a symbolic link, is refused with a message saying what to do.
"""

from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

from dataset.atomic_files import write_atomic

log = logging.getLogger("labelling_app")
POSIX = os.name == "posix"


class UnsafeFileError(ValueError):
    """A private file cannot be made private (other owner, symlink, chmod refused)."""


def make_private_dir(path: str | Path) -> Path:
    """Create ``path`` (and parents) if missing; the folder itself is made 700."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True, mode=0o700)
    check_private(path, is_dir=True)
    return path


def check_private(path: str | Path, *, is_dir: bool = False, allow_symlink: bool = True) -> str | None:
    """Make an existing ``path`` private; returns the warning given when it was fixed.

    Raises :class:`UnsafeFileError` when it cannot be trusted or fixed.
    """
    path = Path(path)
    if not POSIX or not os.path.lexists(path):
        return None
    if not allow_symlink and path.is_symlink():
        raise UnsafeFileError(f"{path} is a symbolic link; secrets must be a regular file. Replace it with "
                              "the file it points to (or delete it to make new secrets).")
    st = path.stat()
    if st.st_uid != os.getuid():
        raise UnsafeFileError(f"{path} belongs to another account (uid {st.st_uid}); run the study as that "
                              f"account, or `chown` the file to this one (uid {os.getuid()})")
    want = 0o700 if is_dir else 0o600
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077 == 0:
        return None
    if is_dir and mode & 0o002:  # /tmp and the like: shared on purpose, never chmod them
        raise UnsafeFileError(f"{path} is writable by every account (mode {mode:o}); keep the study's secrets in "
                              "a folder of their own (--instance DIR)")
    try:
        os.chmod(path, (mode & 0o700) or want)
    except OSError as exc:
        raise UnsafeFileError(f"{path} is readable by other accounts (mode {mode:o}) and could not be "
                              f"made private ({exc}); run `chmod {want:o} {path}`") from exc
    msg = (f"{path} was readable by other accounts (mode {mode:o}); made it {want:o}. If others could "
           "log in to this machine, treat what it holds as seen by them.")
    log.warning(msg)
    return msg


def write_private(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, mode 600 whatever stood there before.

    Through :func:`dataset.atomic_files.write_atomic`: a fresh temporary file (never a fixed
    ``.tmp`` name someone else could have made with wide permissions) made 600 before the
    text goes in, synced and renamed over ``path``.
    """
    path = Path(path)
    if not path.parent.exists():
        make_private_dir(path.parent)
    write_atomic(path, text, fsync=True, file_mode=0o600)


def create_private_file(path: str | Path) -> None:
    """Create an empty ``path`` with mode 600 if it does not exist (e.g. before SQLite opens it,
    so the database and its -wal/-shm files, which SQLite gives the same mode, start private)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return
    os.close(fd)

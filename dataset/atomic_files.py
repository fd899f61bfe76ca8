"""Files that appear whole or not at all: the one write-to-temporary-then-replace helper.

Every file graspkit writes that a reader, a resumed job or a crash may meet half-written
(``session.json``, shards, masks, checkpoints, secrets, exports) goes through
:func:`atomic_open`: a fresh temporary file beside the target (``mkstemp``, so nobody can
have prepared it with wide permissions), flushed and fsynced, then ``os.replace``; the folder
is fsynced too so the rename survives a power cut. When anything fails (a full disk, an
exception in the block) the temporary file is removed and the old file stays as it was.

It lives in ``dataset`` because ``dataset`` owns what the packages share; acquisition and
the labelling app import it from here.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

POSIX = os.name == "posix"


def new_file_mode() -> int:
    """The mode ``open()`` gives a new file under this process's umask (``mkstemp`` alone
    gives 0600, which would hide shards and session files from the rest of the team).

    Read from ``/proc/self/status`` where it can be, so the umask is never changed even for
    an instant while other threads create files."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fsync_dir(folder: str | Path) -> None:
    """Make a rename inside ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", *, fsync: bool = True, file_mode: int | None = None,
                encoding: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; it replaces ``path`` when the block ends.

    ``mode`` is ``"wb"`` or ``"w"`` (text, UTF-8 unless ``encoding``). The file gets the mode
    ``open()`` would give it, or ``file_mode`` (e.g. ``0o600`` for secrets), set on the
    temporary file before anything is written to it. ``fsync=False``
    skips the syncs for scratch files where speed matters more than surviving a power cut.
    """
    import tempfile

    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open mode must be 'wb' or 'w', not {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if POSIX:
            os.fchmod(fd, new_file_mode() if file_mode is None else file_mode)
        kwargs = {"encoding": encoding or "utf-8"} if mode == "w" else {}
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if fsync:
        fsync_dir(path.parent)


def write_atomic(path: str | Path, data: bytes | str, *, fsync: bool = True, file_mode: int | None = None) -> int:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns its size in bytes."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_open(path, "wb", fsync=fsync, file_mode=file_mode) as f:
        f.write(raw)
    return len(raw)

"""dataset.atomic_files: the one write-to-temporary-then-replace helper every package uses."""

from __future__ import annotations

import os
import stat

import pytest

from dataset.atomic_files import atomic_open, new_file_mode, write_atomic


def _mode(p) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


def test_a_new_file_gets_the_mode_open_would_give(tmp_path):
    old = os.umask(0o027)
    try:
        write_atomic(tmp_path / "a.json", "{}")
        with open(tmp_path / "b.json", "w") as f:
            f.write("{}")
        assert _mode(tmp_path / "a.json") == _mode(tmp_path / "b.json") == 0o640 == new_file_mode()
    finally:
        os.umask(old)


def test_secrets_are_private_before_anything_is_written(tmp_path):
    with atomic_open(tmp_path / "secret", "w", file_mode=0o600) as f:
        tmp = f.name
        assert _mode(tmp) == 0o600  # already private while the text goes in
        f.write("key")
    assert _mode(tmp_path / "secret") == 0o600 and (tmp_path / "secret").read_text() == "key"


def test_a_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "state.json"
    write_atomic(target, b"old")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write(b"half of the new")
            raise RuntimeError("disk full")
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]


def test_only_write_modes(tmp_path):
    with pytest.raises(ValueError, match="'wb' or 'w'"):
        with atomic_open(tmp_path / "x", "a"):
            pass
    assert write_atomic(tmp_path / "sub" / "y.txt", "é") == 2  # parents made, UTF-8 bytes counted

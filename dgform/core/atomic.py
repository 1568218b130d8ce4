"""Atomic file writes: write to a temp file in the same folder, fsync, then rename.

Stored data is never half-written: a reader sees the old file or the new one, never a mix. A write
the OS refuses (unwritable folder, a folder in the way) is an InputError naming the path; temp files
that a killed process left behind are removed by ``remove_stale_temps``. ``locked`` serialises
read-modify-write updates of one file across processes.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from dgform.core.errors import InputError


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temp path beside ``path``; on success rename it over ``path``, else delete it."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "", "is a folder; expected a file path to write")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise InputError(path, "", f"cannot be written ({e.strerror or e})") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def check_writable(path: str | Path) -> None:
    """Refuse an output path that cannot be created (an ancestor is a file, or the nearest existing
    folder is read-only), so a command fails before its work rather than after it."""
    path = Path(path)
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(path, "", f"cannot be written: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK):
                raise InputError(path, "", f"cannot be written: folder {parent} is read-only")
            return


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def remove_stale_temps(path: str | Path) -> list[Path]:
    """Delete temp files of ``path`` left by an interrupted write (a killed process skips cleanup)."""
    path = Path(path)
    stale = list(path.parent.glob(f"{glob.escape(_temp_prefix(path))}*.tmp"))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


@contextlib.contextmanager
def locked(path: str | Path) -> Iterator[None]:
    """Hold an exclusive lock for updating ``path`` (a sidecar ``.NAME.lock`` beside it, because the
    atomic rename gives ``path`` a new inode on every write, which a lock on ``path`` itself would miss)."""
    path = Path(path)
    lock_path = path.with_name(f".{path.name}.lock")
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666 & ~_UMASK)
    except OSError as e:
        raise InputError(path, "", f"cannot be locked for writing ({e.strerror or e})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once at import: toggling the umask later would race with other threads


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def append_jsonl(path: str | Path, record: dict) -> None:
    """Append one JSON line (metrics logs); a line is written with a single write call."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")

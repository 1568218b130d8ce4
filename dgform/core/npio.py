"""Reading files users hand to the CLI (.npy arrays, .npz archives, JSON) with errors that name the file.

Headers are checked before any data is read: an array whose header claims more bytes than the file
(or the archive member) holds, or more than ``MAX_BYTES``, is refused without allocating it; every
member of an archive is checked, whatever its name. JSON nested too deep for the parser is refused
like any other malformed JSON.
"""

from __future__ import annotations

import json
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from dgform.core.errors import InputError

MAX_BYTES = 2 << 30
"""Largest array accepted (2 GiB): far above any trajectory, depth frame or waypoint file."""

_NPZ_MAGIC = b"PK"
# numpy's header parser raises tokenize/syntax errors on mangled headers
_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, tokenize.TokenError, SyntaxError)


_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def _claimed_bytes(f: BinaryIO, path: str | Path, where: str) -> int:
    """Read a .npy header from ``f`` (the header only, no data): the bytes of data it claims."""
    version = np.lib.format.read_magic(f)
    if version not in _HEADER_READERS:
        raise InputError(path, where, f".npy format version {version} is not supported (expected 1.0 or 2.0)")
    shape, _, dtype = _HEADER_READERS[version](f)
    if dtype.hasobject:
        raise InputError(path, where, "holds Python objects; expected a numeric array")
    claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if claimed > MAX_BYTES:
        raise InputError(path, where, f"header claims {claimed / 2**30:.1f} GiB of data; the limit is "
                                      f"{MAX_BYTES / 2**30:.0f} GiB")
    return claimed


def _check(path: Path) -> None:
    """Refuse, before loading, any array whose header claims data the file does not hold."""
    with open(path, "rb") as f:
        if f.read(2) != _NPZ_MAGIC:
            f.seek(0)
            claimed = _claimed_bytes(f, path, "header")
            available = path.stat().st_size - f.tell()
            if claimed > available:
                raise InputError(path, "data", f"truncated: the header claims {claimed} bytes, the file holds "
                                               f"{available}")
            return
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():  # np.load reads any member that starts like a .npy, named so or not
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            with z.open(info) as member:
                if member.read(len(np.lib.format.MAGIC_PREFIX)) != np.lib.format.MAGIC_PREFIX:
                    raise InputError(path, name, "archive member is not a .npy array")
                member.seek(0)
                claimed = _claimed_bytes(member, path, name)
                if claimed > info.file_size:
                    raise InputError(path, name, "truncated: the header claims more data than the archive "
                                                 "member holds")


def read_numpy(path: str | Path, what: str = "a .npy/.npz array file") -> np.ndarray | dict[str, np.ndarray]:
    """A .npy file as an array, or a .npz archive as a dict of arrays (loaded, file closed)."""
    path = Path(path)
    try:
        _check(path)
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                return {k: loaded[k] for k in loaded.files}
        return loaded
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "", f"is a folder; expected {what}") from None
    except _READ_ERRORS as e:
        raise InputError(path, "", f"cannot be read as {what} ({type(e).__name__}: {e})") from None


def read_archive(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """A .npz archive as a dict of arrays; a bare .npy is refused as not ``what``."""
    loaded = read_numpy(path, what)
    if not isinstance(loaded, dict):
        raise InputError(path, "", f"expected {what}, got a single .npy array")
    return loaded


def read_json(path: str | Path, what: str = "a JSON file") -> object:
    """A JSON file's value; missing, unreadable, malformed or absurdly nested files raise InputError."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "", f"is a folder; expected {what}") from None
    except json.JSONDecodeError as e:
        raise InputError(path, f"line {e.lineno}", f"not valid JSON ({e.msg}); expected {what}") from None
    except RecursionError:
        raise InputError(path, "", f"nested too deeply; expected {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(path, "", f"cannot be read as {what} ({type(e).__name__}: {e})") from None

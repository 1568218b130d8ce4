"""Reading NumPy files users hand to the CLI (.npy arrays, .npz archives) with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dgform.errors import InputError


def read_numpy(path: str | Path, what: str = "a .npy/.npz array file") -> np.ndarray | dict[str, np.ndarray]:
    """A .npy file as an array, or a .npz archive as a dict of arrays (loaded, file closed)."""
    try:
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                return {k: loaded[k] for k in loaded.files}
        return loaded
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except (OSError, ValueError, EOFError) as e:
        raise InputError(path, "", f"cannot be read as {what} ({e})") from None


def read_archive(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """A .npz archive as a dict of arrays; a bare .npy is refused as not ``what``."""
    loaded = read_numpy(path, what)
    if not isinstance(loaded, dict):
        raise InputError(path, "", f"expected {what}, got a single .npy array")
    return loaded

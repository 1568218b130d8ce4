"""Reading one RGB-D frame from files for ``dgform graph``: bad files raise InputError naming them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dgform.errors import InputError
from dgform.npio import read_numpy


def load_rgb(path: str | Path) -> np.ndarray:
    """Colour image (PNG/JPEG, 8-bit) as uint8 RGB [H,W,3]."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(path, "", "not a readable image (expected an 8-bit PNG or JPEG)")
    if img.dtype != np.uint8:
        raise InputError(path, "", f"expected 8 bits per channel, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def load_depth(path: str | Path, shape: tuple[int, int]) -> np.ndarray:
    """Depth as float32 metres [H,W]: ``.npy`` in metres, or a 16-bit PNG in millimetres (0 = none).

    ``shape`` is the colour image's (H, W); a depth of another size is an error, not resampled.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "file not found")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        d = read_numpy(path, "a .npy array")
        if isinstance(d, dict):
            raise InputError(path, "", "expected a .npy depth array, got an .npz archive")
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[..., 0]
        if d.ndim != 2 or not np.issubdtype(d.dtype, np.number):
            raise InputError(path, "", f"expected a 2-D numeric array of metres, got {d.dtype} {d.shape}")
        depth = d.astype(np.float32)
    elif suffix == ".png":
        d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise InputError(path, "", "not a readable PNG")
        if d.dtype != np.uint16 or d.ndim != 2:
            raise InputError(path, "", f"expected a single-channel 16-bit PNG in millimetres, got {d.dtype} "
                                       f"with shape {d.shape}")
        depth = d.astype(np.float32) / 1000.0
    else:
        raise InputError(path, "", f"unsupported depth format {suffix!r} (expected .npy metres or 16-bit .png mm)")
    if depth.shape != tuple(shape):
        raise InputError(path, "", f"depth is {depth.shape[1]}x{depth.shape[0]} but the colour image is "
                                   f"{shape[1]}x{shape[0]}")
    return depth

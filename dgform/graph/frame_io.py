"""Reading one RGB-D frame from files for ``dgform graph``: bad files raise InputError naming them.

An image's size is read from its header (Pillow, lazily) before OpenCV decodes it, so a crafted
header cannot make the decoder allocate gigabytes; a depth map with no finite positive value is
refused rather than read as a flat board.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dgform.core.errors import InputError
from dgform.core.npio import read_numpy

MAX_PIXELS = 8192 * 8192
"""Largest frame accepted (67 Mpx; a ZED 2i frame is 2.2 Mpx at 2K)."""


def _check_image_size(path: Path) -> None:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            width, height = im.size
    except Image.DecompressionBombError:  # Pillow's own check, at 2 x its MAX_IMAGE_PIXELS
        raise InputError(path, "header", f"image of over {2 * Image.MAX_IMAGE_PIXELS / 1e6:.0f} Mpx is larger "
                                         f"than the limit of {MAX_PIXELS / 1e6:.0f} Mpx") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return  # not an image Pillow knows: OpenCV decides below
    if width * height > MAX_PIXELS:
        raise InputError(path, "header", f"image of {width}x{height} pixels is larger than the limit of "
                                         f"{MAX_PIXELS / 1e6:.0f} Mpx")


def _imread(path: Path, what: str):
    import cv2

    _check_image_size(path)
    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise InputError(path, "", f"not a readable image (expected {what})")
    return img


def load_rgb(path: str | Path) -> np.ndarray:
    """Colour image (PNG/JPEG, 8-bit) as uint8 RGB [H,W,3]."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "file not found")
    img = _imread(path, "an 8-bit PNG or JPEG")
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
        real = np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)
        if d.ndim != 2 or not real:
            raise InputError(path, "", f"expected a 2-D array of real numbers (metres), got {d.dtype} {d.shape}")
        depth = d.astype(np.float32)
    elif suffix == ".png":
        d = _imread(path, "a 16-bit PNG")
        if d.dtype != np.uint16 or d.ndim != 2:
            raise InputError(path, "", f"expected a single-channel 16-bit PNG in millimetres, got {d.dtype} "
                                       f"with shape {d.shape}")
        depth = d.astype(np.float32) / 1000.0
    else:
        raise InputError(path, "", f"unsupported depth format {suffix!r} (expected .npy metres or 16-bit .png mm)")
    if depth.shape != tuple(shape):
        raise InputError(path, "", f"depth is {depth.shape[1]}x{depth.shape[0]} but the colour image is "
                                   f"{shape[1]}x{shape[0]}")
    with np.errstate(invalid="ignore"):
        if not (np.isfinite(depth) & (depth > 0)).any():
            raise InputError(path, "", "no valid depth: every value is NaN, infinite or <= 0")
    return depth

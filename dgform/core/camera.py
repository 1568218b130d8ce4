"""Pinhole camera in docs/design.md's conventions, shared by the sim renderer, graph abstraction and capture.

K is 3x3; ``T_board_camera`` maps camera coordinates to the board frame (p_board = T @ p_camera);
camera axes are OpenCV's (x right, y down, z forward); depth is z-depth in metres; pixel centres are
at integer (u, v) = (column, row).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dgform.core import atomic
from dgform.core.errors import InputError
from dgform.core.geometry import invert_transform

MAX_SIDE_PX = 1 << 16
"""Widest or tallest image a camera file may declare (a ZED 2i frame is 2208 px wide at 2K)."""


@dataclass(frozen=True)
class Camera:
    K: np.ndarray
    T_board_camera: np.ndarray
    width: int
    height: int

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float)
        T = np.asarray(self.T_board_camera, dtype=float)
        if K.shape != (3, 3):
            raise ValueError(f"Camera.K must be 3x3, got {K.shape}")
        if T.shape != (4, 4):
            raise ValueError(f"Camera.T_board_camera must be 4x4, got {T.shape}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "T_board_camera", T)

    @property
    def T_camera_board(self) -> np.ndarray:
        return invert_transform(self.T_board_camera)

    def project(self, p_board: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Board points [..., 3] -> pixel coordinates [..., 2] (u, v) and z-depth [...]."""
        Tcb = self.T_camera_board
        # einsum, not @: numpy's matmul with a 3-wide inner dimension is ~30x slower on [n,3] arrays
        p_cam = np.einsum("...j,ij->...i", np.asarray(p_board, dtype=float), Tcb[:3, :3]) + Tcb[:3, 3]
        z = p_cam[..., 2]
        uvw = np.einsum("...j,ij->...i", p_cam, self.K)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[..., :2] / z[..., None]
        return uv, z

    def deproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixel coordinates [..., 2] and z-depth [...] -> board points [..., 3]."""
        uv = np.asarray(uv, dtype=float)
        depth = np.asarray(depth, dtype=float)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        x = (uv[..., 0] - cx) / fx * depth
        y = (uv[..., 1] - cy) / fy * depth
        p_cam = np.stack([x, y, depth], axis=-1)
        T = self.T_board_camera
        return np.einsum("...j,ij->...i", p_cam, T[:3, :3]) + T[:3, 3]

    def pixel_rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray origins and unit directions in the board frame through pixel coordinates [..., 2]."""
        p = self.deproject(uv, np.ones(np.shape(uv)[:-1]))
        origin = np.broadcast_to(self.T_board_camera[:3, 3], p.shape)
        d = p - origin
        return origin, d / np.linalg.norm(d, axis=-1, keepdims=True)

    def to_json(self) -> dict:
        return {"K": self.K.tolist(), "T_board_camera": self.T_board_camera.tolist(),
                "width": int(self.width), "height": int(self.height)}

    def save(self, path: str | Path) -> Path:
        return atomic.write_json(path, self.to_json())

    @classmethod
    def from_json(cls, obj: dict, source: str | Path = "<camera>",
                  width: int | None = None, height: int | None = None) -> "Camera":
        """Parse a camera dict; width/height may come from the image when the file lacks them."""
        K, w, h = parse_intrinsics(obj, source, width, height)
        T = _matrix(obj, "T_board_camera", (4, 4), source)
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise InputError(source, "T_board_camera", "rotation part is not a proper rotation matrix")
        return cls(K, T, w, h)

    @classmethod
    def load(cls, path: str | Path, width: int | None = None, height: int | None = None) -> "Camera":
        path = Path(path)
        try:  # (dgform.core.npio.read_json says the same, a layer above this module)
            obj = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(path, "", "file not found") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
            raise InputError(path, "", f"not a readable camera JSON ({type(e).__name__})") from None
        return cls.from_json(obj, path, width, height)


def _matrix(obj: dict, key: str, shape: tuple[int, int], source: str | Path) -> np.ndarray:
    if key not in obj:
        raise InputError(source, key, f"missing key {key!r} ({shape[0]}x{shape[1]} matrix)")
    try:
        a = np.asarray(obj[key], dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(source, key, f"expected a {shape[0]}x{shape[1]} matrix of numbers") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(source, key, f"expected a finite {shape[0]}x{shape[1]} matrix, got shape {a.shape}")
    return a


def _image_size(value, source: str | Path, key: str) -> int:
    """A width or height: a positive whole number of pixels, at most ``MAX_SIDE_PX``."""
    whole = type(value) is int or (type(value) is float and value.is_integer())
    if not whole or not 1 <= value <= MAX_SIDE_PX:
        raise InputError(source, key, f"{str(value)[:40]}; expected a positive whole number of pixels")
    return int(value)


def parse_intrinsics(obj, source: str | Path = "<camera>", width: int | None = None,
                     height: int | None = None) -> tuple[np.ndarray, int, int]:
    """(K, width, height) of a camera dict: K 3x3 with positive focal lengths; a missing size comes from
    ``width``/``height`` (the image), else from the principal point."""
    if not isinstance(obj, dict):
        raise InputError(source, "top level", "expected a JSON object with K and T_board_camera")
    K = _matrix(obj, "K", (3, 3), source)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(source, "K", "focal lengths K[0][0] and K[1][1] must be positive")
    w = obj.get("width", width)
    h = obj.get("height", height)
    w = int(round(2 * K[0, 2] + 1)) if w is None else w
    h = int(round(2 * K[1, 2] + 1)) if h is None else h
    return K, _image_size(w, source, "width"), _image_size(h, source, "height")


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_board_camera for a camera at ``eye`` looking at ``target`` (OpenCV axes: y down in the image)."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=float)
    if abs(np.dot(z, up)) > 0.999:  # looking straight down: image up is board +y
        up = np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def intrinsics(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    fy = 0.5 * height / np.tan(np.radians(fov_y_deg) / 2)
    return np.array([[fy, 0.0, (width - 1) / 2], [0.0, fy, (height - 1) / 2], [0.0, 0.0, 1.0]])


def capsule_windows(K: np.ndarray, ends_cam: np.ndarray, r: float, H: int, W: int) -> np.ndarray:
    """Image windows [B, 4] (row start, row stop, column start, column stop) holding each frame's
    capsule of radius ``r`` (the rolling pin), its ends [B, 2, 3] given in the camera frames, for intrinsics K [B, 3, 3] (the whole
    image where an end is behind the camera): no pixel outside its window can see the capsule."""
    z = ends_cam[..., 2] - r
    behind = np.any(z <= 1e-3, axis=1)
    focal = np.stack([K[:, 0, 0], K[:, 1, 1]], axis=-1)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = ends_cam[..., :2] / ends_cam[..., 2:] * focal + K[:, None, :2, 2]
        pad = (r * K[:, 0, 0] / z.min(axis=1) + 2)[:, None]
    lo, hi = np.floor(uv.min(axis=1) - pad), np.ceil(uv.max(axis=1) + pad) + 1
    win = np.stack([np.clip(lo[:, 1], 0, H), np.clip(hi[:, 1], 0, H), np.clip(lo[:, 0], 0, W),
                    np.clip(hi[:, 0], 0, W)], axis=-1)
    win[behind] = (0, H, 0, W)
    return win.astype(np.int32)


def capsule_mask(camera: Camera, ends_board: np.ndarray, r: float, margin_px: int = 2) -> np.ndarray:
    """bool [H,W]: the pixels whose ray passes within ``r`` of the segment ``ends_board`` [2,3] (a
    rolling pin whose pose is known: the manipulator nodes), grown by ``margin_px`` for the pin's
    anti-aliased and shaded rim. Only the capsule's image window is computed."""
    H, W = camera.height, camera.width
    Tcb = camera.T_camera_board
    ends = np.asarray(ends_board, float) @ Tcb[:3, :3].T + Tcb[:3, 3]
    r0, r1, c0, c1 = capsule_windows(camera.K[None], ends[None], r, H, W)[0]
    mask = np.zeros((H, W), bool)
    if r0 >= r1 or c0 >= c1:
        return mask
    K = camera.K
    u = ((np.arange(c0, c1) - K[0, 2]) / K[0, 0])[None, :]  # a pixel's ray per unit z: (u, v, 1)
    v = ((np.arange(r0, r1) - K[1, 2]) / K[1, 1])[:, None]
    a, e = ends[0], ends[1] - ends[0]
    # closest points of each ray s d (s >= 0) and the segment a + t e (t in [0, 1]): min over s of
    # the squared distance is convex in t, so the segment's optimum is the line's clamped. The dot
    # products with d are sums of a row and a column term: no [h,w,3] arrays
    dd = u * u + (v * v + 1.0)
    de, da = e[0] * u + (e[1] * v + e[2]), a[0] * u + (a[1] * v + a[2])
    ee, ea, aa = float(e @ e), float(e @ a), float(a @ a)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip((de * da - dd * ea) / (dd * ee - de * de), 0.0, 1.0)
    t = np.where(np.isfinite(t), t, 0.0)
    along = da + t * de
    s = np.maximum(along / dd, 0.0)
    gap2 = s * (s * dd - 2.0 * along) + aa + t * (2.0 * ea + t * ee)  # |s d - a - t e|^2
    mask[r0:r1, c0:c1] = gap2 <= r * r
    if margin_px > 0 and mask.any():
        k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
        mask = cv2.dilate(mask.view(np.uint8), k).view(bool)
    return mask

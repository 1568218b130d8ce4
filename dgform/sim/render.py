"""RGB-D renderer for the dough scene: particles as a solid surface over the board, plus the pin.

Images follow DESIGN.md: rgb uint8 HxWx3, depth float32 z-depth in metres (NaN where a ray hits
nothing), cameras as ``dgform.camera.Camera``. Particles are splatted as small spheres into a
z-buffer (``np.minimum.at`` over flat pixel indices, one call for a whole batch), small holes are
closed, and the board (z = 0 plane) and the pin (an analytically ray-cast capsule) are composited.

Two cameras: ``topdown_camera`` is the paper's 128 x 128 observation camera (optionally jittered,
the paper's "camera positions" generalization); ``head_camera`` is a perspective view from CURI's
head for synthetic ZED-like recordings.

The default top-down camera sits 1.0 m above the board with a 50 degree field of view, so one pixel
covers ``CameraConfig().meters_per_pixel`` = 2 * 1.0 * tan(25 deg) / 128 = 7.29 mm of the board
plane; ``dgform graph`` uses this as its default ``--meters-per-pixel``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from dgform.camera import Camera, intrinsics, look_at


@dataclass(frozen=True)
class CameraConfig:
    """The top-down observation camera (paper: 128 x 128 RGB-D from above) and its jitter ranges."""

    width: int = 128
    height: int = 128
    height_m: float = 1.0
    """Camera height above the board plane."""
    fov_deg: float = 50.0
    """Vertical field of view (square pixels)."""
    jitter_xy_m: float = 0.03
    """Uniform +- offset of the camera position in board x and y."""
    jitter_height_m: float = 0.1
    jitter_tilt_deg: float = 5.0
    """Uniform +- tilt of the optical axis away from straight down, about board x and y."""
    jitter_yaw_deg: float = 10.0
    """Uniform +- rotation of the image about the optical axis."""

    @property
    def meters_per_pixel(self) -> float:
        """Board-plane size of one pixel for the unjittered camera."""
        return 2.0 * self.height_m * math.tan(math.radians(self.fov_deg) / 2) / self.height


@dataclass(frozen=True)
class HeadCameraConfig:
    """CURI's head camera (a ZED 2i: 72 x 44 deg field of view at 16:9) looking at the board."""

    width: int = 640
    height: int = 360
    fov_deg: float = 44.0
    """Vertical field of view."""
    eye: tuple[float, float, float] = (0.0, -0.75, 0.65)
    """Camera position in the board frame: behind the near board edge (y < 0), above it."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    jitter_eye_m: float = 0.05
    jitter_target_m: float = 0.03


@dataclass(frozen=True)
class RenderConfig:
    """Scene look: colours chosen so dough, board, table and pin separate cleanly in HSV."""

    board_size_m: tuple[float, float] = (0.8, 0.6)
    board_rgb: tuple[int, int, int] = (165, 180, 200)
    """Light grey-blue board."""
    table_rgb: tuple[int, int, int] = (95, 95, 100)
    dough_rgb: tuple[int, int, int] = (225, 190, 120)
    """Warm yellow-beige dough (HSV hue about 20 on OpenCV's 0..180 scale)."""
    pin_rgb: tuple[int, int, int] = (120, 45, 35)
    """Dark red-brown rolling pin."""
    dough_volume_m3: float = 0.3 * 0.3 * 0.1
    """Volume the particles fill (the default dough), to derive their spacing from their count."""
    splat_spacing: float = 0.75
    """Sphere radius per particle as a fraction of the particle spacing (V / N)^(1/3): large enough
    that neighbours overlap into a solid surface (7.2 mm for 10k particles, 12.4 mm for 2k)."""
    splat_radius_m: float | None = None
    """Fixed sphere radius instead of the spacing rule."""

    def splat_radius(self, n_particles: int) -> float:
        if self.splat_radius_m is not None:
            return self.splat_radius_m
        return self.splat_spacing * (self.dough_volume_m3 / max(n_particles, 1)) ** (1 / 3)
    max_splat_px: int = 12
    """Cap on the splat radius in pixels (keeps close-up head-camera renders bounded)."""
    close_px: int = 1
    """Radius of the morphological closing that fills holes between splats."""
    light_dir: tuple[float, float, float] = (0.3, -0.5, 1.0)
    """Direction towards the light, board frame."""
    ambient: float = 0.55
    height_gain: float = 0.8
    """Extra brightness per metre of dough height (taller dough is a little lighter)."""
    splat_chunk: int = 8
    """Frames splatted together: one vectorised pass over a few frames keeps its arrays in cache
    (a pass over a whole batch of 64 is slower; compare with ``dgform bench graph``)."""


class RGBD(NamedTuple):
    rgb: np.ndarray
    """uint8 [H, W, 3] or [B, H, W, 3]."""
    depth: np.ndarray
    """float32 z-depth in metres, [H, W] or [B, H, W]; NaN where nothing is hit."""
    camera: Camera | list[Camera]


def topdown_camera(cfg: CameraConfig = CameraConfig(), rng: np.random.Generator | None = None) -> Camera:
    """Pinhole camera looking straight down at the board centre (image up = board +y).

    With ``rng`` the pose is jittered within ``cfg``'s ranges (position, height, tilt, yaw).
    """
    eye = np.array([0.0, 0.0, cfg.height_m])
    T = look_at(eye, np.zeros(3))
    if rng is not None:
        dx, dy = rng.uniform(-cfg.jitter_xy_m, cfg.jitter_xy_m, size=2)
        dz = rng.uniform(-cfg.jitter_height_m, cfg.jitter_height_m)
        tx, ty = np.radians(rng.uniform(-cfg.jitter_tilt_deg, cfg.jitter_tilt_deg, size=2))
        yaw = np.radians(rng.uniform(-cfg.jitter_yaw_deg, cfg.jitter_yaw_deg))
        R = _rot("z", yaw) @ _rot("y", ty) @ _rot("x", tx)
        T = T.copy()
        T[:3, :3] = R @ T[:3, :3]
        T[:3, 3] = eye + np.array([dx, dy, dz])
    K = intrinsics(cfg.width, cfg.height, cfg.fov_deg)
    return Camera(K, T, cfg.width, cfg.height)


def head_camera(cfg: HeadCameraConfig = HeadCameraConfig(), rng: np.random.Generator | None = None) -> Camera:
    """Perspective camera in CURI's head: behind and above the near board edge, tilted down."""
    eye = np.array(cfg.eye, dtype=float)
    target = np.array(cfg.target, dtype=float)
    if rng is not None:
        eye = eye + rng.uniform(-cfg.jitter_eye_m, cfg.jitter_eye_m, size=3)
        target = target + rng.uniform(-cfg.jitter_target_m, cfg.jitter_target_m, size=3)
    K = intrinsics(cfg.width, cfg.height, cfg.fov_deg)
    return Camera(K, look_at(eye, target), cfg.width, cfg.height)


def render_rgbd(particles: np.ndarray, camera: Camera | Sequence[Camera], *,
                pin_ends: np.ndarray | None = None, pin_radius: float = 0.03,
                cfg: RenderConfig = RenderConfig()) -> RGBD:
    """Render particles [N,3] or [B,N,3] (board frame) with an optional pin capsule.

    ``pin_ends`` are the two handle positions ([2,3] or [B,2,3]); ``None`` hides the pin. ``camera``
    is one camera for all frames or one per frame (all of the same size).
    """
    P = np.asarray(particles, dtype=np.float64)
    single = P.ndim == 2
    if single:
        P = P[None]
    B = P.shape[0]
    cams = [camera] * B if isinstance(camera, Camera) else list(camera)
    if len(cams) != B:
        raise ValueError(f"render_rgbd: {len(cams)} cameras for {B} frames")
    W, H = cams[0].width, cams[0].height
    if any((c.width, c.height) != (W, H) for c in cams):
        raise ValueError("render_rgbd: all cameras of a batch must have the same image size")
    pins = None
    if pin_ends is not None:
        pins = np.broadcast_to(np.asarray(pin_ends, dtype=np.float64), (B, 2, 3))

    c = max(cfg.splat_chunk, 1)
    dough_z = np.concatenate([_splat(P[i:i + c], cams[i:i + c], cfg) for i in range(0, B, c)])
    rgb = np.empty((B, H, W, 3), np.uint8)
    depth = np.empty((B, H, W), np.float32)
    for b, cam in enumerate(cams):
        rgb[b], depth[b] = _compose(dough_z[b], cam, None if pins is None else pins[b], pin_radius, cfg)
    if single:
        return RGBD(rgb[0], depth[0], cams[0])
    return RGBD(rgb, depth, cams)


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _splat(P: np.ndarray, cams: list[Camera], cfg: RenderConfig) -> np.ndarray:
    """Z-buffer of particle spheres, [B,H,W] float32 (inf = no dough), for the whole batch at once."""
    B, N, _ = P.shape
    W, H = cams[0].width, cams[0].height
    radius = cfg.splat_radius(N)
    Tcb = np.stack([c.T_camera_board for c in cams]).astype(np.float32)
    K = np.stack([c.K for c in cams]).astype(np.float32)
    pc = np.matmul(P.astype(np.float32), Tcb[:, :3, :3].transpose(0, 2, 1)) + Tcb[:, None, :3, 3]
    z = pc[..., 2]
    zs = np.maximum(z, 1e-3)
    u = (K[:, None, 0, 0] * pc[..., 0] / zs + K[:, None, 0, 2]).ravel()
    v = (K[:, None, 1, 1] * pc[..., 1] / zs + K[:, None, 1, 2]).ravel()
    r_px = np.minimum(radius * K[:, None, 0, 0] / zs, cfg.max_splat_px).ravel()
    z, zs = z.ravel(), zs.ravel()
    front = (z > 1e-3) & (u > -cfg.max_splat_px) & (u < W + cfg.max_splat_px) \
        & (v > -cfg.max_splat_px) & (v < H + cfg.max_splat_px)
    # stencil: every pixel offset a sphere of the largest radius can reach from any sub-pixel centre
    reach = float(r_px[front].max(initial=0.5)) + math.sqrt(0.5)
    R = int(math.floor(reach))
    d = np.arange(-R, R + 1, dtype=np.float32)
    du, dv = (a.ravel() for a in np.meshgrid(d, d))
    near = du * du + dv * dv <= reach * reach
    du, dv = du[near], dv[near]
    u0, v0 = np.rint(u), np.rint(v)
    own2 = ((u - u0) ** 2 + (v - v0) ** 2) / np.maximum(r_px * r_px, 1e-12)  # own pixel, in radii^2
    z_own = np.where(own2 <= 1.0, z - np.sqrt(np.clip(1.0 - own2, 0.0, 1.0)) * radius, np.inf)
    front &= _maybe_visible(z - radius, z_own, u0, v0, front, B, N, H, W, R)
    p = np.flatnonzero(front)
    u, v, u0, v0, r2 = u[p], v[p], u0[p], v0[p], np.maximum(r_px[p] ** 2, 1e-12)
    # squared distance from each particle's true projection to each stencil pixel centre
    ui = u0[:, None] + du
    vi = v0[:, None] + dv
    d2 = (ui - u[:, None]) ** 2 + (vi - v[:, None]) ** 2
    n, k = np.nonzero((d2 <= r2[:, None]) & (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H))
    # front surface of the sphere: nearer than the centre by sqrt(r^2 - d^2), in metres
    bump = np.sqrt(np.clip(1.0 - d2[n, k] / r2[n], 0.0, 1.0)) * radius
    flat = ((p[n] // N) * H + vi[n, k].astype(np.int64)) * W + ui[n, k].astype(np.int64)
    zbuf = np.full(B * H * W, np.inf, np.float32)
    np.minimum.at(zbuf, flat, z[p[n]] - bump)
    return zbuf.reshape(B, H, W)


def _maybe_visible(z_near: np.ndarray, z_own: np.ndarray, u0: np.ndarray, v0: np.ndarray, front: np.ndarray,
                   B: int, N: int, H: int, W: int, R: int) -> np.ndarray:
    """Cull particles buried under the surface before the full stencil splat (exact, conservative).

    Each particle's splat value at its own centre pixel (``z_own``) bounds the final depth there
    from above; a particle whose nearest point (``z_near``) is behind the largest such bound over
    its whole stencil can win no pixel, so it is dropped.
    """
    import cv2

    inside = front & (u0 >= 0) & (u0 < W) & (v0 >= 0) & (v0 < H)
    flat = (np.arange(B * N) // N * H + np.clip(v0, 0, H - 1).astype(np.int64)) * W \
        + np.clip(u0, 0, W - 1).astype(np.int64)
    bound = np.full(B * H * W, np.inf, np.float32)
    np.minimum.at(bound, flat[inside], z_own[inside])
    kernel = np.ones((2 * R + 1, 2 * R + 1), np.uint8)
    frames = bound.reshape(B, H, W)
    around = np.stack([cv2.dilate(f, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf) for f in frames])
    return ~inside | (z_near < around.reshape(-1)[flat])


def _close_holes(z: np.ndarray, radius: int) -> np.ndarray:
    """Fill pixels inside small gaps between splats with their nearest-surface depth."""
    import cv2

    if radius <= 0:
        return z
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    mask = np.isfinite(z).astype(np.uint8)
    closed = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k).astype(bool)
    new = closed & ~mask.astype(bool)
    if new.any():
        z = z.copy()
        z[new] = cv2.erode(z, k)[new]
    return z


def _pixel_rays(cam: Camera) -> np.ndarray:
    """Camera-frame ray directions with unit z, [H,W,3]: depth t along them is the z-depth."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    K = cam.K
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def _plane_depth(rays: np.ndarray, cam: Camera) -> np.ndarray:
    """z-depth of the board plane z = 0 along each ray (inf where the ray never reaches it)."""
    T = cam.T_board_camera
    dz = rays @ T[2, :3]
    oz = T[2, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -oz / dz
    return np.where((dz < 0) & (oz > 0) | (dz > 0) & (oz < 0), t, np.inf)


def _capsule_depth(rays: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray-capsule intersection in the camera frame: z-depth [...] (inf = miss) and unit normals [...,3]."""
    n = np.linalg.norm(rays, axis=-1, keepdims=True)
    rd = rays / n
    ba = b - a
    oa = -a
    baba = ba @ ba
    bard = rd @ ba
    baoa = oa @ ba
    rdoa = rd @ oa
    oaoa = oa @ oa
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    with np.errstate(divide="ignore", invalid="ignore"):
        t_body = (-qb - np.sqrt(np.maximum(h, 0))) / qa
    y = baoa + t_body * bard
    body = (h >= 0) & (y > 0) & (y < baba) & (qa > 1e-12)
    # caps: the sphere at whichever end the body test fell past
    oc = np.where((y <= 0)[..., None], oa, -b)
    b2 = np.einsum("...i,...i->...", rd, oc)
    c2 = np.einsum("...i,...i->...", oc, oc) - r * r
    h2 = b2 * b2 - c2
    t_cap = -b2 - np.sqrt(np.maximum(h2, 0))
    t = np.where(body, t_body, np.where(h2 >= 0, t_cap, np.inf))
    t = np.where(t > 0, t, np.inf)
    p = rd * np.where(np.isfinite(t), t, 0.0)[..., None]
    s = np.clip(((p - a) @ ba) / baba, 0.0, 1.0)
    nrm = p - (a + s[..., None] * ba)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
    return t * rd[..., 2], nrm


def _normals(z: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals of a depth map (facing the camera)."""
    pts = rays * z[..., None]
    gy, gx = np.gradient(pts, axis=(0, 1))
    n = np.cross(gx, gy)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    flip = np.einsum("...i,...i->...", n, rays) > 0
    return np.where(flip[..., None], -n, n)


_BACKGROUND_CACHE: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _background(cam: Camera, cfg: RenderConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays, board-plane depth and board/table colours of one camera (cached: fixed cameras repeat)."""
    key = cam.K.tobytes() + cam.T_board_camera.tobytes() + bytes(repr((cam.width, cam.height, cfg)), "utf8")
    if key not in _BACKGROUND_CACHE:
        rays = _pixel_rays(cam)
        plane_z = _plane_depth(rays, cam)
        T = cam.T_board_camera
        hit = rays * np.where(np.isfinite(plane_z), plane_z, 0.0)[..., None] @ T[:3, :3].T + T[:3, 3]
        bx, by = cfg.board_size_m
        on_board = (np.abs(hit[..., 0]) <= bx / 2) & (np.abs(hit[..., 1]) <= by / 2)
        rgb = np.where(on_board[..., None], np.array(cfg.board_rgb, np.float32), np.array(cfg.table_rgb, np.float32))
        rgb[~np.isfinite(plane_z)] = 0.0
        if len(_BACKGROUND_CACHE) >= 16:
            _BACKGROUND_CACHE.pop(next(iter(_BACKGROUND_CACHE)))
        _BACKGROUND_CACHE[key] = (rays, plane_z.astype(np.float32), rgb)
    return _BACKGROUND_CACHE[key]


def _bbox(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    H, W = mask.shape
    return (slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, H)),
            slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, W)))


def _pin_window(cam: Camera, ends_cam: np.ndarray, r: float) -> tuple[slice, slice]:
    """Image window that contains the capsule's projection (the whole image if an end is behind)."""
    H, W = cam.height, cam.width
    z = ends_cam[:, 2] - r
    if np.any(z <= 1e-3):
        return slice(0, H), slice(0, W)
    uv = ends_cam[:, :2] / ends_cam[:, 2:] * np.diag(cam.K)[:2] + cam.K[:2, 2]
    pad = r * cam.K[0, 0] / z.min() + 2
    lo = np.floor(uv.min(axis=0) - pad).astype(int)
    hi = np.ceil(uv.max(axis=0) + pad).astype(int) + 1
    return slice(int(np.clip(lo[1], 0, H)), int(np.clip(hi[1], 0, H))), slice(int(np.clip(lo[0], 0, W)), int(np.clip(hi[0], 0, W)))


def _compose(dough_z: np.ndarray, cam: Camera, pin: np.ndarray | None, pin_radius: float,
             cfg: RenderConfig) -> tuple[np.ndarray, np.ndarray]:
    """One frame: board/table plane, dough surface and pin, nearest wins; then shading."""
    import cv2

    rays, plane_z, background = _background(cam, cfg)
    Rcb = cam.T_camera_board[:3, :3]
    light = Rcb @ np.asarray(cfg.light_dir, dtype=float)
    light /= np.linalg.norm(light)

    dough_z = _close_holes(dough_z, cfg.close_px)
    is_dough = np.isfinite(dough_z) & (dough_z <= plane_z)
    depth = np.where(is_dough, dough_z, plane_z)
    rgb = background.copy()

    if is_dough.any():
        win = _bbox(is_dough, 1)
        m, zw, rw = is_dough[win], dough_z[win], rays[win]
        # fill the outside of the dough with its nearest depth so the edge normals stay finite
        zin = np.where(m, zw, np.inf).astype(np.float32)
        dz = np.where(m, zw, cv2.erode(zin, np.ones((3, 3), np.uint8)))
        dz = np.where(np.isfinite(dz), dz, depth[win])
        nrm = _normals(dz, rw)
        T = cam.T_board_camera
        height = (rw * dz[..., None]) @ T[2, :3] + T[2, 3]
        lambert = np.clip(nrm @ light, 0.0, 1.0)
        shade = (cfg.ambient + (1 - cfg.ambient) * lambert) * (1 + cfg.height_gain * np.clip(height, 0, 0.1))
        dough = np.clip(np.asarray(cfg.dough_rgb, np.float32) * shade[..., None], 0, 255)
        rgb[win][m] = dough[m]

    if pin is not None:
        ends = pin @ Rcb.T + cam.T_camera_board[:3, 3]
        win = _pin_window(cam, ends, pin_radius)
        pin_z, pin_n = _capsule_depth(rays[win], ends[0], ends[1], pin_radius)
        front = pin_z < depth[win]
        shade = cfg.ambient + (1 - cfg.ambient) * np.clip(pin_n @ light, 0.0, 1.0)
        rgb[win][front] = np.asarray(cfg.pin_rgb, np.float32) * shade[front][:, None]
        depth[win][front] = pin_z[front]

    depth = np.where(np.isfinite(depth), depth, np.nan).astype(np.float32)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), depth

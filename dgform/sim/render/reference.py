"""The NumPy RGB-D renderer: the reference the Taichi kernels (``kernels``) are tested against.

Particles are splatted as small spheres into a z-buffer (``np.minimum.at`` over flat pixel indices,
one call for a whole batch), small holes are closed, and the board (z = 0 plane) and the pin (an
analytically ray-cast capsule) are composited. Conventions and look are ``dgform.sim.render.rgbd``'s.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from dgform.core.camera import Camera, capsule_windows
from dgform.core.rig import RIG
from dgform.sim.render.config import RenderConfig
from dgform.sim.render.rgbd import RGBD, frames


def render_rgbd_numpy(particles: np.ndarray, camera: Camera | Sequence[Camera], *,
                      pin_ends: np.ndarray | None = None, pin_radius: float = RIG.pin_radius_m,
                      cfg: RenderConfig = RenderConfig()) -> RGBD:
    """``dgform.sim.render.rgbd.render_rgbd`` computed in NumPy (same arguments, same result)."""
    P, cams, single = frames(particles, camera)
    P = P.astype(np.float64)
    B, H, W = len(cams), cams[0].height, cams[0].width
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
        r0, r1, c0, c1 = capsule_windows(cam.K[None], ends[None], pin_radius, cam.height, cam.width)[0]
        win = slice(r0, r1), slice(c0, c1)
        pin_z, pin_n = _capsule_depth(rays[win], ends[0], ends[1], pin_radius)
        front = pin_z < depth[win]
        shade = cfg.ambient + (1 - cfg.ambient) * np.clip(pin_n @ light, 0.0, 1.0)
        rgb[win][front] = np.asarray(cfg.pin_rgb, np.float32) * shade[front][:, None]
        depth[win][front] = pin_z[front]

    depth = np.where(np.isfinite(depth), depth, np.nan).astype(np.float32)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), depth

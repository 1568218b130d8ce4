"""RGB-D renderer for the dough scene: particles as a solid surface over the board, plus the pin.

Images follow docs/design.md: rgb uint8 HxWx3, depth float32 z-depth in metres (NaN where a ray hits
nothing), cameras as ``dgform.core.camera.Camera``. Particles are splatted as small spheres into a
z-buffer, small holes are closed, and the board (z = 0 plane) and the pin (an analytically ray-cast
capsule) are composited.

Two entry points, both Taichi kernels on the simulator's arch (``kernels``):
``render_rgbd`` for particles given as arrays, ``render_env`` for a ``DoughEnv``'s particle field
(no host copy; the pin shown, hidden, or both from one pass). ``reference.render_rgbd_numpy`` is
the NumPy reference they are tested against.

Two cameras: ``topdown_camera`` is the paper's 128 x 128 observation camera (optionally jittered,
the paper's "camera positions" generalization); ``head_camera`` is a perspective view from CURI's
head for synthetic ZED-like recordings.

The default top-down camera sits 1.0 m above the board with a 50 degree field of view, so one pixel
covers ``CameraConfig().meters_per_pixel`` = 2 * 1.0 * tan(25 deg) / 128 = 7.29 mm of the board
plane; ``dgform graph`` uses this as its default ``--meters-per-pixel``.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple, Sequence

import numpy as np

from dgform.core.camera import Camera, intrinsics, look_at
from dgform.core.errors import InputError
from dgform.core.rig import RIG
from dgform.sim.render.config import CameraConfig, HeadCameraConfig, RenderConfig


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


class RGBDLayers(NamedTuple):
    """One render of a batch seen two ways: without the pin (what the simulator knows is there) and
    with it (what a camera sees)."""

    no_pin: RGBD
    with_pin: RGBD


def frames(particles: np.ndarray, camera: Camera | Sequence[Camera]) -> tuple[np.ndarray, list[Camera], bool]:
    """Particles as [B, N, 3] float64, one camera per frame, and whether a single frame was given."""
    P = np.asarray(particles, dtype=np.float64)
    single = P.ndim == 2
    if single:
        P = P[None]
    return P, batch_cameras(camera, P.shape[0]), single


def batch_cameras(camera: Camera | Sequence[Camera], B: int) -> list[Camera]:
    """One camera per frame of a batch of B (one camera is shared); all must have one image size."""
    cams = [camera] * B if isinstance(camera, Camera) else list(camera)
    if len(cams) != B:
        raise InputError("render", "cameras", f"{len(cams)} cameras for {B} frames; expected one, or one per frame")
    W, H = cams[0].width, cams[0].height
    if any((c.width, c.height) != (W, H) for c in cams):
        raise InputError("render", "cameras", f"all cameras of a batch must have one image size ({W}x{H}), got "
                         f"{sorted({(c.width, c.height) for c in cams})}")
    return cams


def _kernels():
    """The Taichi renderer, imported on first use so that importing cameras and configs stays light;
    Taichi starts on the arch already in use (the simulator's), or on the CPU."""
    from dgform.core.runtime import init_taichi, taichi_arch

    init_taichi(taichi_arch() or "cpu")
    from dgform.sim.render import kernels as render_kernels

    return render_kernels


def render_rgbd(particles: np.ndarray, camera: Camera | Sequence[Camera], *,
                pin_ends: np.ndarray | None = None, pin_radius: float = RIG.pin_radius_m,
                cfg: RenderConfig = RenderConfig()) -> RGBD:
    """Render particles [N,3] or [B,N,3] (board frame) with an optional pin capsule.

    ``pin_ends`` are the two handle positions ([2,3] or [B,2,3]); ``None`` hides the pin. ``camera``
    is one camera for all frames or one per frame (all of the same size). Runs the Taichi kernels;
    ``dgform.sim.render.reference.render_rgbd_numpy`` is the same renderer in NumPy.
    """
    P, cams, single = frames(particles, camera)
    rk = _kernels()
    pinned = pin_ends is not None
    rgb, depth = rk.render_layers(np.ascontiguousarray(P, dtype=np.float32), np.zeros(3), 1.0, P.shape[1], cams,
                                  pin_ends, pin_radius, cfg, plain=not pinned, pinned=pinned)
    if single:
        return RGBD(rgb[0, 0], depth[0, 0], cams[0])
    return RGBD(rgb[0], depth[0], cams)


def render_env(env, cameras: Camera | Sequence[Camera], *, pin: bool | Literal["both"] = True,
               cfg: RenderConfig = RenderConfig()) -> RGBD | RGBDLayers:
    """Render every env of a ``DoughEnv`` from its particle field on the simulator's arch.

    The particles stay on the device (no host copy); ``cameras`` is one camera or one per env (e.g.
    jittered). ``pin`` True / False draws or hides each env's pin at its handles; ``"both"`` returns
    ``RGBDLayers(no_pin, with_pin)`` from one pass, for a learner that observes the scene with the
    pin and supervises on the dough alone. Images are batched: rgb [B,H,W,3], depth [B,H,W].
    The result equals ``render_rgbd(env.particles(), cameras, pin_ends=..., pin_radius=...)``.
    """
    from dgform.sim.device import positions
    from dgform.sim.units import sim_offset

    if pin not in (True, False, "both"):
        raise InputError("render_env", "pin", f"must be True, False or 'both', got {pin!r}")
    cams = batch_cameras(cameras, env.n_envs)
    rk = _kernels()
    c = env.cfg
    rgb, depth = rk.render_layers(positions(env.solver), sim_offset(c), c.m_per_unit, c.n_particles, cams,
                                  env.handle_poses()[:, :, :3], env.pin_radius, cfg,
                                  plain=pin is not True, pinned=pin is not False)
    if pin == "both":
        return RGBDLayers(RGBD(rgb[0], depth[0], cams), RGBD(rgb[1], depth[1], cams))
    return RGBD(rgb[0], depth[0], cams)


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


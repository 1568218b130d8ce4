"""Analytic RGB-D frames for the graph tests: an elliptic dough slab (vertical walls) on a board,
seen by any pinhole camera, ray-cast per sub-pixel and averaged (anti-aliased colour), with the
depth of the pixel-centre ray. Written independently of the simulator's renderer, so the tests do
not share its assumptions (colours, splats, no anti-aliasing).

The truth is exact: the footprint's centroid is the ellipse centre, each boundary node the ellipse's
crossing with a half-line at 0, 45, ..., 315 deg in the board plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from dgform.core.camera import Camera


@dataclass(frozen=True)
class Slab:
    centre: tuple[float, float] = (0.02, -0.01)
    radii: tuple[float, float] = (0.2, 0.13)
    yaw: float = 0.4
    height: float = 0.03

    def radial(self, angles_rad: np.ndarray) -> np.ndarray:
        """Distance from the centre to the outline along board directions ``angles_rad``."""
        a = np.asarray(angles_rad) - self.yaw
        return 1.0 / np.sqrt((np.cos(a) / self.radii[0]) ** 2 + (np.sin(a) / self.radii[1]) ** 2)

    def nodes(self) -> np.ndarray:
        """[9,3] true nodes: centre + crossings (board x, y) and the slab's height."""
        ang = np.radians(np.arange(8) * 45.0)
        r = self.radial(ang)
        xy = np.vstack([self.centre, np.asarray(self.centre) + r[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])])
        return np.column_stack([xy, np.full(9, self.height)])


@dataclass(frozen=True)
class Look:
    dough: tuple[float, float, float] = (225.0, 190.0, 120.0)
    wall_shade: float = 0.85
    """Walls are this much darker than the top (light from above)."""
    board: tuple[float, float, float] = (165.0, 180.0, 200.0)
    table: tuple[float, float, float] = (95.0, 95.0, 100.0)
    grain: float = 0.0
    """Amplitude of a wood-grain stripe texture on the board (colour units)."""
    board_half: tuple[float, float] = (0.4, 0.3)
    table_z: float = -0.02
    noise: float = 2.0
    depth_noise_m: float = 0.0
    blur_px: float = 0.0
    """Gaussian optics blur of the colour image (sigma, pixels)."""


@dataclass
class Frame:
    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    dough: np.ndarray = field(repr=False)
    """bool [H,W]: pixel centre sees the dough."""


def _rays(camera: Camera, u: np.ndarray, v: np.ndarray):
    K, T = camera.K, camera.T_board_camera
    dc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    return T[:3, 3], dc @ T[:3, :3].T  # z-depth = ray parameter for camera-z-normalised rays


def _cast(o, d, slab: Slab, look: Look):
    """Per ray: surface kind (0 table, 1 board, 2 dough top, 3 dough wall), ray parameter, board xy."""
    c, s = np.cos(slab.yaw), np.sin(slab.yaw)
    a, b = slab.radii
    def local(x, y):
        dx, dy = x - slab.centre[0], y - slab.centre[1]
        return (c * dx + s * dy) / a, (-s * dx + c * dy) / b
    t_top = (slab.height - o[2]) / d[..., 2]
    xt, yt = local(o[0] + t_top * d[..., 0], o[1] + t_top * d[..., 1])
    top = (xt ** 2 + yt ** 2 <= 1.0) & (t_top > 0)
    # entry into the elliptic cylinder: |q0 + t q1|^2 = 1
    q0x, q0y = local(o[0], o[1])
    q1x, q1y = (c * d[..., 0] + s * d[..., 1]) / a, (-s * d[..., 0] + c * d[..., 1]) / b
    A, B, C = q1x ** 2 + q1y ** 2, 2 * (q0x * q1x + q0y * q1y), q0x ** 2 + q0y ** 2 - 1
    disc = B * B - 4 * A * C
    t_wall = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
    z_wall = o[2] + t_wall * d[..., 2]
    wall = ~top & (disc >= 0) & (z_wall >= 0) & (z_wall <= slab.height) & (t_wall > 0)
    t_board = -o[2] / d[..., 2]
    bx, by = o[0] + t_board * d[..., 0], o[1] + t_board * d[..., 1]
    on_board = (np.abs(bx) <= look.board_half[0]) & (np.abs(by) <= look.board_half[1])
    t_table = (look.table_z - o[2]) / d[..., 2]
    kind = np.where(top, 2, np.where(wall, 3, np.where(on_board, 1, 0)))
    t = np.select([top, wall, on_board], [t_top, t_wall, t_board], t_table)
    x, y = o[0] + t * d[..., 0], o[1] + t * d[..., 1]
    return kind, t, x, y


def render(slab: Slab, camera: Camera, look: Look = Look(), ss: int = 3, seed: int = 0,
           extra=None) -> Frame:
    """The slab seen by ``camera``. ``extra(o, d, kind, t, colour)`` may paint more objects (a pin,
    hands) per ray, returning the updated (t, colour) and a bool hit mask."""
    W, H = camera.width, camera.height
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    o, d = _rays(camera, u, v)
    kind, t, _, _ = _cast(o, d, slab, look)
    depth, dough = t.astype(np.float32), kind >= 2
    if extra is not None:
        t_pin, _, hit = extra(o, d, t, np.zeros(t.shape + (3,)))
        depth = np.where(hit, t_pin, depth).astype(np.float32)
    rgb = np.zeros((H, W, 3))
    grain_rng = np.random.default_rng(seed + 1)
    freq, phase = grain_rng.uniform(40, 70), grain_rng.uniform(0, 2 * np.pi)
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    for du in offs:
        for dv in offs:
            o, d = _rays(camera, u + du, v + dv)
            kind, t, x, y = _cast(o, d, slab, look)
            col = np.select([kind[..., None] == k for k in (2, 3, 1)],
                            [np.array(look.dough), look.wall_shade * np.array(look.dough), np.array(look.board)],
                            np.array(look.table))
            if look.grain:
                stripes = np.sin(freq * y + 3.0 * np.sin(7.0 * x) + phase) + 0.5 * np.sin(2.3 * freq * y + phase)
                col = col + (kind == 1)[..., None] * look.grain * stripes[..., None] * np.array([1.0, 0.8, 0.6])
            if extra is not None:
                _, col, _ = extra(o, d, t, col)
            rgb += col
    rgb /= ss * ss
    if look.blur_px > 0:
        rgb = cv2.GaussianBlur(rgb, (0, 0), look.blur_px)
    rng = np.random.default_rng(seed)
    rgb = np.clip(np.rint(rgb + rng.normal(0, look.noise, rgb.shape)), 0, 255).astype(np.uint8)
    if look.depth_noise_m:
        depth = depth + rng.normal(0, look.depth_noise_m, depth.shape).astype(np.float32)
    return Frame(rgb, depth, camera, dough)

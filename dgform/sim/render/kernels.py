"""Taichi kernels of the RGB-D renderer, on the solver's arch: the same image as the NumPy oracle.

Five launches per batch (a sixth when the cameras change), each parallel over particles or pixels of
all frames at once: splat (spheres into a z-buffer: by ``atomic_min`` over chunks of a frame's
particles, or without atomics one frame per thread where the frames fill the CPU's threads), dilate
and fill (the morphological closing of small holes), rim (the dough's depth carried one pixel out,
so edge normals stay finite), and compose (the dough shaded from central-difference normals over the
scenery, the pin capsule ray-cast inside its image window). The splat also records the box of pixels
each frame's spheres reached; the closing and the rim work only near it (elsewhere there is nothing
to close or carry). The scenery (the board plane's depth and the board's and table's colours)
depends on the cameras alone: it is made when they change and kept, since a camera stays put for an
episode. Compose writes up to two layers per frame from one pass: the dough alone and the dough with
the pin in front of it, since the pin only ever covers what is behind it. Pixel passes loop over row
pieces with a serial run along each row, which the CPU backend runs with far less loop overhead than
a loop over single pixels.

Arithmetic follows ``dgform.sim.render.reference`` step by step (f32 where it splats in f32, f64 where
it shades in f64, round half to even), so images agree with it to one grey level. ``fast_math`` (on
for the whole process) lets the compiler assume no inf or NaN, so "nothing here" is the finite
sentinel ``FAR`` inside the kernels and becomes NaN on the host.
"""

import threading
from functools import lru_cache

import numpy as np
import taichi as ti

from dgform.core.camera import Camera, capsule_windows
from dgform.sim.device import CPU_MIN_ITEMS, chunk_of, f32_2, f32_3, f64_2, f64_3, i32_2, i32_3, vec3_2, vec3d
from dgform.sim.render.config import RenderConfig

FAR = 1e30
"""Depth of "no surface" inside the kernels (returned to callers as NaN)."""
_HALF_FAR = 0.5 * FAR
u8_4 = ti.types.ndarray(dtype=ti.u8, ndim=4)


@ti.kernel
def _splat(x: vec3_2, offset: vec3d, scale: ti.f64, Tcb: f32_3, K: f32_2, radius: ti.f32, max_px: ti.f32,
           serial: ti.template(), spread: ti.i32, zbuf: f32_3, box: i32_2):
    """Nearest sphere surface per pixel; positions become board metres as ``units.to_board``.

    Work item t is a serial run over one chunk of frame b's particles (``serial``: one item owns a
    whole frame and writes its z-buffer without atomics). ``box`` [B, 4] gets the rows and columns
    (v_lo, v_hi, u_lo, u_hi) each frame's spheres may have reached: the passes after skip the rest."""
    H, W = zbuf.shape[1], zbuf.shape[2]
    for t in range(x.shape[0] * spread):
        b, lo, hi = chunk_of(t, spread, x.shape[1], serial)
        span = ti.Vector([H, -1, W, -1])
        for p in range(lo, hi):
            q = ti.cast((ti.cast(x[b, p], ti.f64) - offset) * scale, ti.f32)
            pc = ti.Vector([Tcb[b, r, 0] * q[0] + Tcb[b, r, 1] * q[1] + Tcb[b, r, 2] * q[2] + Tcb[b, r, 3]
                            for r in ti.static(range(3))])
            z = pc[2]
            if z > 1e-3:
                u = K[b, 0] * pc[0] / z + K[b, 2]
                v = K[b, 1] * pc[1] / z + K[b, 3]
                r_px = ti.min(radius * K[b, 0] / z, max_px)
                r2 = ti.max(r_px * r_px, 1e-12)
                u_lo = ti.max(ti.cast(ti.floor(u - r_px), ti.i32), 0)
                u_hi = ti.min(ti.cast(ti.ceil(u + r_px), ti.i32), W - 1)
                v_lo = ti.max(ti.cast(ti.floor(v - r_px), ti.i32), 0)
                v_hi = ti.min(ti.cast(ti.ceil(v + r_px), ti.i32), H - 1)
                if u_lo <= u_hi and v_lo <= v_hi:
                    span = ti.Vector([ti.min(span[0], v_lo), ti.max(span[1], v_hi),
                                      ti.min(span[2], u_lo), ti.max(span[3], u_hi)])
                for vi in range(v_lo, v_hi + 1):
                    for ui in range(u_lo, u_hi + 1):
                        du, dv = ti.cast(ui, ti.f32) - u, ti.cast(vi, ti.f32) - v
                        d2 = du * du + dv * dv
                        if d2 <= r2:
                            front = z - ti.sqrt(ti.math.clamp(1.0 - d2 / r2, 0.0, 1.0)) * radius
                            if ti.static(serial):
                                zbuf[b, vi, ui] = ti.min(zbuf[b, vi, ui], front)
                            elif front < zbuf[b, vi, ui]:  # a plain read spares most atomics
                                ti.atomic_min(zbuf[b, vi, ui], front)
        if span[1] >= 0:
            ti.atomic_min(box[b, 0], span[0])
            ti.atomic_max(box[b, 1], span[1])
            ti.atomic_min(box[b, 2], span[2])
            ti.atomic_max(box[b, 3], span[3])


@ti.func
def _near(box: ti.template(), b, v, margin):
    """The columns [lo, hi) of row v within ``margin`` of frame b's splat box (empty when the row is
    not): outside them a pass has nothing to close or carry, since no sphere reached there."""
    lo, hi = 0, 0
    if box[b, 0] - margin <= v <= box[b, 1] + margin:
        lo, hi = box[b, 2] - margin, box[b, 3] + margin + 1
    return lo, hi


@ti.func
def _row_span(t, H, W, segs):
    """Work item t of a pixel pass: frame, row and column range (rows are split into ``segs``
    pieces so that the CPU backend has at least ``CPU_MIN_ITEMS`` items to spread over its threads)."""
    r, s = t // segs, t % segs
    w = (W + segs - 1) // segs
    return r // H, r % H, s * w, ti.min(W, (s + 1) * w)


@ti.kernel
def _dilate(zbuf: f32_3, se: ti.template(), reach: ti.template(), box: i32_2, dil: i32_3, segs: ti.i32):
    """Pixels the closing's structuring element (of radius ``reach``) reaches from any splatted pixel,
    written within 2 ``reach`` of the splat box only: the fill reads no other."""
    H, W = zbuf.shape[1], zbuf.shape[2]
    for t in range(zbuf.shape[0] * H * segs):
        b, v, u0, u1 = _row_span(t, H, W, segs)
        lo, hi = _near(box, b, v, 2 * reach)
        for u in range(ti.max(u0, lo), ti.min(u1, hi)):
            hit = 0
            for dv, du in ti.static(se):
                vv, uu = v + dv, u + du
                if 0 <= vv < H and 0 <= uu < W and zbuf[b, vv, uu] < _HALF_FAR:
                    hit = 1
            dil[b, v, u] = hit


@ti.kernel
def _fill(zbuf: f32_3, se: ti.template(), reach: ti.template(), box: i32_2, dil: i32_3, plane: f32_3,
          zd: f32_3, base: f32_3, segs: ti.i32):
    """Close holes (erosion of the dilated mask; a new pixel takes its neighbours' nearest depth),
    keep dough above the board plane: ``zd`` is dough depth or FAR, ``base`` dough or plane depth."""
    H, W = zbuf.shape[1], zbuf.shape[2]
    for t in range(zbuf.shape[0] * H * segs):
        b, v, u0, u1 = _row_span(t, H, W, segs)
        lo, hi = _near(box, b, v, reach)
        for u in range(u0, u1):
            z = zbuf[b, v, u]
            if ti.static(len(se) > 0) and z >= _HALF_FAR and lo <= u < hi:
                closed = 1
                zmin = ti.cast(FAR, ti.f32)
                for dv, du in ti.static(se):
                    vv, uu = v + dv, u + du
                    if 0 <= vv < H and 0 <= uu < W:
                        if dil[b, vv, uu] == 0:
                            closed = 0
                        zmin = ti.min(zmin, zbuf[b, vv, uu])
                if closed != 0:
                    z = zmin
            board = plane[b, v, u]
            if z < _HALF_FAR and z <= board:
                zd[b, v, u] = z
                base[b, v, u] = z
            else:
                zd[b, v, u] = ti.cast(FAR, ti.f32)
                base[b, v, u] = board


@ti.kernel
def _rim(zd: f32_3, reach: ti.template(), box: i32_2, base: f32_3, dz: f32_3, segs: ti.i32):
    """Depth for the normals: dough depth, else the nearest dough depth in the 3x3 around, else base.
    Dough lies within the closing's ``reach`` of the splat box and its normals read one pixel
    around it, so only there is the depth written (compose reads no other)."""
    H, W = zd.shape[1], zd.shape[2]
    for t in range(zd.shape[0] * H * segs):
        b, v, u0, u1 = _row_span(t, H, W, segs)
        lo, hi = _near(box, b, v, reach + 1)
        for u in range(ti.max(u0, lo), ti.min(u1, hi)):
            z = zd[b, v, u]
            if z >= _HALF_FAR:
                for dv, du in ti.static(ti.ndrange((-1, 2), (-1, 2))):
                    vv, uu = v + dv, u + du
                    if 0 <= vv < H and 0 <= uu < W:
                        z = ti.min(z, zd[b, vv, uu])
                if z >= _HALF_FAR:
                    z = base[b, v, u]
            dz[b, v, u] = z


@ti.func
def _ray(rx: ti.template(), ry: ti.template(), b, u, v):
    """Camera-frame ray with unit z through pixel (u, v): depth along it is z-depth."""
    return ti.Vector([rx[b, u], ry[b, v], 1.0], ti.f64)


@ti.func
def _pose(T: ti.template(), b):
    """Frame b's camera-to-board pose [3, 4], read once per work item rather than at every pixel."""
    return ti.Matrix([[T[b, r, c] for c in ti.static(range(4))] for r in ti.static(range(3))], ti.f64)


@ti.func
def _plane_depth(ray, pose):
    dz = ray[0] * pose[2, 0] + ray[1] * pose[2, 1] + ray[2] * pose[2, 2]
    oz = pose[2, 3]
    t = ti.cast(FAR, ti.f64)
    if (dz < 0 and oz > 0) or (dz > 0 and oz < 0):
        t = -oz / dz
    return t


@ti.func
def _point(dz: ti.template(), rx: ti.template(), ry: ti.template(), b, u, v):
    return _ray(rx, ry, b, u, v) * ti.cast(dz[b, v, u], ti.f64)


@ti.func
def _gradient(dz: ti.template(), rx: ti.template(), ry: ti.template(), b, u, v):
    """np.gradient of the camera-frame surface points along columns and rows (one-sided at edges)."""
    H, W = dz.shape[1], dz.shape[2]
    gx = ti.Vector.zero(ti.f64, 3)
    gy = ti.Vector.zero(ti.f64, 3)
    if u == 0:
        gx = _point(dz, rx, ry, b, 1, v) - _point(dz, rx, ry, b, 0, v)
    elif u == W - 1:
        gx = _point(dz, rx, ry, b, u, v) - _point(dz, rx, ry, b, u - 1, v)
    else:
        gx = (_point(dz, rx, ry, b, u + 1, v) - _point(dz, rx, ry, b, u - 1, v)) / 2.0
    if v == 0:
        gy = _point(dz, rx, ry, b, u, 1) - _point(dz, rx, ry, b, u, 0)
    elif v == H - 1:
        gy = _point(dz, rx, ry, b, u, v) - _point(dz, rx, ry, b, u, v - 1)
    else:
        gy = (_point(dz, rx, ry, b, u, v + 1) - _point(dz, rx, ry, b, u, v - 1)) / 2.0
    return gx, gy


@ti.func
def _capsule(ray, a, c, r):
    """Ray-capsule hit from the camera origin: z-depth (FAR = miss) and unit normal, camera frame."""
    rd = ray / ray.norm()
    ba = c - a
    oa = -a
    baba, bard, baoa, rdoa, oaoa = ba.dot(ba), rd.dot(ba), oa.dot(ba), rd.dot(oa), oa.dot(oa)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    t = ti.cast(FAR, ti.f64)
    y = ti.cast(0.0, ti.f64)
    body = False
    if qa > 1e-12:
        t_body = (-qb - ti.sqrt(ti.max(h, 0.0))) / qa
        y = baoa + t_body * bard
        if h >= 0 and 0 < y < baba:
            body = True
            t = t_body
    if not body:
        oc = -c
        if qa > 1e-12 and y <= 0:
            oc = oa
        b2 = rd.dot(oc)
        h2 = b2 * b2 - (oc.dot(oc) - r * r)
        if h2 >= 0:
            t = -b2 - ti.sqrt(h2)
    if t <= 0:
        t = ti.cast(FAR, ti.f64)
    n = ti.Vector.zero(ti.f64, 3)
    z = ti.cast(FAR, ti.f64)
    if t < _HALF_FAR:
        p = rd * t
        s = ti.math.clamp((p - a).dot(ba) / baba, 0.0, 1.0)
        n = p - (a + s * ba)
        n = n / ti.max(n.norm(), 1e-12)
        z = t * rd[2]
    return z, n


@ti.func
def _rint(col):
    """NumPy's rint (half to even) of an f32 colour, clipped to grey levels."""
    x = ti.cast(col, ti.f64)
    r = ti.floor(x + 0.5)
    for i in ti.static(range(3)):
        if r[i] - x[i] == 0.5 and ti.cast(r[i], ti.i32) % 2 != 0:
            r[i] -= 1.0
    return ti.cast(ti.math.clamp(r, 0.0, 255.0), ti.u8)


@ti.func
def _write(rgb: ti.template(), depth: ti.template(), layer, b, v, u, px, z):
    for i in ti.static(range(3)):
        rgb[layer, b, v, u, i] = px[i]
    depth[layer, b, v, u] = z


@ti.kernel
def _compose(zd: f32_3, base: f32_3, dz: f32_3, rx: f64_2, ry: f64_2, T: f64_3, light: f64_2, pins: f64_3,
             pin_window: i32_2, pin_radius: ti.f64, plain: ti.i32, pinned: ti.i32,
             dough_rgb: vec3d, pin_rgb: vec3d, scenery: u8_4, ambient: ti.f64, height_gain: ti.f64,
             rgb: ti.types.ndarray(dtype=ti.u8, ndim=5), depth: ti.types.ndarray(dtype=ti.f32, ndim=4),
             segs: ti.i32):
    """Shaded dough over the ``scenery`` (board and table), then (layer ``plain``) the pin in front
    where it is nearer."""
    H, W = zd.shape[1], zd.shape[2]
    for t in range(zd.shape[0] * H * segs):
        b, v, u0, u1 = _row_span(t, H, W, segs)
        pose = _pose(T, b)
        lt = ti.Vector([light[b, 0], light[b, 1], light[b, 2]])
        for u in range(u0, u1):
            ray = _ray(rx, ry, b, u, v)
            px = ti.Vector([scenery[b, v, u, i] for i in ti.static(range(3))], ti.u8)
            if zd[b, v, u] < _HALF_FAR:
                gx, gy = _gradient(dz, rx, ry, b, u, v)
                n = gx.cross(gy)
                n = n / ti.max(n.norm(), 1e-12)
                if n.dot(ray) > 0:
                    n = -n
                p = ray * ti.cast(dz[b, v, u], ti.f64)
                height = p[0] * pose[2, 0] + p[1] * pose[2, 1] + p[2] * pose[2, 2] + pose[2, 3]
                lam = ti.math.clamp(n.dot(lt), 0.0, 1.0)
                shade = (ambient + (1 - ambient) * lam) * (1 + height_gain * ti.math.clamp(height, 0.0, 0.1))
                px = _rint(ti.cast(ti.math.clamp(dough_rgb * shade, 0.0, 255.0), ti.f32))
            z = base[b, v, u]
            if plain != 0:
                _write(rgb, depth, 0, b, v, u, px, z)
            if pinned != 0 and pin_window[b, 0] <= v < pin_window[b, 1] and pin_window[b, 2] <= u < pin_window[b, 3]:
                a = ti.Vector([pins[b, 0, 0], pins[b, 0, 1], pins[b, 0, 2]])
                c = ti.Vector([pins[b, 1, 0], pins[b, 1, 1], pins[b, 1, 2]])
                pz, pn = _capsule(ray, a, c, pin_radius)
                if pz < _HALF_FAR and pz < ti.cast(z, ti.f64):
                    shade = ambient + (1 - ambient) * ti.math.clamp(pn.dot(lt), 0.0, 1.0)
                    px = _rint(ti.cast(pin_rgb * shade, ti.f32))
                    z = ti.cast(pz, ti.f32)
            if pinned != 0:
                _write(rgb, depth, plain, b, v, u, px, z)


@ti.kernel
def _scenery(rx: f64_2, ry: f64_2, T: f64_3, board_rgb: vec3d, table_rgb: vec3d,
             board_half: ti.types.vector(2, ti.f64), plane: f32_3, colour: u8_4, segs: ti.i32):
    """What each camera sees without any dough: the board plane's depth (FAR where a ray misses it)
    and the board's or the table's colour (black where nothing is hit)."""
    H, W = plane.shape[1], plane.shape[2]
    for t in range(plane.shape[0] * H * segs):
        b, v, u0, u1 = _row_span(t, H, W, segs)
        pose = _pose(T, b)
        for u in range(u0, u1):
            ray = _ray(rx, ry, b, u, v)
            tp = _plane_depth(ray, pose)
            col = ti.Vector.zero(ti.f64, 3)
            if tp < _HALF_FAR:
                hit = ray * tp
                hx = hit[0] * pose[0, 0] + hit[1] * pose[0, 1] + hit[2] * pose[0, 2] + pose[0, 3]
                hy = hit[0] * pose[1, 0] + hit[1] * pose[1, 1] + hit[2] * pose[1, 2] + pose[1, 3]
                col = table_rgb
                if ti.abs(hx) <= board_half[0] and ti.abs(hy) <= board_half[1]:
                    col = board_rgb
            px = _rint(ti.cast(col, ti.f32))
            for i in ti.static(range(3)):
                colour[b, v, u, i] = px[i]
            plane[b, v, u] = ti.cast(tp, ti.f32)


@lru_cache(maxsize=8)
def _structuring_element(radius: int) -> tuple[tuple[int, int], ...]:
    """(dv, du) offsets of OpenCV's elliptic element of this radius, the closing's shape (none for
    radius 0); the kernels unroll over them, compiling once per radius."""
    import cv2

    if radius <= 0:
        return ()
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return tuple((int(dv), int(du)) for dv, du in np.argwhere(k > 0) - radius)


class _Scratch:
    """Device buffers of one batch and image size (kept: the same sizes repeat every step), and the
    scenery of the cameras last seen at that size (a camera stays put for an episode's renders)."""

    def __init__(self, B: int, H: int, W: int):
        self.zbuf, self.dil, self.zd, self.base, self.dz, self.plane = (
            ti.ndarray(dtype, (B, H, W)) for dtype in (ti.f32, ti.i32, ti.f32, ti.f32, ti.f32, ti.f32))
        self.colour = ti.ndarray(ti.u8, (B, H, W, 3))
        self.scenery_of: tuple | None = None

    def scenery(self, ca: dict[str, np.ndarray], cfg: RenderConfig, segs: int) -> None:
        """``plane`` and ``colour`` for these cameras and scene colours, made when they change (the
        key holds the exact camera arrays, so a changed camera is never served an old scenery)."""
        key = (ca["rx"].tobytes(), ca["ry"].tobytes(), ca["T"].tobytes(), cfg.board_rgb, cfg.table_rgb,
               cfg.board_size_m)
        if key != self.scenery_of:
            _scenery(ca["rx"], ca["ry"], ca["T"], _colour(cfg.board_rgb), _colour(cfg.table_rgb),
                     ti.Vector([cfg.board_size_m[0] / 2, cfg.board_size_m[1] / 2], ti.f64), self.plane,
                     self.colour, segs)
            self.scenery_of = key


_SCRATCH: dict[tuple[int, int, int], _Scratch] = {}
_LOCK = threading.Lock()


def _scratch(B: int, H: int, W: int) -> _Scratch:
    key = (B, H, W)
    if key not in _SCRATCH:
        if len(_SCRATCH) >= 4:
            _SCRATCH.pop(next(iter(_SCRATCH)))
        _SCRATCH[key] = _Scratch(B, H, W)
    return _SCRATCH[key]


def _colour(rgb: tuple[int, int, int]):
    return ti.Vector([float(c) for c in rgb], ti.f64)


def _serial_splat(B: int) -> bool:
    """Splat each frame on one thread, without atomics: on the CPU, when the frames keep every thread
    busy (measured: a quarter faster at B = 8 on two cores; a lone frame is faster spread out)."""
    from taichi.lang import impl

    return impl.current_cfg().arch == ti.cpu and B >= impl.current_cfg().cpu_max_num_threads


def camera_arrays(cams: list[Camera], cfg: RenderConfig) -> dict[str, np.ndarray]:
    """Per-frame camera parameters as the kernels take them (f32 for the splat, f64 for shading)."""
    Tcb = np.stack([c.T_camera_board for c in cams])
    Tbc = np.stack([c.T_board_camera for c in cams])
    Kmat = np.stack([c.K for c in cams])
    K = np.stack([Kmat[:, 0, 0], Kmat[:, 1, 1], Kmat[:, 0, 2], Kmat[:, 1, 2]], axis=1)
    light = Tcb[:, :3, :3] @ np.asarray(cfg.light_dir, dtype=float)
    light /= np.linalg.norm(light, axis=1, keepdims=True)
    # ray directions' x and y per column and row, as (u - cx) / fx and (v - cy) / fy
    rx = (np.arange(cams[0].width)[None] - Kmat[:, 0, 2:3]) / Kmat[:, 0, 0:1]
    ry = (np.arange(cams[0].height)[None] - Kmat[:, 1, 2:3]) / Kmat[:, 1, 1:2]
    return {"Tcb": Tcb, "rx": rx, "ry": ry, "Tcb32": np.ascontiguousarray(Tcb[:, :3].astype(np.float32)),
            "T": np.ascontiguousarray(Tbc[:, :3]), "Kmat": Kmat, "K32": K.astype(np.float32), "light": light}


def render_layers(x, offset: np.ndarray, scale: float, n_particles: int, cams: list[Camera],
                  pins: np.ndarray | None, pin_radius: float, cfg: RenderConfig,
                  plain: bool, pinned: bool) -> tuple[np.ndarray, np.ndarray]:
    """Render a batch: ``x`` is [B, N] positions (a Taichi ndarray or an f32 NumPy [B, N, 3]) mapped
    to board metres by ``(x - offset) * scale``; ``pins`` [B, 2, 3] are the pin ends (board frame).

    Returns rgb uint8 [L, B, H, W, 3] and depth float32 [L, B, H, W] (NaN = nothing hit), with layer 0
    the image without the pin if ``plain`` and the last layer the image with it if ``pinned``.
    """
    B, H, W = len(cams), cams[0].height, cams[0].width
    ca = camera_arrays(cams, cfg)
    se = _structuring_element(cfg.close_px)
    segs = max(1, -(-CPU_MIN_ITEMS // (B * H)))
    pin_cam = np.zeros((B, 2, 3))
    windows = np.zeros((B, 4), np.int32)
    if pinned:
        ends = np.broadcast_to(np.asarray(pins, dtype=np.float64), (B, 2, 3))
        pin_cam = np.einsum("bij,bkj->bki", ca["Tcb"][:, :3, :3], ends) + ca["Tcb"][:, None, :3, 3]
        windows = capsule_windows(ca["Kmat"], pin_cam, pin_radius, H, W)
    rgb = np.empty((int(plain) + int(pinned), B, H, W, 3), np.uint8)
    depth = np.empty(rgb.shape[:-1], np.float32)
    with _LOCK:  # the scratch buffers are shared: one render at a time
        sc = _scratch(B, H, W)
        sc.scenery(ca, cfg, segs)
        sc.zbuf.fill(FAR)
        box = np.tile(np.array([H, -1, W, -1], np.int32), (B, 1))
        serial = _serial_splat(B)
        _splat(x, ti.Vector(np.asarray(offset, dtype=np.float64).tolist(), ti.f64), float(scale), ca["Tcb32"],
               ca["K32"], float(cfg.splat_radius(n_particles)), float(cfg.max_splat_px), serial,
               max(1, -(-CPU_MIN_ITEMS // B)), sc.zbuf, box)
        reach = max(cfg.close_px, 0)  # the closing's element spans its radius
        if se:
            _dilate(sc.zbuf, se, reach, box, sc.dil, segs)
        _fill(sc.zbuf, se, reach, box, sc.dil, sc.plane, sc.zd, sc.base, segs)
        _rim(sc.zd, reach, box, sc.base, sc.dz, segs)
        _compose(sc.zd, sc.base, sc.dz, ca["rx"], ca["ry"], ca["T"], ca["light"], np.ascontiguousarray(pin_cam),
                 windows, float(pin_radius), int(plain), int(pinned), _colour(cfg.dough_rgb), _colour(cfg.pin_rgb),
                 sc.colour, float(cfg.ambient), float(cfg.height_gain), rgb, depth, segs)
    depth[depth >= _HALF_FAR] = np.nan
    return rgb, depth

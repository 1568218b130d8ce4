"""Graph extraction (height mode) as Taichi kernels on the simulator's arch, over a batch of frames.

The same steps as the OpenCV/NumPy reference (``abstraction.extract_object_graphs`` with
``segment_by_height``, ``colour_edge``, ``board_outline``, ``refine``), in the same arithmetic where
it decides anything: board heights in float32 along each pixel's ray, the dough's top from the
height histogram of the largest region above the board, the pin's support height (lower quartile of
the ring around its known footprint), opening/closing/bridging with OpenCV's structuring elements,
the largest 8-connected region with its holes filled, the colour edge from per-channel median
colours, the occlusion check, OpenCV's outer border following (``findContours``' Suzuki-Abe walk),
the footprint polygon on the board plane, its centroid, the outermost crossings of the four lines,
two rounds of colour refinement with OpenCV's bilinear sampling, and the node heights
and depths from window medians. One kernel launch per batch; each frame is one serial task (the
kernel's outer loop runs over the frames, so a batch spreads over the CPU's cores), and its work
after the heights stays inside a box around the dough, with masks as row runs where that is cheaper.

Why kernels: the task's frames are rendered on the simulator's arch, and the reference spends most
of a batch in per-frame Python and small-array calls. Frames the kernels do not cover go to the
reference, frame by frame: other modes, frames without a camera, and frames large enough for the
reference's coarse pass (``cfg.coarse_pixels``: imported 720p captures).

One known difference: where the reference keeps the largest of several separate regions by the
area and perimeter of their outlines, the kernels keep the one with the most pixels (the two differ
only between regions of nearly the same size, never on the tests' frames).

(No ``from __future__ import annotations`` here: Taichi reads the kernels' annotations as objects.)
"""

import threading
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dgform.core.camera import Camera
from dgform.core.geometry import invert_transform
from dgform.graph import abstraction as ref
from dgform.graph.abstraction import N_FEATURES, N_OBJECT_NODES, ObjectGraph
from dgform.graph.config import GraphConfig
from dgform.graph.contour import NODE_ANGLES_DEG, colour_offsets
from dgform.graph.segment import disc

__all__ = ["extract_object_graphs_kernel", "extract_for_task", "covered", "USE_IN_TASK"]

USE_IN_TASK = False
"""Whether ``World._extract`` (the task's observations) uses the kernels where Taichi runs on the
CPU: there they give the reference's graphs on tests/test_graph_kernels.py's frames. Off by default:
on this 2-core CPU they are only 1.4-1.9x the reference (60 vs 89-113 ms per batch of 64, loaded),
and their first compile on a fresh machine took minutes (9 s from Taichi's cache after that), which
every new process (Ray workers, the app's training child) would pay. On a GPU arch the task keeps
the reference: no test has checked the kernels there."""

# frame status codes written by the kernels
_OK, _NO_ABOVE, _NO_DOUGH, _BORDER, _OCCLUDED, _NO_AREA, _OUTSIDE, _NO_CROSSING, _FALLBACK = range(9)
_N_CAM = 32
_N_STATE = 16
_N_OUT = 64
_DISC_R = (1, 3, 6)


def covered(rgb_shape: tuple[int, ...], camera: Camera | None, cfg: GraphConfig) -> bool:
    """Whether the kernels take a frame of this shape (else the reference does): height mode with a
    camera, and a frame small enough that the reference segments it without its coarse pass."""
    H, W = rgb_shape[:2]
    return camera is not None and cfg.mode in ("height", "best") and H * W <= cfg.coarse_pixels


_kernels = None


def _batcher(n: int) -> list[tuple[int, int]]:
    """Batcher's odd-even merge sort network of n (a power of 2) inputs: its compare-exchange pairs."""
    pairs, p = [], 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return pairs


_SORT32 = _batcher(32)


def _build():
    """The kernels, compiled on first use (Taichi must be initialised by then: ``init_taichi``)."""
    import taichi as ti

    # the sorting network is unrolled on purpose (Taichi warns about any static loop over 32 steps)
    warnings.filterwarnings("ignore", message="You are unrolling more than", category=SyntaxWarning)

    f64, f32, i32, u8 = ti.f64, ti.f32, ti.i32, ti.u8
    nd = ti.types.ndarray()
    tt = ti.template()
    vec3d = ti.types.vector(3, ti.f64)

    @ti.func
    def rint(x: f64) -> i32:
        """np.rint: round half to even."""
        r = ti.floor(x + f64(0.5))
        if r - x == f64(0.5) and ti.cast(r, ti.i64) % 2 != 0:
            r -= f64(1.0)
        return ti.cast(r, i32)

    @ti.func
    def inb(i: i32, j: i32, H: i32, W: i32) -> bool:
        return 0 <= i and i < H and 0 <= j and j < W

    @ti.func
    def clear(m: tt, b: i32, i0: i32, i1: i32, j0: i32, j1: i32):
        for i in range(i0, i1):
            for j in range(j0, j1):
                m[b, i, j] = u8(0)

    @ti.func
    def morph(src: tt, dst: tt, pre: tt, half: tt, runs: tt, rows: tt, r_idx: i32, r: i32, erode: i32, b: i32,
              i0: i32, i1: i32, j0: i32, j1: i32, H: i32, W: i32):
        """dst = dilate (erode) of src by OpenCV's disc of radius r (row half-widths ``half[r_idx]``)
        within the box; pixels outside the image are ignored (OpenCV's default border). On row runs:
        a dilation is the union of the rows' runs widened by the disc's rows, summed along each
        output row as +1/-1 at their ends; an erosion is the complement of the complement's dilation."""
        ra, rb = ti.max(i0 - r, 0), ti.min(i1 + r, H)
        ca, cb = ti.max(j0 - r, 0), ti.min(j1 + r, W)
        nr = 0
        for i in range(ra, rb):
            rows[b, i - ra] = nr
            j = ca
            while j < cb:
                if (src[b, i, j] != 0) != (erode != 0):
                    e = j + 1
                    while e < cb and (src[b, i, e] != 0) != (erode != 0):
                        e += 1
                    runs[b, 5 * nr + 1] = j
                    runs[b, 5 * nr + 2] = e
                    nr += 1
                    j = e + 1
                else:
                    j += 1
        rows[b, rb - ra] = nr
        for i in range(i0, i1):
            for j in range(j1 - j0):
                pre[b, i, j] = 0
            for k in range(2 * r + 1):
                ii = i + k - r
                if 0 <= ii and ii < H:
                    w = half[r_idx, k]
                    for q in range(rows[b, ii - ra], rows[b, ii - ra + 1]):
                        s, e = ti.max(runs[b, 5 * q + 1] - w, j0), ti.min(runs[b, 5 * q + 2] + w, j1)
                        if s < e:
                            pre[b, i, s - j0] += 1
                            if e < j1:
                                pre[b, i, e - j0] -= 1
            acc = 0
            for j in range(j0, j1):
                acc += pre[b, i, j - j0]
                dst[b, i, j] = u8((acc > 0) != (erode != 0))

    @ti.func
    def find(runs: tt, b: i32, x: i32) -> i32:
        """Union-find root of run x (slot 3 is its parent), halving the path on the way."""
        while runs[b, 5 * x + 3] != x:
            p = runs[b, 5 * runs[b, 5 * x + 3] + 3]
            runs[b, 5 * x + 3] = p
            x = p
        return x

    @ti.func
    def union_rows(runs: tt, b: i32, p: i32, pe: i32, q: i32, qe: i32, diag: i32):
        """Join the runs of two adjacent rows ([p, pe) above [q, qe)) that touch: sharing a column,
        or (``diag``, 8-connectivity) a corner."""
        while p < pe and q < qe:
            sp, ep, sq, eq = runs[b, 5 * p + 1], runs[b, 5 * p + 2], runs[b, 5 * q + 1], runs[b, 5 * q + 2]
            if sp < eq + diag and sq < ep + diag:
                rp, rq = find(runs, b, p), find(runs, b, q)
                if rp != rq:
                    if rp < rq:
                        runs[b, 5 * rq + 3] = rp
                    else:
                        runs[b, 5 * rp + 3] = rq
            if ep < eq:
                p += 1
            else:
                q += 1

    @ti.func
    def largest_filled(m: tt, out: tt, runs: tt, rows: tt, b: i32, i0: i32, i1: i32, j0: i32, j1: i32,
                       H: i32, W: i32) -> i32:
        """segment.largest_filled in the box, on row runs: out = the 8-connected region of m with the
        most pixels, its holes (background not 4-connected to the outside) filled; returns its pixel
        count (0: none). A run is 5 ints: row, start, end (exclusive), parent, pixel count."""
        nr = 0
        for i in range(i0, i1):
            rows[b, i - i0] = nr
            j = j0
            while j < j1:
                if m[b, i, j] != 0:
                    e = j + 1
                    while e < j1 and m[b, i, e] != 0:
                        e += 1
                    runs[b, 5 * nr], runs[b, 5 * nr + 1], runs[b, 5 * nr + 2] = i, j, e
                    runs[b, 5 * nr + 3], runs[b, 5 * nr + 4] = nr, 0
                    nr += 1
                    j = e + 1
                else:
                    j += 1
        rows[b, i1 - i0] = nr
        for i in range(i0 + 1, i1):
            union_rows(runs, b, rows[b, i - 1 - i0], rows[b, i - i0], rows[b, i - i0], rows[b, i + 1 - i0], 1)
        best, best_n = -1, 0
        for k in range(nr):
            r = find(runs, b, k)
            runs[b, 5 * r + 4] += runs[b, 5 * k + 2] - runs[b, 5 * k + 1]
        for k in range(nr):
            if runs[b, 5 * k + 3] == k and runs[b, 5 * k + 4] > best_n:
                best, best_n = k, runs[b, 5 * k + 4]
        for i in range(i0, i1):
            for j in range(j0, j1):
                out[b, i, j] = u8(0)
        count = 0
        if best >= 0:
            ci0, ci1, cj0, cj1 = i1, i0, j1, j0
            for k in range(nr):  # slot 4 = -1: the region's runs
                if find(runs, b, k) == best:
                    runs[b, 5 * k + 4] = -1
            for k in range(nr):
                if runs[b, 5 * k + 4] == -1:
                    ci0, ci1 = ti.min(ci0, runs[b, 5 * k]), ti.max(ci1, runs[b, 5 * k] + 1)
                    cj0, cj1 = ti.min(cj0, runs[b, 5 * k + 1]), ti.max(cj1, runs[b, 5 * k + 2])
            # the background runs of the region's box, against the region alone (slot 4: touches the box edge)
            nb = nr
            rb = rows.shape[1] // 2
            for i in range(ci0, ci1):
                rows[b, rb + i - ci0] = nb
                s = cj0
                for k in range(rows[b, i - i0], rows[b, i + 1 - i0]):
                    if runs[b, 5 * k + 4] == -1:
                        if runs[b, 5 * k + 1] > s:
                            runs[b, 5 * nb], runs[b, 5 * nb + 1], runs[b, 5 * nb + 2] = i, s, runs[b, 5 * k + 1]
                            runs[b, 5 * nb + 3] = nb
                            runs[b, 5 * nb + 4] = 1 if (i == ci0 or i == ci1 - 1 or s == cj0) else 0
                            nb += 1
                        s = runs[b, 5 * k + 2]
                if s < cj1:
                    runs[b, 5 * nb], runs[b, 5 * nb + 1], runs[b, 5 * nb + 2] = i, s, cj1
                    runs[b, 5 * nb + 3], runs[b, 5 * nb + 4] = nb, 1
                    nb += 1
            rows[b, rb + ci1 - ci0] = nb
            for i in range(ci0 + 1, ci1):
                union_rows(runs, b, rows[b, rb + i - 1 - ci0], rows[b, rb + i - ci0], rows[b, rb + i - ci0],
                           rows[b, rb + i + 1 - ci0], 0)
            for k in range(nr, nb):
                if runs[b, 5 * k + 4] != 0:
                    runs[b, 5 * find(runs, b, k) + 4] = 1
            for k in range(nr):
                if runs[b, 5 * k + 4] == -1:
                    for j in range(runs[b, 5 * k + 1], runs[b, 5 * k + 2]):
                        out[b, runs[b, 5 * k], j] = u8(1)
                    count += runs[b, 5 * k + 2] - runs[b, 5 * k + 1]
            for k in range(nr, nb):
                if runs[b, 5 * find(runs, b, k) + 4] == 0:  # a hole
                    for j in range(runs[b, 5 * k + 1], runs[b, 5 * k + 2]):
                        out[b, runs[b, 5 * k], j] = u8(1)
                    count += runs[b, 5 * k + 2] - runs[b, 5 * k + 1]
        return count

    @ti.func
    def select(buf: tt, b: i32, o: i32, n: i32, k: i32) -> f32:
        """The k-th smallest of buf[b, o:o+n] (partly reorders it: after it, the rest are >= it)."""
        lo, hi = o, o + n - 1
        kk = o + k
        while lo < hi:
            pivot = buf[b, (lo + hi) // 2]
            a, c = lo, hi
            while a <= c:
                while buf[b, a] < pivot:
                    a += 1
                while buf[b, c] > pivot:
                    c -= 1
                if a <= c:
                    t = buf[b, a]
                    buf[b, a] = buf[b, c]
                    buf[b, c] = t
                    a += 1
                    c -= 1
            if kk <= c:
                hi = c
            elif kk >= a:
                lo = a
            else:
                lo = hi = kk
        return buf[b, kk]

    @ti.func
    def median_pair(buf: tt, b: i32, o: i32, n: i32) -> ti.math.vec2:
        """(the ((n-1)//2)-th, the (n//2)-th smallest) of buf[b, o:o+n]."""
        k1 = (n - 1) // 2
        v1 = select(buf, b, o, n, k1)
        v2 = v1
        if n // 2 != k1:
            v2 = buf[b, o + k1 + 1]
            for q in range(o + k1 + 2, o + n):
                v2 = ti.min(v2, buf[b, q])
        return ti.math.vec2(v1, v2)

    @ti.func
    def net_median(v: ti.template(), n: i32) -> f32:
        """The median (mean of the middle two) of the n finite values among v's 32 (the rest +inf),
        by Batcher's sorting network: no data-dependent branches."""
        for pr in ti.static(_SORT32):
            lo_, hi_ = ti.min(v[pr[0]], v[pr[1]]), ti.max(v[pr[0]], v[pr[1]])
            v[pr[0]], v[pr[1]] = lo_, hi_
        k1, k2 = (n - 1) // 2, n // 2
        a, c = f32(0.0), f32(0.0)
        for q in ti.static(range(32)):
            if q == k1:
                a = v[q]
            if q == k2:
                c = v[q]
        return f32(0.5) * (a + c)

    @ti.func
    def probe_medians(z: tt, depth: tt, valid: tt, b: i32, r: f64, c: f64, H: i32, W: i32) -> ti.math.vec2:
        """``window_median`` of the heights and of the valid depths in the 5 x 5 window at rint(row,
        col), read in one pass (board_outline's probes): (height, depth), NaN where none."""
        out = ti.math.vec2(ti.math.nan, ti.math.nan)
        if not (ti.math.isnan(r) or ti.math.isinf(r) or ti.math.isnan(c) or ti.math.isinf(c)):
            ci, cj = rint(r), rint(c)
            vz = ti.Vector([ti.math.inf] * 32, dt=f32)
            vd = ti.Vector([ti.math.inf] * 32, dt=f32)
            nz, nd_ = 0, 0
            for q in ti.static(range(25)):
                ii, jj = ci + q // 5 - 2, cj + q % 5 - 2
                if inb(ii, jj, H, W):
                    if valid[b, ii, jj] != 0:
                        vz[q] = z[b, ii, jj]
                        nz += 1
                        d = depth[b, ii, jj]
                        if not (ti.math.isnan(d) or ti.math.isinf(d)) and d > 0:
                            vd[q] = d
                            nd_ += 1
            if nz > 0:
                out[0] = net_median(vz, nz)
            if nd_ > 0:
                out[1] = net_median(vd, nd_)
        return out

    @ti.func
    def window_median(vals: tt, valid: tt, depth: tt, need_depth: i32, buf: tt, b: i32, r: f64, c: f64,
                      half: i32, H: i32, W: i32) -> f32:
        """rectify.window_median: median of vals over valid pixels (and valid depth where asked)
        in the (2 half + 1)^2 window at rint(row, col); NaN where none."""
        out = ti.cast(ti.math.nan, f32)
        if not (ti.math.isnan(r) or ti.math.isinf(r) or ti.math.isnan(c) or ti.math.isinf(c)):
            ci, cj = rint(r), rint(c)
            n = 0
            for di in range(-half, half + 1):
                for dj in range(-half, half + 1):
                    ii, jj = ci + di, cj + dj
                    if inb(ii, jj, H, W):
                        if valid[b, ii, jj] != 0:
                            ok = True
                            if need_depth:
                                d = depth[b, ii, jj]
                                ok = not (ti.math.isnan(d) or ti.math.isinf(d)) and d > 0
                            if ok:
                                buf[b, n] = vals[b, ii, jj]
                                n += 1
            if n > 0:
                m = median_pair(buf, b, 0, n)
                out = f32(0.5) * (m[0] + m[1])
        return out

    @ti.func
    def project(cam: tt, b: i32, p: vec3d) -> vec3d:
        """Camera.project: (u, v, z-depth) of a board point (T_camera_board at cam[b, 16:28])."""
        q = ti.Vector([f64(0.0), f64(0.0), f64(0.0)])
        for r in ti.static(range(3)):
            q[r] = p[0] * cam[b, 16 + 3 * r] + p[1] * cam[b, 17 + 3 * r] + p[2] * cam[b, 18 + 3 * r] \
                + cam[b, 25 + r]
        fx, fy, cx, cy = cam[b, 0], cam[b, 1], cam[b, 2], cam[b, 3]
        return ti.Vector([(q[0] * fx + q[2] * cx) / q[2], (q[1] * fy + q[2] * cy) / q[2], q[2]])

    @ti.func
    def deproject(cam: tt, b: i32, u: f64, v: f64, d: f64) -> vec3d:
        x = (u - cam[b, 2]) / cam[b, 0] * d
        y = (v - cam[b, 3]) / cam[b, 1] * d
        out = ti.Vector([f64(0.0), f64(0.0), f64(0.0)])
        for r in ti.static(range(3)):
            out[r] = x * cam[b, 4 + 3 * r] + y * cam[b, 5 + 3 * r] + d * cam[b, 6 + 3 * r] + cam[b, 13 + r]
        return out

    @ti.func
    def sample(rgb: tt, b: i32, x: f64, y: f64, H: i32, W: i32) -> ti.math.vec3:
        """cv2.remap INTER_LINEAR of a uint8 RGB image at float32 (x, y) as OpenCV 5 computes it:
        float32 weights from the unquantised coordinates, each row's lerp then the columns', rounded
        half to even; zero outside (BORDER_CONSTANT)."""
        xf, yf = ti.cast(x, f32), ti.cast(y, f32)
        x0, y0 = ti.floor(xf), ti.floor(yf)
        ax, ay = xf - x0, yf - y0
        j0, i0 = ti.cast(x0, i32), ti.cast(y0, i32)
        out = ti.math.vec3(0.0, 0.0, 0.0)
        for ch in ti.static(range(3)):
            p = ti.Vector([f32(0.0), f32(0.0), f32(0.0), f32(0.0)])
            for k in ti.static(range(4)):
                ii, jj = i0 + k // 2, j0 + k % 2
                if inb(ii, jj, H, W):
                    p[k] = ti.cast(rgb[b, ii, jj, ch], f32)
            top = p[0] + ax * (p[1] - p[0])
            bottom = p[2] + ax * (p[3] - p[2])
            v = top + ay * (bottom - top)
            out[ch] = ti.cast(ti.min(ti.max(rint(ti.cast(v, f64)), 0), 255), f32)
        return out

    @ti.func
    def seg_frame(b: i32, depth: tt, occ: tt, has_occ: tt, cam: tt, prm: tt, half: tt, z: tt, far: tt, m1: tt, m2: tt, m3: tt, cand: tt, excl: tt, pre: tt, runs: tt, rows: tt, stack: tt, buf: tt, st: tt, fst: tt, region: tt, vis: tt, uv: tt, H: i32, W: i32):
        """Heights, the dough's top, the pin's support height, the candidate and raised masks,
        opening, closing, bridging, the largest filled region (m1) and its dough area."""
        hmin, hmax, above_top, reach = f32(prm[0]), f32(prm[1]), prm[2], prm[3]
        min_area = ti.cast(prm[4], i32)
        T23 = ti.cast(cam[b, 15], f32)
        # what the previous batch left in the arrays the host reads: its work box
        clear(region, b, st[b, 8], st[b, 9], st[b, 10], st[b, 11])
        clear(vis, b, st[b, 8], st[b, 9], st[b, 10], st[b, 11])
        clear(m1, b, st[b, 8], st[b, 9], st[b, 10], st[b, 11])
        for q in ti.static(range(4)):
            st[b, 8 + q] = 0
        for j in range(W):
            uv[b, j] = (ti.cast(j, f64) - cam[b, 2]) / cam[b, 0]
        for i in range(H):
            uv[b, W + i] = (ti.cast(i, f64) - cam[b, 3]) / cam[b, 1]
        # heights.heights; the box of what stands above the board plane, and the depth range
        hi0, hi1, hj0, hj1 = H, 0, W, 0
        dmax, dmin = -ti.math.inf, ti.math.inf
        for i in range(H):
            v = uv[b, W + i]
            for j in range(W):
                zr = ti.cast(cam[b, 10] * uv[b, j] + (cam[b, 11] * v + cam[b, 12]), f32)
                d = depth[b, i, j]
                zz = zr * d + T23
                if not (d > 0) or ti.math.isinf(d):
                    zz = ti.cast(ti.math.nan, f32)
                z[b, i, j] = zz
                if zz > hmin:
                    hi0, hi1, hj0, hj1 = ti.min(hi0, i), ti.max(hi1, i + 1), ti.min(hj0, j), ti.max(hj1, j + 1)
                if d > dmax:
                    dmax = d
                if d < dmin:
                    dmin = d
        # board_xy_far: only where a pixel's board point can lie beyond the board's reach
        rd = ti.cast(ti.max(dmax, -dmin), f64)
        lim = reach * (f64(1.0) - f64(1e-6))
        need_far = 0
        if not (cam[b, 28] * rd + ti.abs(cam[b, 13]) < lim and cam[b, 29] * rd + ti.abs(cam[b, 14]) < lim):
            need_far = 1
        st[b, 6] = need_far
        hr0, hr1, hs0, hs1 = hi0, hi1, hj0, hj1  # the raw box (what stands above the board lies in it)
        # every later read of the candidates, the raised and far masks lies within 7 px of it
        hi0, hi1, hj0, hj1 = ti.max(hi0 - 7, 0), ti.min(hi1 + 7, H), ti.max(hj0 - 7, 0), ti.min(hj1 + 7, W)
        if need_far != 0:
            for i in range(hi0, hi1):
                v = uv[b, W + i]
                for j in range(hj0, hj1):
                    u = uv[b, j]
                    dd = ti.cast(depth[b, i, j], f64)
                    x = (cam[b, 4] * u + cam[b, 5] * v + cam[b, 6]) * dd + cam[b, 13]
                    y = (cam[b, 7] * u + cam[b, 8] * v + cam[b, 9]) * dd + cam[b, 14]
                    far[b, i, j] = u8(ti.abs(x) > reach or ti.abs(y) > reach)
        ai0, ai1, aj0, aj1, n_above = H, 0, W, 0, 0
        for i in range(hr0, hr1):
            for j in range(hs0, hs1):
                zz = z[b, i, j]
                ab = zz > hmin and zz < hmax and not (need_far != 0 and far[b, i, j] != 0)
                m2[b, i, j] = u8(ab)
                if ab:
                    n_above += 1
                    ai0, ai1, aj0, aj1 = ti.min(ai0, i), ti.max(ai1, i + 1), ti.min(aj0, j), ti.max(aj1, j + 1)
        oi0, oi1, oj0, oj1 = H, 0, W, 0
        if has_occ[b] != 0:
            for i in range(H):
                for j in range(W):
                    if occ[b, i, j] != 0:
                        oi0, oi1, oj0, oj1 = ti.min(oi0, i), ti.max(oi1, i + 1), ti.min(oj0, j), ti.max(oj1, j + 1)
        st[b, 0] = _NO_ABOVE
        if n_above >= min_area:
            # segment_by_height.dough_top: the most common height bin of the largest region above
            largest_filled(m2, m1, runs, rows, b, ai0, ai1, aj0, aj1, H, W)
            nb = ti.cast(prm[5], i32)
            for q in range(nb):
                stack[b, q] = 0
            for i in range(ai0, ai1):
                for j in range(aj0, aj1):
                    if m1[b, i, j] != 0 and m2[b, i, j] != 0:
                        k = ti.cast(z[b, i, j] / f32(prm[6]), i32)
                        if k < nb:
                            stack[b, k] += 1
            arg, best = 0, -1
            for q in range(nb):
                if stack[b, q] > best:
                    arg, best = q, stack[b, q]
            top = (ti.cast(arg, f64) + f64(0.5)) * prm[6]
            fst[b, 0] = top
            thr = ti.cast(top + above_top, f32)
            if has_occ[b] != 0:
                # support_height: the lower quartile of the dough heights around the pin's footprint
                base = top
                if oi1 > oi0:
                    morph(occ, m3, pre, half, runs, rows, 1, 3, 0, b, ti.max(oi0 - 3, 0), ti.min(oi1 + 3, H),
                          ti.max(oj0 - 3, 0), ti.min(oj1 + 3, W), H, W)
                    n = 0
                    for i in range(ti.max(oi0 - 3, 0), ti.min(oi1 + 3, H)):
                        for j in range(ti.max(oj0 - 3, 0), ti.min(oj1 + 3, W)):
                            if m3[b, i, j] != 0 and occ[b, i, j] == 0:
                                h = z[b, i, j]
                                if h > hmin and h < hmax:
                                    buf[b, n] = h
                                    n += 1
                    if n >= min_area:
                        pos = f64(0.25) * ti.cast(n - 1, f64)
                        k = ti.cast(ti.floor(pos), i32)
                        g = pos - ti.cast(k, f64)
                        lo = select(buf, b, 0, n, k)
                        hi = lo
                        if k + 1 < n:
                            hi = buf[b, k + 1]
                            for q in range(k + 2, n):
                                hi = ti.min(hi, buf[b, q])
                        dv = ti.cast(hi - lo, f64)
                        base = ti.cast(lo, f64) + dv * g
                        if g >= f64(0.5):
                            base = ti.cast(hi, f64) - dv * (f64(1.0) - g)
                        base = ti.cast(ti.cast(base, f32), f64)
                fst[b, 1] = base
                thr = ti.cast(base + above_top, f32)
            # _masks: candidates (cand) and raised (excl)
            ci0, ci1, cj0, cj1, n_ex, n_nan = H, 0, W, 0, 0, 0
            for i in range(hi0, hi1):
                for j in range(hj0, hj1):
                    zz = z[b, i, j]
                    ra = zz > thr
                    if has_occ[b] != 0:
                        ra = ra and occ[b, i, j] != 0
                    fa = need_far != 0 and far[b, i, j] != 0
                    dgh = zz > hmin and not ra and not fa
                    ra = ra and not fa
                    cand[b, i, j] = u8(dgh)
                    excl[b, i, j] = u8(ra)
                    if ra:
                        n_ex += 1
                    if ti.math.isnan(zz):
                        n_nan += 1
                    if dgh or ra:
                        ci0, ci1, cj0, cj1 = ti.min(ci0, i), ti.max(ci1, i + 1), ti.min(cj0, j), ti.max(cj1, j + 1)
            st[b, 0] = _NO_DOUGH
            st[b, 2] = 0
            st[b, 7] = n_ex
            for q in ti.static(range(4)):
                st[b, 8 + q] = 0
            if ci1 > ci0:
                # the work box: everything from here on lies within 12 px of the candidates
                wi0, wi1, wj0, wj1 = ti.max(ci0 - 12, 0), ti.min(ci1 + 12, H), ti.max(cj0 - 12, 0), ti.min(cj1 + 12, W)
                st[b, 8], st[b, 9], st[b, 10], st[b, 11] = wi0, wi1, wj0, wj1
                clear(m1, b, wi0, wi1, wj0, wj1)
                g = 0
                if n_nan > 0:  # unknown depth next to dough is dough (the candidates grow by a pixel at most)
                    g = 1
                    ui0, ui1, uj0, uj1 = ti.max(ci0 - 1, 0), ti.min(ci1 + 1, H), ti.max(cj0 - 1, 0), ti.min(cj1 + 1, W)
                    morph(cand, m1, pre, half, runs, rows, 0, 1, 0, b, ui0, ui1, uj0, uj1, H, W)
                    for i in range(ui0, ui1):
                        for j in range(uj0, uj1):
                            if ti.math.isnan(z[b, i, j]) and m1[b, i, j] != 0:
                                cand[b, i, j] = u8(1)
                # dough_region: opening and closing by disc(1), in a box 3 px around dough | excluded (or
                # more: the same result)
                bi0, bi1 = ti.max(ci0 - 3 - g, 0), ti.min(ci1 + 3 + g, H)
                bj0, bj1 = ti.max(cj0 - 3 - g, 0), ti.min(cj1 + 3 + g, W)
                clear(m2, b, wi0, wi1, wj0, wj1)
                clear(m3, b, wi0, wi1, wj0, wj1)
                morph(cand, m2, pre, half, runs, rows, 0, 1, 1, b, bi0, bi1, bj0, bj1, H, W)
                morph(m2, m3, pre, half, runs, rows, 0, 1, 0, b, bi0, bi1, bj0, bj1, H, W)
                morph(m3, m2, pre, half, runs, rows, 0, 1, 0, b, bi0, bi1, bj0, bj1, H, W)
                morph(m2, m3, pre, half, runs, rows, 0, 1, 1, b, bi0, bi1, bj0, bj1, H, W)
                # bridged: excluded runs with dough at both ends (rows, columns) and near the dough
                if n_ex > 0:
                    di0, di1, dj0, dj1 = H, 0, W, 0
                    for i in range(bi0, bi1):
                        for j in range(bj0, bj1):
                            if m3[b, i, j] != 0:
                                di0, di1, dj0, dj1 = ti.min(di0, i), ti.max(di1, i + 1), ti.min(dj0, j), ti.max(dj1, j + 1)
                    clear(m2, b, wi0, wi1, wj0, wj1)
                    morph(m3, m2, pre, half, runs, rows, 1, 3, 0, b, bi0, bi1, bj0, bj1, H, W)
                    for i in range(di0, di1):
                        j = dj0
                        while j < dj1:
                            if excl[b, i, j] != 0:
                                e = j
                                while e < dj1 and excl[b, i, e] != 0:
                                    e += 1
                                if j > dj0 and e < dj1 and m3[b, i, j - 1] != 0 and m3[b, i, e] != 0:
                                    for q in range(j, e):
                                        m2[b, i, q] = u8(1)
                                j = e
                            else:
                                j += 1
                    for j in range(dj0, dj1):
                        i = di0
                        while i < di1:
                            if excl[b, i, j] != 0:
                                e = i
                                while e < di1 and excl[b, e, j] != 0:
                                    e += 1
                                if i > di0 and e < di1 and m3[b, i - 1, j] != 0 and m3[b, e, j] != 0:
                                    for q in range(i, e):
                                        m2[b, q, j] = u8(1)
                                i = e
                            else:
                                i += 1
                    for i in range(bi0, bi1):
                        for j in range(bj0, bj1):
                            if excl[b, i, j] != 0 and m2[b, i, j] != 0:
                                m3[b, i, j] = u8(1)
                clear(m1, b, wi0, wi1, wj0, wj1)
                largest_filled(m3, m1, runs, rows, b, bi0, bi1, bj0, bj1, H, W)
                area = 0
                for i in range(bi0, bi1):
                    for j in range(bj0, bj1):
                        if m1[b, i, j] != 0 and cand[b, i, j] != 0:
                            area += 1
                st[b, 2] = area
                if area >= min_area:
                    st[b, 0] = _OK

    @ti.func
    def edge_frame(b: i32, rgb: tt, cam: tt, prm: tt, half: tt, far: tt, m1: tt, m2: tt, m3: tt, m4: tt, excl: tt, pre: tt, runs: tt, rows: tt, hist: tt, st: tt, fst: tt, region: tt, H: i32, W: i32):
        """colour_edge (the outline moved onto the colour edge) and outline_check; region = m1 or
        its colour-edge version."""
        if st[b, 0] == _OK:
            wi0, wi1, wj0, wj1 = st[b, 8], st[b, 9], st[b, 10], st[b, 11]
            min_area = ti.cast(prm[4], i32)
            ri0, ri1, rj0, rj1 = H, 0, W, 0
            for i in range(wi0, wi1):
                for j in range(wj0, wj1):
                    if m1[b, i, j] != 0:
                        ri0, ri1, rj0, rj1 = ti.min(ri0, i), ti.max(ri1, i + 1), ti.min(rj0, j), ti.max(rj1, j + 1)
            bi0, bi1, bj0, bj1 = ti.max(ri0 - 6, 0), ti.min(ri1 + 6, H), ti.max(rj0 - 6, 0), ti.min(rj1 + 6, W)
            clear(m2, b, wi0, wi1, wj0, wj1)
            clear(m3, b, wi0, wi1, wj0, wj1)
            clear(m4, b, wi0, wi1, wj0, wj1)
            morph(m1, m2, pre, half, runs, rows, 1, 3, 0, b, bi0, bi1, bj0, bj1, H, W)  # grown
            morph(m1, m3, pre, half, runs, rows, 1, 3, 1, b, bi0, bi1, bj0, bj1, H, W)  # core
            morph(m1, m4, pre, half, runs, rows, 2, 6, 0, b, bi0, bi1, bj0, bj1, H, W)  # ring_out's outer edge
            for q in range(6 * 256):
                hist[b, q] = 0
            n_in, n_out = 0, 0
            for i in range(bi0, bi1):
                for j in range(bj0, bj1):
                    ex = excl[b, i, j] != 0 or (st[b, 6] != 0 and far[b, i, j] != 0)
                    if not ex:
                        if m1[b, i, j] != 0 and m3[b, i, j] == 0:
                            n_in += 1
                            for c in ti.static(range(3)):
                                hist[b, c * 256 + ti.cast(rgb[b, i, j, c], i32)] += 1
                        elif m4[b, i, j] != 0 and m2[b, i, j] == 0:
                            n_out += 1
                            for c in ti.static(range(3)):
                                hist[b, (3 + c) * 256 + ti.cast(rgb[b, i, j, c], i32)] += 1
            changed = 0
            if n_in >= min_area and n_out >= min_area:
                c_in = ti.Vector([f32(0.0), f32(0.0), f32(0.0)])
                c_out = ti.Vector([f32(0.0), f32(0.0), f32(0.0)])
                for s in ti.static(range(6)):
                    n = n_in if s < 3 else n_out
                    k1, k2 = (n - 1) // 2, n // 2
                    v1, v2, acc = -1, -1, 0
                    for q in range(256):
                        acc += hist[b, s * 256 + q]
                        if v1 < 0 and acc > k1:
                            v1 = q
                        if v2 < 0 and acc > k2:
                            v2 = q
                    med = ti.cast(f64(0.5) * (ti.cast(v1, f64) + ti.cast(v2, f64)), f32)
                    if ti.static(s < 3):
                        c_in[s] = med
                    else:
                        c_out[s - 3] = med
                diff = c_in - c_out
                contrast2 = diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]
                mc = f32(prm[7])
                if contrast2 >= mc * mc:
                    changed = 1
                    for i in range(bi0, bi1):
                        for j in range(bj0, bj1):
                            ex = excl[b, i, j] != 0 or (st[b, 6] != 0 and far[b, i, j] != 0)
                            if m2[b, i, j] != 0 and m3[b, i, j] == 0 and not ex:
                                a = f32(0.0)
                                for c in ti.static(range(3)):
                                    a += (ti.cast(rgb[b, i, j, c], f32) - c_out[c]) * diff[c]
                                m4[b, i, j] = u8(a / contrast2 > f32(0.5))
                            else:
                                m4[b, i, j] = m1[b, i, j]
            n_reg = 0
            if changed:
                clear(m2, b, wi0, wi1, wj0, wj1)
                n_reg = largest_filled(m4, m2, runs, rows, b, bi0, bi1, bj0, bj1, H, W)
            for i in range(wi0, wi1):
                for j in range(wj0, wj1):
                    v = m2[b, i, j] if changed else m1[b, i, j]
                    region[b, i, j] = v
                    if not changed and v != 0:
                        n_reg += 1
            # outline_check
            ri0, ri1, rj0, rj1 = H, 0, W, 0
            for i in range(wi0, wi1):
                for j in range(wj0, wj1):
                    if region[b, i, j] != 0:
                        ri0, ri1, rj0, rj1 = ti.min(ri0, i), ti.max(ri1, i + 1), ti.min(rj0, j), ti.max(rj1, j + 1)
            st[b, 3] = n_reg
            st[b, 12], st[b, 13], st[b, 14], st[b, 15] = ri0, ri1, rj0, rj1
            if ri0 == 0 or ri1 == H or rj0 == 0 or rj1 == W:
                st[b, 0] = _BORDER
            elif st[b, 7] > 0:
                oi0, oi1, oj0, oj1 = ri0 - 1, ri1 + 1, rj0 - 1, rj1 + 1
                clear(m3, b, oi0, oi1, oj0, oj1)
                morph(region, m3, pre, half, runs, rows, 0, 1, 0, b, oi0, oi1, oj0, oj1, H, W)
                n_ring, n_occ = 0, 0
                for i in range(oi0, oi1):
                    for j in range(oj0, oj1):
                        if m3[b, i, j] != 0 and region[b, i, j] == 0:
                            n_ring += 1
                            if excl[b, i, j] != 0:
                                n_occ += 1
                frac = ti.cast(n_occ, f64) / ti.cast(ti.max(n_ring, 1), f64)
                fst[b, 2] = frac
                if frac > prm[8]:
                    st[b, 0] = _OCCLUDED

    @ti.func
    def outline_frame(b: i32, rgb: tt, depth: tt, cam: tt, prm: tt, dirs: tt, offs: tt, z: tt, excl: tt, region: tt, vis: tt, contour: tt, poly: tt, buf: tt, st: tt, fst: tt, out: tt, pix: tt, H: i32, W: i32):
        """board_outline, the centroid, the crossings of the four lines, their colour refinement and
        the nodes (abstraction._crossings, outline.refine, abstraction._nodes)."""
        MAXC = contour.shape[1]
        if st[b, 0] == _OK:
            ri0, ri1, rj0, rj1 = st[b, 12], st[b, 13], st[b, 14], st[b, 15]
            hmin = f32(prm[0])
            n_vis = 0
            for i in range(ri0, ri1):
                for j in range(rj0, rj1):
                    v = region[b, i, j] != 0 and excl[b, i, j] == 0 and z[b, i, j] > hmin
                    vis[b, i, j] = u8(v)
                    if v:
                        n_vis += 1
            # image_outline: OpenCV's outer border following from the first pixel in raster order
            si, sj = -1, -1
            for i in range(ri0, ri1):
                for j in range(rj0, rj1):
                    if si < 0 and region[b, i, j] != 0:
                        si, sj = i, j
            n = 0
            s = 4
            found = False
            for _ in range(8):
                if not found:
                    s = (s - 1) & 7
                    di = (0 if s % 4 == 0 else (-1 if s < 4 else 1))
                    dj = (1 if (s == 0 or s == 1 or s == 7) else (-1 if (s >= 3 and s <= 5) else 0))
                    if inb(si + di, sj + dj, H, W) and region[b, si + di, sj + dj] != 0:
                        found = True
            if found:
                i1 = (si + (0 if s % 4 == 0 else (-1 if s < 4 else 1))) * W \
                    + sj + (1 if (s == 0 or s == 1 or s == 7) else (-1 if (s >= 3 and s <= 5) else 0))
                i3 = si * W + sj
                i0 = i3
                while True:
                    if n >= MAXC:
                        break
                    contour[b, n] = i3
                    n += 1
                    p3i, p3j = i3 // W, i3 % W
                    i4 = i3
                    for k in range(1, 9):
                        ss = (s + k) & 7
                        di = (0 if ss % 4 == 0 else (-1 if ss < 4 else 1))
                        dj = (1 if (ss == 0 or ss == 1 or ss == 7) else (-1 if (ss >= 3 and ss <= 5) else 0))
                        if i4 == i3 and inb(p3i + di, p3j + dj, H, W) and region[b, p3i + di, p3j + dj] != 0:
                            i4 = (p3i + di) * W + p3j + dj
                            s = ss
                    if i4 == i0 and i3 == i1:
                        break
                    i3 = i4
                    s = (s + 4) & 7
            if n >= MAXC:
                st[b, 0] = _FALLBACK
            elif n < 8:
                st[b, 0] = _NO_AREA
            else:
                # vertices moved half a pixel outwards along the normal; poly[b, k, 0:2] = local (u, v)
                mx, my = f64(0.0), f64(0.0)
                for k in range(n):
                    mx += ti.cast(contour[b, k] % W, f64)
                    my += ti.cast(contour[b, k] // W, f64)
                mx, my = mx / n, my / n
                side = f64(0.0)
                for k in range(n):
                    a, c = contour[b, (k + 2) % n], contour[b, (k - 2 + n) % n]
                    nx = ti.cast(a // W - c // W, f64)
                    ny = -ti.cast(a % W - c % W, f64)
                    ln = ti.max(ti.sqrt(nx * nx + ny * ny), f64(1e-9))
                    poly[b, k, 8], poly[b, k, 9] = nx / ln, ny / ln
                    side += poly[b, k, 8] * (ti.cast(contour[b, k] % W, f64) - mx) \
                        + poly[b, k, 9] * (ti.cast(contour[b, k] // W, f64) - my)
                sg = f64(-0.5) if side < 0 else f64(0.5)
                lx, ly = f64(0.0), f64(0.0)
                for k in range(n):
                    poly[b, k, 0] = ti.cast(contour[b, k] % W, f64) + sg * poly[b, k, 8]
                    poly[b, k, 1] = ti.cast(contour[b, k] // W, f64) + sg * poly[b, k, 9]
                    lx += poly[b, k, 0]
                    ly += poly[b, k, 1]
                lx, ly = lx / n, ly / n
                ox, oy, oz = cam[b, 13], cam[b, 14], cam[b, 15]
                n_ok = 0
                for k in range(n):
                    u, v = poly[b, k, 0], poly[b, k, 1]
                    p = deproject(cam, b, u, v, f64(1.0))
                    dx, dy, dz = p[0] - ox, p[1] - oy, p[2] - oz
                    ln = ti.sqrt(dx * dx + dy * dy + dz * dz)
                    dx, dy, dz = dx / ln, dy / ln, dz / ln
                    poly[b, k, 2], poly[b, k, 3], poly[b, k, 4] = dx, dy, dz
                    tb = (f64(0.0) - oz) / dz
                    poly[b, k, 5], poly[b, k, 6] = ox + tb * dx, oy + tb * dy  # on the board
                    poly[b, k, 7] = f64(0.0)  # the plane's height
                    poly[b, k, 10] = ti.math.nan  # probe's height (NaN: not ok)
                    if n_vis > 0:
                        ix, iy = lx - u, ly - v
                        il = ti.max(ti.sqrt(ix * ix + iy * iy), f64(1e-9))
                        px, py = u + f64(1.5) * (ix / il), v + f64(1.5) * (iy / il)
                        hd = probe_medians(z, depth, vis, b, py, px, H, W)
                        h, d = hd[0], hd[1]
                        if not (ti.math.isnan(h) or ti.math.isinf(h)) and h > 0 and \
                                not (ti.math.isnan(d) or ti.math.isinf(d)):
                            q = deproject(cam, b, px, py, ti.cast(d, f64))
                            poly[b, k, 10], poly[b, k, 11], poly[b, k, 12] = ti.cast(h, f64), q[0], q[1]
                            n_ok += 1
                if n_ok > 0:
                    # _closed_interp of (height, seen) around the outline, then the nearest point
                    # of each ray's stretch between the board and the local top
                    finite = True
                    for k in range(n):
                        if ti.math.isnan(poly[b, k, 10]):
                            pk, nk = k, k
                            gp, gn = 0, 0
                            while ti.math.isnan(poly[b, pk, 10]):
                                pk = (pk - 1 + n) % n
                                gp += 1
                            while ti.math.isnan(poly[b, nk, 10]):
                                nk = (nk + 1) % n
                                gn += 1
                            xp, xn = ti.cast(k - gp, f64), ti.cast(k + gn, f64)
                            for q in ti.static(range(3)):
                                fp, fn = poly[b, pk, 10 + q], poly[b, nk, 10 + q]
                                poly[b, k, 13 + q] = (fn - fp) / (xn - xp) * (ti.cast(k, f64) - xp) + fp
                        else:
                            for q in ti.static(range(3)):
                                poly[b, k, 13 + q] = poly[b, k, 10 + q]
                        top = poly[b, k, 13]
                        tt = (top - oz) / poly[b, k, 4]
                        tx, ty = ox + tt * poly[b, k, 2], oy + tt * poly[b, k, 3]
                        if ti.math.isnan(tx) or ti.math.isinf(tx) or ti.math.isnan(ty) or ti.math.isinf(ty):
                            finite = False
                        poly[b, k, 16], poly[b, k, 17] = tx, ty
                    if finite:
                        for k in range(n):
                            sx, sy = poly[b, k, 16] - poly[b, k, 5], poly[b, k, 17] - poly[b, k, 6]
                            num = (poly[b, k, 14] - poly[b, k, 5]) * sx + (poly[b, k, 15] - poly[b, k, 6]) * sy
                            tau = ti.min(ti.max(num / ti.max(sx * sx + sy * sy, f64(1e-18)), f64(0.0)), f64(1.0))
                            poly[b, k, 5] += tau * sx
                            poly[b, k, 6] += tau * sy
                            poly[b, k, 7] = tau * poly[b, k, 13]
                # polygon_centroid
                a2, cx, cy = f64(0.0), f64(0.0), f64(0.0)
                for k in range(n):
                    x, y = poly[b, k, 5], poly[b, k, 6]
                    xn, yn = poly[b, (k + 1) % n, 5], poly[b, (k + 1) % n, 6]
                    cr = x * yn - xn * y
                    a2 += cr
                    cx += (x + xn) * cr
                    cy += (y + yn) * cr
                if ti.abs(a2 / 2) < f64(1e-12):
                    st[b, 0] = _NO_AREA
                else:
                    cx, cy = cx / (6 * (a2 / 2)), cy / (6 * (a2 / 2))
                    # cv2.pointPolygonTest on the float32 polygon (< 0: outside), and the area
                    inside = False
                    area = f64(0.0)
                    fcx, fcy = ti.cast(ti.cast(cx, f32), f64), ti.cast(ti.cast(cy, f32), f64)
                    for k in range(n):
                        x0 = ti.cast(ti.cast(poly[b, (k - 1 + n) % n, 5], f32), f64)
                        y0 = ti.cast(ti.cast(poly[b, (k - 1 + n) % n, 6], f32), f64)
                        x1 = ti.cast(ti.cast(poly[b, k, 5], f32), f64)
                        y1 = ti.cast(ti.cast(poly[b, k, 6], f32), f64)
                        area += x0 * y1 - y0 * x1
                        if (y1 > fcy) != (y0 > fcy):
                            if fcx < (x0 - x1) * (fcy - y1) / (y0 - y1) + x1:
                                inside = not inside
                    fst[b, 3] = ti.abs(area * f64(0.5))
                    if not inside:
                        st[b, 0] = _OUTSIDE
                    else:
                        _crossings(b, n, cx, cy, rgb, depth, cam, prm, dirs, offs, z, vis, n_vis, poly, buf,
                                   st, fst, out, pix, H, W)

    @ti.func
    def _crossings(b: i32, n: i32, cx: f64, cy: f64, rgb: tt, depth: tt, cam: tt, prm: tt, dirs: tt,
                   offs: tt, z: tt, vis: tt, n_vis: i32, poly: tt, buf: tt, st: tt, fst: tt, out: tt, pix: tt,
                   H: i32, W: i32):
        missing = 0
        for L in range(8):
            ux, uy = dirs[L, 0], dirs[L, 1]
            best, bs, bi = ti.cast(-ti.math.inf, f64), f64(0.0), 0
            for k in range(n):
                ax, ay = poly[b, k, 5] - cx, poly[b, k, 6] - cy
                kn = k + 1 if k + 1 < n else 0
                ex, ey = poly[b, kn, 5] - poly[b, k, 5], poly[b, kn, 6] - poly[b, k, 6]
                den = ux * ey - uy * ex
                sn = ax * uy - ay * ux
                # s = sn / den in [0, 1) needs sn and den of one sign and |sn| <= |den| (exact)
                if den != 0 and (sn == 0 or (sn > 0) == (den > 0)) and ti.abs(sn) <= ti.abs(den):
                    t = (ax * ey - ay * ex) / den
                    s = sn / den
                    if s >= 0 and s < 1 and t > 0 and not (ti.math.isnan(t) or ti.math.isinf(t)):
                        if t > best:
                            best, bs, bi = t, s, k
            if ti.math.isinf(best) or not best > 0:
                missing |= 1 << L
            out[b, 40 + L] = best
            out[b, 48 + L] = poly[b, bi, 7] * (1 - bs) + poly[b, (bi + 1) % n, 7] * bs  # z_edge
        st[b, 4] = missing
        if missing != 0:
            st[b, 0] = _NO_CROSSING
        else:
            # outline.refine: two rounds of colour unmixing along each line's image
            eps = f64(1e-3)
            S = offs.shape[0]
            n_in, out_from = 0, S
            for q in range(S):
                if offs[q] <= f64(-1.0):
                    n_in = q + 1
            for q in range(S):
                qq = S - 1 - q
                if offs[qq] >= f64(1.0):
                    out_from = qq
            mc = f32(prm[7])
            for L in range(8):
                t0 = out[b, 40 + L]
                t = t0
                moved = f64(0.0)
                ux, uy, ze = dirs[L, 0], dirs[L, 1], out[b, 48 + L]
                for _ in range(2):
                    pa = project(cam, b, ti.Vector([cx + (t - eps) * ux, cy + (t - eps) * uy, ze]))
                    pb = project(cam, b, ti.Vector([cx + (t + eps) * ux, cy + (t + eps) * uy, ze]))
                    abx, aby = pb[0] - pa[0], pb[1] - pa[1]
                    ln = ti.sqrt(abx * abx + aby * aby)
                    px_per_m = ln / (2 * eps)
                    dx, dy = abx / ti.max(ln, f64(1e-12)), aby / ti.max(ln, f64(1e-12))
                    mx, my = f64(0.5) * (pa[0] + pb[0]), f64(0.5) * (pa[1] + pb[1])
                    cin = ti.Vector([f32(0.0), f32(0.0), f32(0.0)])
                    cout = ti.Vector([f32(0.0), f32(0.0), f32(0.0)])
                    for q in range(S):
                        v = sample(rgb, b, mx + dx * offs[q], my + dy * offs[q], H, W)
                        for c in ti.static(range(3)):
                            buf[b, q * 3 + c] = v[c]
                        if q < n_in:
                            cin += v
                        if q >= out_from:
                            cout += v
                    cin = cin / f32(n_in)
                    cout = cout / f32(S - out_from)
                    diff = cin - cout
                    contrast2 = diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]
                    den = ti.max(contrast2, f32(1e-9))
                    last = -1
                    prev = f32(0.0)
                    a_last, b_last = f32(0.0), f32(0.0)
                    for q in range(S):
                        al = ((buf[b, q * 3] - cout[0]) * diff[0] + (buf[b, q * 3 + 1] - cout[1]) * diff[1]) \
                            + (buf[b, q * 3 + 2] - cout[2]) * diff[2]
                        al = al / den
                        if q > 0 and prev >= f32(0.5) and not (al >= f32(0.5)):
                            last, a_last, b_last = q - 1, prev, al
                        prev = al
                    shift = f64(0.0)
                    if last >= 0 and contrast2 >= mc * mc:
                        frac = (a_last - f32(0.5)) / ti.max(a_last - b_last, f32(1e-9))
                        sa = offs[last]
                        shift = sa + ti.cast(frac, f64) * (offs[last + 1] - sa)
                    moved += shift
                    t += shift / ti.max(px_per_m, f64(1e-9))
                if ti.abs(moved) > f64(1.5):
                    t = t0
                out[b, 56 + L] = t
            # abstraction._nodes: the nodes, where they read heights, at the dough top's median height
            zt = f64(0.0)
            if n_vis > 0:
                m = 0
                for i in range(st[b, 12], st[b, 13]):
                    for j in range(st[b, 14], st[b, 15]):
                        if vis[b, i, j] != 0:
                            buf[b, m] = z[b, i, j]
                            m += 1
                mp = median_pair(buf, b, 0, m)
                zt = ti.cast((mp[0] + mp[1]) / f32(2.0), f64)
            inset = prm[9]
            for k in range(9):
                x, y, ix, iy = cx, cy, cx, cy
                if k > 0:
                    t = out[b, 55 + k]
                    x, y = cx + t * dirs[k - 1, 0], cy + t * dirs[k - 1, 1]
                    t_in = ti.max(t - inset, f64(0.0))
                    ix, iy = cx + t_in * dirs[k - 1, 0], cy + t_in * dirs[k - 1, 1]
                uv = project(cam, b, ti.Vector([ix, iy, zt]))
                h = window_median(z, vis, depth, 0, buf, b, uv[1], uv[0], ti.cast(prm[10], i32), H, W)
                if ti.math.isnan(h):
                    h = window_median(z, vis, depth, 0, buf, b, uv[1], uv[0], 8, H, W)
                if ti.math.isnan(h):
                    h = window_median(z, vis, depth, 0, buf, b, uv[1], uv[0], 32, H, W)
                hh = f64(0.0) if ti.math.isnan(h) or ti.math.isinf(h) else ti.cast(h, f64)
                pn = project(cam, b, ti.Vector([x, y, hh]))
                pi = project(cam, b, ti.Vector([ix, iy, hh]))
                out[b, 4 * k] = x
                out[b, 4 * k + 1] = y
                out[b, 4 * k + 2] = hh
                out[b, 4 * k + 3] = pi[2]
                pix[b, 2 * k] = pn[0]
                pix[b, 2 * k + 1] = pn[1]

    @ti.kernel
    def k_all(depth: nd, occ: nd, has_occ: nd, cam: nd, prm: nd, half: nd, z: nd, far: nd, m1: nd, m2: nd, m3: nd, cand: nd, excl: nd, pre: nd, runs: nd, rows: nd, stack: nd, buf: nd, st: nd, fst: nd, region: nd, vis: nd, uv: nd, rgb: nd, m4: nd, hist: nd, dirs: nd, offs: nd, contour: nd, poly: nd, out: nd, pix: nd):
        """Every step of a frame in one task per frame (one launch for the batch)."""
        B, H, W = depth.shape[0], depth.shape[1], depth.shape[2]
        for b in range(B):
            seg_frame(b, depth, occ, has_occ, cam, prm, half, z, far, m1, m2, m3, cand, excl, pre, runs, rows, stack, buf, st, fst, region, vis, uv, H, W)
            if st[b, 0] == _OK:
                edge_frame(b, rgb, cam, prm, half, far, m1, m2, m3, m4, excl, pre, runs, rows, hist, st, fst, region, H, W)
            if st[b, 0] == _OK:
                outline_frame(b, rgb, depth, cam, prm, dirs, offs, z, excl, region, vis, contour, poly, buf, st, fst, out, pix, H, W)

    return k_all



_HALF = None


def _disc_halves() -> np.ndarray:
    """Half-width of each row of OpenCV's disc structuring elements (radius 1, 3, 6), [3,13]."""
    out = np.zeros((len(_DISC_R), 2 * max(_DISC_R) + 1), np.int32)
    for n, r in enumerate(_DISC_R):
        k = disc(r)
        for row in range(2 * r + 1):
            cols = np.flatnonzero(k[row])
            if not (cols.size and cols[0] + cols[-1] == 2 * r and cols.size == cols[-1] - cols[0] + 1):
                raise RuntimeError(f"disc({r}) row {row} is not a centred run")  # OpenCV's ellipses are
            out[n, row] = (cols.size - 1) // 2
    return out


@dataclass
class _Buffers:
    """Scratch and output arrays for batches of one frame size, kept between batches."""

    shape: tuple[int, int, int]
    """(frames it holds, H, W)."""
    arrays: dict

    @classmethod
    def make(cls, B: int, H: int, W: int) -> "_Buffers":
        """Numpy arrays on the CPU (the kernels read and write them in place, and the host reads the
        results without a copy), for a power of two of frames: a smaller batch uses their first
        frames (the task's batches vary: a reset's retries are a few envs); Taichi ndarrays of
        exactly B frames on a GPU (they stay there between calls)."""
        import taichi as ti

        from dgform.core.runtime import taichi_arch

        cpu = taichi_arch() in (None, "cpu")
        if cpu:
            B = 1 << max(B - 1, 0).bit_length()
        maxc = 4 * (H + W)  # a longer outline (a ragged mask) goes to the reference
        frame = (B, H, W)
        spec = {"z": (np.float32, frame), "far": (np.uint8, frame), "m1": (np.uint8, frame),
                "m2": (np.uint8, frame), "m3": (np.uint8, frame), "m4": (np.uint8, frame),
                "cand": (np.uint8, frame), "excl": (np.uint8, frame), "region": (np.uint8, frame),
                "vis": (np.uint8, frame), "no_occluders": (np.uint8, frame), "pre": (np.int32, frame),
                "runs": (np.int32, (B, 5 * H * (W + 4))), "rows": (np.int32, (B, 2 * (H + 1))),
                "stack": (np.int32, (B, H * W)), "buf": (np.float32, (B, H * W)),
                "hist": (np.int32, (B, 6 * 256)), "uv": (np.float64, (B, W + H)),
                "contour": (np.int32, (B, maxc)), "poly": (np.float64, (B, maxc, 18)),
                "st": (np.int32, (B, _N_STATE)), "fst": (np.float64, (B, _N_STATE)),
                "out": (np.float64, (B, _N_OUT)), "pix": (np.float64, (B, 2 * N_OBJECT_NODES))}
        if cpu:
            return cls(frame, {k: np.zeros(s, d) for k, (d, s) in spec.items()})
        tdt = {np.float32: ti.f32, np.float64: ti.f64, np.uint8: ti.u8, np.int32: ti.i32}
        return cls(frame, {k: ti.ndarray(dtype=tdt[d], shape=s) for k, (d, s) in spec.items()})

    def fits(self, B: int, H: int, W: int) -> bool:
        n, h, w = self.shape
        return (h, w) == (H, W) and (n == B or (n > B and isinstance(self.arrays["z"], np.ndarray)))

    def views(self, B: int) -> dict:
        """The arrays of the first B frames (numpy views: contiguous, no copy)."""
        if self.shape[0] == B:
            return self.arrays
        return {k: v[:B] for k, v in self.arrays.items()}


_buffers: _Buffers | None = None
_lock = threading.Lock()
"""One batch at a time through the shared buffers (the reference is safe to call from threads too)."""


def _camera_rows(cams: list[Camera], H: int, W: int) -> np.ndarray:
    """[B,32] float64 per frame: fx, fy, cx, cy, T_board_camera's rotation (row-major) and
    translation, then T_camera_board's (inverted as ``Camera.T_camera_board`` does), then the rays'
    reach in board x and y per unit depth."""
    K = np.stack([c.K for c in cams])
    T = np.stack([c.T_board_camera for c in cams])
    Tcb = invert_transform(T)
    rows = np.zeros((len(cams), _N_CAM))
    rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3] = K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]
    rows[:, 4:13] = T[:, :3, :3].reshape(-1, 9)
    rows[:, 13:16] = T[:, :3, 3]
    rows[:, 16:25] = Tcb[:, :3, :3].reshape(-1, 9)
    rows[:, 25:28] = Tcb[:, :3, 3]
    # heights._ray_grid's xy_reach: the largest |board x|, |board y| of a ray per unit depth (at a corner)
    u = (np.array([0.0, W - 1.0])[None] - K[:, 0, 2:3]) / K[:, 0, 0:1]
    v = (np.array([0.0, H - 1.0])[None] - K[:, 1, 2:3]) / K[:, 1, 1:2]
    corners = np.stack([np.stack([u[:, a], v[:, c], np.ones(len(cams))], axis=-1) for a in (0, 1) for c in (0, 1)], 1)
    rows[:, 28:30] = np.abs(np.einsum("bkj,bij->bki", corners, T[:, :2, :3])).max(axis=1)
    return rows


def _params(cfg: GraphConfig, posed: bool) -> np.ndarray:
    p = np.zeros(16)
    p[:11] = (cfg.height_min_m, cfg.height_max_m, cfg.above_top_m, cfg.board_reach_m, cfg.min_area_px,
              int(cfg.height_max_m / cfg.height_bin_m) + 2, cfg.height_bin_m, cfg.min_contrast,
              cfg.max_occluded_fraction_posed if posed else cfg.max_occluded_fraction, cfg.edge_inset_m,
              cfg.depth_window_px)
    return p


def extract_for_task(rgb, depth, cameras, cfg: GraphConfig, occluders=None):
    """The task's extraction: the kernels where ``USE_IN_TASK`` and Taichi is on the CPU, else the
    reference."""
    from dgform.core.runtime import taichi_arch

    use = USE_IN_TASK and taichi_arch() in (None, "cpu")
    fn = extract_object_graphs_kernel if use else ref.extract_object_graphs
    return fn(rgb, depth, cameras, cfg, occluders=occluders)


def _run(rgb: np.ndarray, depth: np.ndarray, cams: list[Camera], cfg: GraphConfig,
         occluders: np.ndarray | None) -> list[ObjectGraph]:
    """The kernels over a batch of covered frames (rgb uint8 [B,H,W,3], depth float32 [B,H,W])."""
    global _kernels, _HALF, _buffers
    if _kernels is None:
        from dgform.core.runtime import init_taichi, taichi_arch

        init_taichi(taichi_arch() or "cpu")
        _kernels, _HALF = _build(), _disc_halves()
    B, H, W = depth.shape
    if _buffers is None or not _buffers.fits(B, H, W):
        _buffers = _Buffers.make(B, H, W)
    a = _buffers.views(B)
    if occluders is None:
        occ, has_occ = a["no_occluders"], np.zeros(B, np.int32)
    else:
        occ, has_occ = np.ascontiguousarray(occluders).view(np.uint8), np.ones(B, np.int32)
    cam = _camera_rows(cams, H, W)
    prm = _params(cfg, occluders is not None)
    dirs = np.ascontiguousarray(ref._BOARD_DIRS, np.float64)
    offs = colour_offsets(cfg.colour_band_px, cfg.line_step_px).astype(np.float64)
    _kernels(depth, occ, has_occ, cam, prm, _HALF, a["z"], a["far"], a["m1"], a["m2"], a["m3"], a["cand"],
             a["excl"], a["pre"], a["runs"], a["rows"], a["stack"], a["buf"], a["st"], a["fst"], a["region"],
             a["vis"], a["uv"], rgb, a["m4"], a["hist"], dirs, offs, a["contour"], a["poly"], a["out"], a["pix"])
    st, fst, out, pix = (_host(a[n]) for n in ("st", "fst", "out", "pix"))
    region = _host(a["region"]).view(bool).copy()  # the graphs keep their masks: not the next batch's
    m1 = _host(a["m1"]).view(bool).copy() if np.any(st[:, 0] == _NO_DOUGH) else None
    graphs = []
    for b in range(B):
        code = int(st[b, 0])
        if code == _OK:
            feats = out[b, :36].reshape(N_OBJECT_NODES, N_FEATURES)
            px = pix[b].reshape(N_OBJECT_NODES, 2)
            if not np.isfinite(feats).all() or not np.isfinite(px).all():
                graphs.append(ObjectGraph.failed("degenerate contour: non-finite node coordinates", region[b], "height"))
            else:
                graphs.append(ObjectGraph(True, "", feats[:, :3].copy(), feats.copy(), px.copy(), float(fst[b, 3]),
                                          (float(px[0, 0]), float(px[0, 1])), region[b], "height"))
        elif code == _FALLBACK:
            graphs.append(None)
        else:
            mask = m1[b] if code == _NO_DOUGH else region[b]
            graphs.append(ObjectGraph.failed(_reason(code, st[b], fst[b], cfg, H * W, occluders is not None),
                                             mask if code != _NO_ABOVE else np.zeros((H, W), bool), "height"))
    return graphs


def _reason(code: int, st: np.ndarray, fst: np.ndarray, cfg: GraphConfig, n_pixels: int, posed: bool) -> str:
    """The reference's words for a frame's failure (``segment_by_height``, ``outline_check``,
    ``abstraction._crossings``)."""
    if code == _NO_ABOVE:
        return (f"no region above the board plane (fewer than {cfg.min_area_px} pixels stand "
                f"{cfg.height_min_m * 1e3:.0f}-{cfg.height_max_m * 1e3:.0f} mm above it)")
    if code == _NO_DOUGH:
        return (f"no dough above the board plane (largest region standing above it {int(st[2])} px < "
                f"{cfg.min_area_px} px)")
    if code == _BORDER:
        return (f"dough touches the image border (outline not fully visible): the region above the board plane "
                f"covers {int(st[3]) / float(n_pixels):.0%} of the frame")
    if code == _OCCLUDED:
        limit = cfg.max_occluded_fraction_posed if posed else cfg.max_occluded_fraction
        return (f"dough outline occluded: {fst[2]:.0%} of it borders the pin or excluded pixels "
                f"(limit {limit:.0%})")
    if code == _NO_AREA:
        return "degenerate contour: the outline encloses no area on the board plane"
    if code == _OUTSIDE:
        return "degenerate contour: the contour centre lies outside the dough (ring or crescent shape)"
    missing = [L for L in range(8) if int(st[4]) >> L & 1]
    angles = ", ".join(f"{NODE_ANGLES_DEG[i]:.0f}" for i in missing)
    return f"degenerate contour: no outline crossing along the half-line(s) at {angles} deg"


def _host(a) -> np.ndarray:
    """A numpy view of an array (a Taichi ndarray is copied to the host)."""
    return a.to_numpy() if hasattr(a, "to_numpy") else np.asarray(a)


def extract_object_graphs_kernel(rgb, depth, cameras: Camera | Sequence[Camera] | None = None,
                                 cfg: GraphConfig = GraphConfig(), source: str = "frame",
                                 occluders=None) -> tuple[np.ndarray, np.ndarray, list[ObjectGraph]]:
    """``abstraction.extract_object_graphs`` with the frames the kernels cover (``covered``) done by
    the kernels and the rest by the reference: features [B,9,4] float32, ok [B], the graphs.
    rgb, depth and occluders are numpy arrays or Taichi ndarrays; a malformed frame b raises
    ``InputError`` naming ``f"{source} {b}"``, as the reference does."""
    rgb, depth = _host(rgb), _host(depth)
    occluders = None if occluders is None else _host(occluders)
    B = len(rgb)
    cams = ref.batch_cameras(rgb, depth, cameras, occluders, source)
    if B == 0:
        return np.zeros((0, N_OBJECT_NODES, N_FEATURES), np.float32), np.zeros(0, bool), []
    frames = [ref._checked(rgb[b], depth[b], cams[b], f"{source} {b}") for b in range(B)]
    if occluders is not None:
        for b in range(B):
            ref._checked_occluders(occluders[b], frames[b][0], f"{source} {b}")
    shapes = {f[0].shape for f in frames}
    take = [b for b in range(B) if len(shapes) == 1 and covered(frames[b][0].shape, cams[b], cfg)
            and (cfg.mode == "height" or ref._has_depth(frames[b][1], cfg))]
    graphs: list[ObjectGraph | None] = [None] * B
    if take:
        if cfg.mode == "best":
            from dataclasses import replace
            kcfg = replace(cfg, mode="height")
        else:
            kcfg = cfg
        whole = len(take) == B
        k_rgb = np.ascontiguousarray(rgb if whole else rgb[take], np.uint8)
        k_depth = np.ascontiguousarray(depth if whole else depth[take], np.float32)
        k_occ = None if occluders is None else np.ascontiguousarray(occluders if whole else occluders[take], bool)
        with _lock:
            done = _run(k_rgb, k_depth, [cams[b] for b in take], kcfg, k_occ)
        for b, g in zip(take, done):
            graphs[b] = g
    rest = [b for b in range(B) if graphs[b] is None]
    if rest:
        occ = None if occluders is None else np.stack([occluders[b] for b in rest])
        _, _, done = ref.extract_object_graphs(np.stack([frames[b][0] for b in rest]),
                                               np.stack([frames[b][1] for b in rest]), [cams[b] for b in rest],
                                               cfg, source, occ)
        for b, g in zip(rest, done):
            graphs[b] = g
    features = np.stack([g.features for g in graphs]).astype(np.float32)
    ok = np.array([g.ok for g in graphs], bool)
    return features, ok, graphs

"""Exact Euclidean distance transform on the simulator's arch: each goal's distance field (the SDF
term of the loss) made where the metric kernels read it, without a trip through the host.

Separable, as Felzenszwalb and Huttenlocher's transform: the squared distance to the nearest source
node is, along each grid line, the lower envelope of parabolas rooted at the line's values; one pass
per axis, every line of a grid in parallel. All values are whole numbers of cells squared (at most
3 n^2), so every envelope comparison is exact in f64 and the result is bit for bit that of
``scipy.ndimage.distance_transform_edt`` (the square root of the same integers, times the cell).

``fast_math`` lets the compiler assume no inf, so "no source on this line" is the finite ``FAR``.
"""

from functools import lru_cache

import taichi as ti

from dgform.sim.device import f64_2, f64_4, i32_2

FAR = 1e30
_HALF_FAR = 0.5 * FAR


_SCRATCH_ELEMENTS = 1 << 20
"""Line elements one launch works on at most (the envelopes' scratch is about 20 bytes each)."""


@ti.func
def _index(line, q, n, axis: ti.template()):
    """Grid (local to the launch) and node of element q of a line along ``axis`` (the line indexes
    the grid and the other two axes)."""
    g, i, j = line // (n * n), (line // n) % n, line % n
    node = ti.Vector([i, j, q])
    if ti.static(axis == 0):
        node = ti.Vector([q, i, j])
    elif ti.static(axis == 1):
        node = ti.Vector([i, q, j])
    return g, node


@ti.func
def _value(src: ti.template(), g0, line, q, n, axis: ti.template(), sources: ti.template()):
    """The pass's input at q: 0 at a source node (mass > 0) on the first pass, else the squared
    distance the previous pass left (FAR: none yet)."""
    g, I = _index(line, q, n, axis)
    f = src[g0 + g, I[0], I[1], I[2]]
    if ti.static(sources):
        f = ti.select(f > 0, 0.0, FAR)
    return f


@ti.kernel
def _pass(src: f64_4, gs: ti.i32, dst: f64_4, gd: ti.i32, count: ti.i32, axis: ti.template(),
          sources: ti.template(), last: ti.template(), cell: ti.f64, roots: i32_2, values: f64_2, bounds: f64_2):
    """One axis of ``count`` grids: dst[gd + g] = min over q of (src[gs + g](q) + (x - q)^2) along
    every line (in place when src is dst: a line's values are all read before any is written); on
    the ``last`` pass the square root times ``cell`` (the distance in sim units)."""
    n = src.shape[1]
    for line in range(count * n * n):
        k = -1  # the envelope: parabola i rooted at roots[line, i] (value there values[line, i])
        for q in range(n):  # is the lowest for x in [bounds[line, i], bounds[line, i + 1]]
            fq = _value(src, gs, line, q, n, axis, sources)
            if fq < _HALF_FAR:
                s = ti.cast(-FAR, ti.f64)  # f64: the default float is f32
                while k >= 0:
                    p, fp = roots[line, k], values[line, k]
                    s = ((fq + q * q) - (fp + p * p)) / ti.cast(2 * (q - p), ti.f64)
                    if s > bounds[line, k]:
                        break
                    k -= 1
                    s = -FAR
                k += 1
                roots[line, k], values[line, k] = q, fq
                bounds[line, k], bounds[line, k + 1] = s, FAR
        j = 0
        for x in range(n):
            d = ti.cast(FAR, ti.f64)
            if k >= 0:
                while bounds[line, j + 1] < x:
                    j += 1
                p = roots[line, j]
                d = ti.cast((x - p) * (x - p), ti.f64) + values[line, j]
                if ti.static(last):
                    d = ti.sqrt(d) * cell
            g, I = _index(line, x, n, axis)
            dst[gd + g, I[0], I[1], I[2]] = d


class Scratch:
    """The envelopes of every line of ``grids`` grids at once, and their squared distances between passes."""

    def __init__(self, n: int):
        self.grids = max(1, _SCRATCH_ELEMENTS // n ** 3)
        lines = self.grids * n * n
        self.roots = ti.ndarray(ti.i32, shape=(lines, n))
        self.values = ti.ndarray(ti.f64, shape=(lines, n))
        self.bounds = ti.ndarray(ti.f64, shape=(lines, n + 1))
        self.between = ti.ndarray(ti.f64, shape=(self.grids, n, n, n))


@lru_cache(maxsize=4)
def _scratch(n: int) -> Scratch:
    return Scratch(n)


def distance_fields(mass: ti.Ndarray, sdf: ti.Ndarray, cell: float, scratch: Scratch | None = None) -> None:
    """``sdf[g]`` = Euclidean distance (``cell`` per node) from every node of grid g to its nearest
    node with ``mass[g] > 0``, for every grid of ``mass`` [G, n, n, n] (f64 ndarrays on the arch);
    as many grids per launch as the scratch holds."""
    if scratch is None:  # kept: the same grid size comes every episode
        scratch = _scratch(mass.shape[1])
    between, G = scratch.between, mass.shape[0]
    for g0 in range(0, G, scratch.grids):
        count = min(scratch.grids, G - g0)
        for src, gs, dst, gd, axis in ((mass, g0, between, 0, 2), (between, 0, between, 0, 1), (between, 0, sdf, g0, 0)):
            _pass(src, gs, dst, gd, count, axis, src is mass, dst is sdf, cell, scratch.roots, scratch.values,
                  scratch.bounds)

"""What the kernels outside the solver (render, metrics) share: the solver's particle positions as a
Taichi ndarray on the solver's arch, their argument types, the CPU's parallel-loop size and how a pass
splits its rows into work items (``chunk_of``).

The render and metric kernels take ndarrays, so they compile once for every batch size and solver
(a kernel over a field compiles once per field). ``positions`` copies ``solver.x`` into a cached
ndarray of the same shape with one kernel launch on the device: the particles never visit the host.
"""


import weakref

import taichi as ti

CPU_MIN_ITEMS = 1024
"""Taichi on the CPU runs parallel loops shorter than this on one thread: work is split to reach it."""

vec3d = ti.types.vector(3, ti.f64)
vec3_2 = ti.types.ndarray(dtype=ti.math.vec3, ndim=2)
f32_2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
f32_3 = ti.types.ndarray(dtype=ti.f32, ndim=3)
f64_1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
f64_2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
f64_3 = ti.types.ndarray(dtype=ti.f64, ndim=3)
f64_4 = ti.types.ndarray(dtype=ti.f64, ndim=4)
i32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
i32_3 = ti.types.ndarray(dtype=ti.i32, ndim=3)

@ti.func
def chunk_of(t, spread, n, serial: ti.template()):
    """Work item t of a pass over ``spread`` chunks of each row's (env's or frame's) n items: its row
    and item range [lo, hi). ``serial``: the row's first item takes all n (one thread owns the row,
    so it may write the row's outputs without atomics), the others none."""
    row, c = t // spread, t % spread
    chunk = (n + spread - 1) // spread
    lo, hi = c * chunk, ti.min(n, (c + 1) * chunk)
    if ti.static(serial):
        lo, hi = 0, 0
        if c == 0:
            hi = n
    return row, lo, hi


_BUFFERS: "weakref.WeakKeyDictionary[object, ti.Ndarray]" = weakref.WeakKeyDictionary()


@ti.kernel
def _copy(x: ti.template(), out: vec3_2):
    for e, p in x:
        out[e, p] = x[e, p]


def positions(solver) -> ti.Ndarray:
    """[B, N] vec3 f32 ndarray of the solver's positions (sim units), refreshed on every call.

    The returned buffer belongs to the solver and is overwritten by the next call.
    """
    buf = _BUFFERS.get(solver)
    if buf is None:
        buf = _BUFFERS[solver] = ti.ndarray(ti.math.vec3, shape=(solver.B, solver.N))
    _copy(solver.x, buf)
    return buf

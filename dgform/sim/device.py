"""The solver's particle positions as a Taichi ndarray on the solver's arch, for kernels outside it.

The render and metric kernels take ndarrays, so they compile once for every batch size and solver
(a kernel over a field compiles once per field). ``positions`` copies ``solver.x`` into a cached
ndarray of the same shape with one kernel launch on the device: the particles never visit the host.
"""


import weakref

import taichi as ti

_BUFFERS: "weakref.WeakKeyDictionary[object, ti.Ndarray]" = weakref.WeakKeyDictionary()


@ti.kernel
def _copy(x: ti.template(), out: ti.types.ndarray(dtype=ti.math.vec3, ndim=2)):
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

"""Whole-state copies between envs on the simulator's device: what a sampling planner branches with.

An env's state is its particles' x, v, C, F and fault flag (solver fields, on the device) plus its
pin and counters (host side, a few numbers). ``copy_envs`` copies env ``src`` of one ``DoughEnv`` to
any set of envs of the same or another ``DoughEnv`` of the same particle count in one kernel launch;
``Snapshot`` keeps a whole batch aside and puts it back. The particles never visit the host. The
grid needs no copy: both solver drivers leave it zero between steps.

A copied env then steps exactly as its source does (bit for bit): each env's substeps read only its
own particles, grid and pin.
"""

import numpy as np
import taichi as ti

from dgform.core.errors import InputError


@ti.data_oriented
class _Fields:
    """Particle state of B envs, the solver's layout (a snapshot's storage)."""

    def __init__(self, B: int, N: int):
        self.B, self.N = B, N
        self.x = ti.Vector.field(3, ti.f32, shape=(B, N))
        self.v = ti.Vector.field(3, ti.f32, shape=(B, N))
        self.C = ti.Matrix.field(3, 3, ti.f32, shape=(B, N))
        self.F = ti.Matrix.field(3, 3, ti.f32, shape=(B, N))
        self.fault = ti.field(ti.i32, shape=B)


@ti.kernel
def _copy(src: ti.template(), dst: ti.template(), pairs: ti.types.ndarray(dtype=ti.i32, ndim=2)):
    """dst env pairs[k, 1] <- src env pairs[k, 0], for every k."""
    for k, p in ti.ndrange(pairs.shape[0], src.x.shape[1]):
        s, d = pairs[k, 0], pairs[k, 1]
        dst.x[d, p] = src.x[s, p]
        dst.v[d, p] = src.v[s, p]
        dst.C[d, p] = src.C[s, p]
        dst.F[d, p] = src.F[s, p]
        if p == 0:
            dst.fault[d] = src.fault[s]


_HOST = ("steps_since_reset", "scene_seeds", "_scene_pin_start")
"""Per-env host arrays of ``DoughEnv`` that belong to the state."""


def _pairs(src_ids, dst_ids, n_src: int, n_dst: int) -> np.ndarray:
    s = np.atleast_1d(np.asarray(src_ids, dtype=np.int64))
    d = np.atleast_1d(np.asarray(dst_ids, dtype=np.int64))
    if s.size == 1 and d.size > 1:
        s = np.repeat(s, d.size)
    if s.shape != d.shape or (s.size and (s.min() < 0 or s.max() >= n_src or d.min() < 0 or d.max() >= n_dst)):
        raise InputError("copy_envs", "env ids", f"need one source per destination within [0, {n_src}) and "
                         f"[0, {n_dst}), got {s.tolist()} -> {d.tolist()}")
    return np.ascontiguousarray(np.stack([s, d], axis=1), dtype=np.int32)


def _copy_pins(src, dst, pairs: np.ndarray) -> None:
    s, d = pairs[:, 0], pairs[:, 1]
    for name in ("centre", "yaw", "roll"):
        getattr(dst.pin, name)[d] = getattr(src.pin, name)[s]
    for name in _HOST:
        getattr(dst, name)[d] = getattr(src, name)[s]
    for i, j in zip(s, d):
        dst.scenes[j] = src.scenes[i]


def copy_envs(src, src_ids, dst, dst_ids) -> None:
    """Copy envs ``src_ids`` of DoughEnv ``src`` onto envs ``dst_ids`` of ``dst`` (one source id is
    copied to every destination). Both must simulate the same particle count and grid."""
    if (src.cfg.n_particles, src.cfg.n_grid) != (dst.cfg.n_particles, dst.cfg.n_grid):
        raise InputError("copy_envs", "envs", "source and destination simulate different particle counts or grids")
    pairs = _pairs(src_ids, dst_ids, src.n_envs, dst.n_envs)
    if pairs.size:
        _copy(src.solver, dst.solver, pairs)
        _copy_pins(src, dst, pairs)


class Snapshot:
    """A batch's whole state kept aside on the device; ``restore`` puts it back (all or some envs)."""

    def __init__(self, env):
        self.env = env
        self.fields = _Fields(env.n_envs, env.cfg.n_particles)
        self._all = _pairs(np.arange(env.n_envs), np.arange(env.n_envs), env.n_envs, env.n_envs)
        self.take()

    def take(self) -> None:
        env = self.env
        _copy(env.solver, self.fields, self._all)
        self.pin = (env.pin.centre.copy(), env.pin.yaw.copy(), env.pin.roll.copy())
        self.host = {name: getattr(env, name).copy() for name in _HOST}
        self.scenes = list(env.scenes)

    def restore(self, env_ids=None) -> None:
        env = self.env
        ids = np.arange(env.n_envs) if env_ids is None else np.atleast_1d(np.asarray(env_ids, dtype=np.int64))
        pairs = _pairs(ids, ids, env.n_envs, env.n_envs)
        _copy(self.fields, env.solver, pairs)
        for name, value in zip(("centre", "yaw", "roll"), self.pin):
            getattr(env.pin, name)[ids] = value[ids]
        for name, value in self.host.items():
            getattr(env, name)[ids] = value[ids]
        for i in ids:
            env.scenes[i] = self.scenes[i]

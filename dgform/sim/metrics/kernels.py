"""Taichi kernels of the task metrics, on the simulator's arch: per-env sums the host combines.

Two launches per call, both batched over envs. ``_particles`` scatters each particle's mass to the
grid (the B-spline of ``gridmass.grid_mass``), and takes the nearest pin gap, the top height and the
footprint columns. ``_nodes`` reduces the grid against the goal (|m - m*|, m sdf*, m m*, sums,
maxima, occupancy counts) and zeroes the grid and columns behind it for the next call.

Both loop over ``B * spread`` work items, each a serial run over one chunk of its env's particles or
nodes, so that sums stay in registers and only one atomic per item reaches memory, and so that the
CPU backend, which runs loops under 1024 iterations on one thread, uses every core. On the CPU with
the solver's ``env_serial`` kernel one item owns each env's grid and scatters without atomics, in
particle order, as NumPy's ``bincount`` does. All sums are f64, as in NumPy.

The goals' targets are made on the device, once per set of goals (cached by identity while the same
goals are asked for, every step of an episode): their mass is scattered from their particles by the
same kernel, so that a state equal to a goal scores a density of exactly zero, as ``evaluate_numpy``
does, and their distance fields come from it by ``edt_kernels``, the same as ``Goal.sdf``.
"""

import math
import threading
import weakref
from typing import NamedTuple

import numpy as np
import taichi as ti

from dgform.sim.metrics import edt_kernels
from dgform.sim.metrics.shape_score import ShapeScoreConfig, goal_solids
from dgform.sim.device import (
    CPU_MIN_ITEMS,
    chunk_of,
    f64_1,
    f64_2,
    f64_3,
    f64_4,
    i32_2,
    i32_3,
    positions,
    vec3_2,
    vec3d,
)

_FAR = 1e30
_GPU_CHUNK = 64
"""Particles or nodes per work item on a GPU."""
N_NODE_STATS = 8  # density, sdf, sum m m*, sum m, max m, occupied in both, occupied in either, columns
N_PARTICLE_STATS = 2  # nearest pin gap (sim units), top height (m)

@ti.kernel
def _particles(x: vec3_2, p_mass: f64_1, serial: ti.template(),
               spread: ti.i32, offset: vec3d, scale: ti.f64, centre: f64_2, axis: f64_2, radius: ti.f64,
               half_length: ti.f64, cell: ti.f64, mass: f64_4, cols: i32_3, stats: f64_2, box: i32_2):
    n = mass.shape[1]
    for t in range(x.shape[0] * spread):
        e, lo, hi = chunk_of(t, spread, x.shape[1], serial)
        gap = ti.cast(_FAR, ti.f64)
        top = -ti.cast(_FAR, ti.f64)
        ce = ti.Vector([centre[e, 0], centre[e, 1], centre[e, 2]])
        ax = ti.Vector([axis[e, 0], axis[e, 1], axis[e, 2]])
        lo_node = ti.Vector([n, n, n])
        hi_node = ti.Vector([-1, -1, -1])
        for p in range(lo, hi):
            xs = ti.cast(x[e, p], ti.f64)
            gx = xs * n
            base = ti.cast(ti.floor(gx - 0.5), ti.i32)
            fx = gx - ti.cast(base, ti.f64)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
            if (base >= 0).all() and (base <= n - 3).all():
                lo_node = ti.min(lo_node, base)
                hi_node = ti.max(hi_node, base + 2)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    m = w[i][0] * w[j][1] * w[k][2] * p_mass[e]
                    I = (e, base[0] + i, base[1] + j, base[2] + k)
                    if ti.static(serial):
                        mass[I] = mass[I] + m
                    else:
                        mass[I] += m
            q = ti.cast(ti.cast((xs - offset) * scale, ti.f32), ti.f64)  # board frame, as env.particles()
            rel = q - ce
            s = ti.math.clamp(rel.dot(ax), -half_length, half_length)
            gap = ti.min(gap, (rel - s * ax).norm() - radius)
            top = ti.max(top, q[2])
            ci = ti.math.clamp(ti.cast(ti.floor(q[0] / cell), ti.i32) + n // 2, 0, n - 1)
            cj = ti.math.clamp(ti.cast(ti.floor(q[1] / cell), ti.i32) + n // 2, 0, n - 1)
            cols[e, ci, cj] = 1
        if hi > lo:
            ti.atomic_min(stats[e, 0], gap)
            ti.atomic_max(stats[e, 1], top)
            for a in ti.static(range(3)):
                ti.atomic_min(box[e, a], lo_node[a])
                ti.atomic_max(box[e, 3 + a], hi_node[a])


@ti.kernel
def _nodes(mass: f64_4, target: f64_4, sdf: f64_4, goal_of: ti.types.ndarray(dtype=ti.i32, ndim=1),
           cols: i32_3, threshold: ti.f64, spread: ti.i32, box: i32_2, goal_box: i32_2, stats: f64_3):
    """Over the box holding this env's and its goal's mass (nothing outside it adds to any sum);
    env e is scored against goal ``goal_of[e]`` of the stacked targets. Each work item writes its
    partial sums to its own row of ``stats`` [B, spread, 8]: the host adds them in a fixed order, so
    the metrics (and the rewards) repeat to the last bit, which atomic float adds would not."""
    for t in range(mass.shape[0] * spread):
        e, c = t // spread, t % spread
        g = goal_of[e]
        lo = ti.Vector([ti.min(box[e, a], goal_box[g, a]) for a in ti.static(range(3))])
        hi = ti.Vector([ti.max(box[e, 3 + a], goal_box[g, 3 + a]) for a in ti.static(range(3))])
        size = hi - lo + 1
        total = size[0] * size[1] * size[2]
        chunk = (total + spread - 1) // spread
        zero = ti.cast(0.0, ti.f64)
        dens, sd, mt, ms, mmax, both, either, area = zero, zero, zero, zero, zero, zero, zero, zero
        for f in range(c * chunk, ti.min(total, (c + 1) * chunk)):
            i, j, k = lo[0] + f // (size[1] * size[2]), lo[1] + (f // size[2]) % size[1], lo[2] + f % size[2]
            m, tm = mass[e, i, j, k], target[g, i, j, k]
            dens += ti.abs(m - tm)
            sd += m * sdf[g, i, j, k]
            mt += m * tm
            ms += m
            mmax = ti.max(mmax, m)
            occ, tocc = m >= threshold, tm >= threshold
            if occ and tocc:
                both += 1.0
            if occ or tocc:
                either += 1.0
            mass[e, i, j, k] = 0.0
            if k == lo[2]:
                area += ti.cast(cols[e, i, j], ti.f64)
                cols[e, i, j] = 0
        stats[e, c, 0] = dens
        stats[e, c, 1] = sd
        stats[e, c, 2] = mt
        stats[e, c, 3] = ms
        stats[e, c, 4] = mmax
        stats[e, c, 5] = both
        stats[e, c, 6] = either
        stats[e, c, 7] = area


class _Grids:
    """Per-solver scratch: the mass grid and footprint columns, zero between calls."""

    def __init__(self, B: int, n: int):
        self.mass = ti.ndarray(ti.f64, shape=(B, n, n, n))
        self.cols = ti.ndarray(ti.i32, shape=(B, n, n))
        self.dirty = True

    def clean(self) -> None:
        if self.dirty:
            self.mass.fill(0.0)
            self.cols.fill(0)
            self.dirty = False


_GRIDS: "weakref.WeakKeyDictionary[object, _Grids]" = weakref.WeakKeyDictionary()
_STACK: dict = {}
"""The last goal stack (its key holds goal ids, so it also keeps those goals alive while cached)."""
_STACK_BUFFERS: dict[tuple[int, int], tuple] = {}
"""The last stack's device arrays (mass, sdf, columns, box), for the next stack of the same size."""
_LOCK = threading.Lock()
"""One metric pass at a time: the scratch grids and the goal stack are shared."""


class GoalStack(NamedTuple):
    """The distinct goals of one call, stacked on the device, and which one each env is scored against."""

    mass: ti.Ndarray  # [G, n, n, n]
    sdf: ti.Ndarray  # [G, n, n, n]
    box: ti.Ndarray  # [G, 6] i32
    goal_of: ti.Ndarray  # [B] i32
    total: np.ndarray  # [B] target mass sum per env
    peak: np.ndarray  # [B] target mass maximum per env



def _grids(solver) -> _Grids:
    g = _GRIDS.get(solver)
    if g is None:
        g = _GRIDS[solver] = _Grids(solver.B, solver.n)
    g.clean()
    return g


def _spread(arch: str, rows: int, per_row: int) -> int:
    """Work items per row (env or goal) of a pass over ``per_row`` particles or nodes."""
    if arch == "cpu":
        return max(1, math.ceil(CPU_MIN_ITEMS / rows))
    return max(1, math.ceil(per_row / _GPU_CHUNK))


def _run_particles(x, p_mass: np.ndarray, solver, centre: np.ndarray, yaw: np.ndarray, mass: ti.Ndarray,
                   cols: ti.Ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scatter positions ``x`` [B, N] (sim units) of particles of mass ``p_mass`` [B] onto ``mass``;
    returns the per-particle stats [B, 2] (nearest gap to the pins at ``centre``, ``yaw``, in sim
    units; top height) and the box of nodes each row's mass reached [B, 6]."""
    from dgform.sim.pin import pin_axis
    from dgform.sim.units import sim_offset

    cfg = solver.cfg
    B = len(centre)
    stats = np.empty((B, N_PARTICLE_STATS))
    stats[:, 0], stats[:, 1] = _FAR, -_FAR
    box = np.empty((B, 6), np.int32)
    box[:, :3], box[:, 3:] = cfg.n_grid, -1
    _particles(x, np.ascontiguousarray(p_mass, dtype=np.float64), solver.serial, _spread(cfg.arch, B, x.shape[1]),
               ti.Vector(sim_offset(cfg).tolist(), ti.f64), float(cfg.m_per_unit),
               np.ascontiguousarray(centre, dtype=np.float64), np.ascontiguousarray(pin_axis(yaw)),
               float(cfg.pin.radius_m), float(cfg.pin.half_length_m), float(cfg.dx * cfg.m_per_unit),
               mass, cols, stats, box)
    stats[:, 0] /= cfg.m_per_unit
    return stats, box


def goal_stack(goals, env) -> GoalStack:
    """The goals of every env on the device (one goal for all, or one per env), cached while the
    same goals are asked for again (every step of an episode)."""
    goals = list(goals) if isinstance(goals, (list, tuple)) else [goals] * env.n_envs
    key = (tuple(id(g) for g in goals), bool(env.solver.serial))
    if _STACK.get("key") != key:
        distinct = list({id(g): g for g in goals}.values())
        where = {id(g): i for i, g in enumerate(distinct)}
        goal_of = np.array([where[id(g)] for g in goals], np.int32)
        _STACK.clear()
        _STACK.update(key=key, goals=goals, stack=_make_stack(distinct, goal_of, env))
    return _STACK["stack"]


def _make_stack(goals: list, goal_of: np.ndarray, env) -> GoalStack:
    """The distinct goals' targets, made on the device: the grid mass scattered from their particles
    by the env's own kernel (so a state equal to a goal matches it bit for bit; NumPy's
    ``goal.grid_mass`` agrees to rounding) and the distance fields from it (``edt_kernels``, equal
    to ``goal.sdf``). Only per-goal sums, maxima and boxes come to the host."""
    from dgform.sim.units import to_sim

    cfg, G = env.cfg, len(goals)
    n = cfg.n_grid
    x = np.ascontiguousarray(np.stack([to_sim(g.particles, cfg) for g in goals]), dtype=np.float32)
    if (G, n) not in _STACK_BUFFERS:  # reused by the next stack of as many goals (the next episode's)
        _STACK_BUFFERS.clear()
        _STACK_BUFFERS[G, n] = (ti.ndarray(ti.f64, shape=(G, n, n, n)), ti.ndarray(ti.f64, shape=(G, n, n, n)),
                                ti.ndarray(ti.i32, shape=(G, n, n)), ti.ndarray(ti.i32, shape=(G, 6)))
    mass, sdf, cols, box = _STACK_BUFFERS[G, n]
    mass.fill(0.0)
    cols.fill(0)
    _, reached = _run_particles(x, np.array([g.p_mass for g in goals]), env.solver, np.zeros((G, 3)), np.zeros(G),
                                mass, cols)
    edt_kernels.distance_fields(mass, sdf, cfg.dx)
    spread = _spread(cfg.arch, G, n ** 3)
    partial = np.zeros((G, spread, 2))
    _grid_sums(mass, spread, partial)
    box.from_numpy(reached)
    dev_goal_of = ti.ndarray(ti.i32, shape=goal_of.shape)
    dev_goal_of.from_numpy(goal_of)
    totals, peaks = partial[:, :, 0].sum(axis=1), partial[:, :, 1].max(axis=1)
    return GoalStack(mass, sdf, box, dev_goal_of, total=totals[goal_of], peak=peaks[goal_of])


@ti.kernel
def _grid_sums(mass: f64_4, spread: ti.i32, partial: f64_3):
    """Per grid g and chunk c of its nodes: partial[g, c] = (sum, maximum) of the mass (the host
    adds the chunks in a fixed order)."""
    n = mass.shape[1]
    nodes = n * n * n
    chunk = (nodes + spread - 1) // spread
    for t in range(mass.shape[0] * spread):
        g, c = t // spread, t % spread
        total, peak = ti.cast(0.0, ti.f64), ti.cast(0.0, ti.f64)
        for f in range(c * chunk, ti.min(nodes, (c + 1) * chunk)):
            m = mass[g, f // (n * n), (f // n) % n, f % n]
            total += m
            peak = ti.max(peak, m)
        partial[g, c, 0] = total
        partial[g, c, 1] = peak


def _scatter(env, grids: _Grids) -> tuple[np.ndarray, np.ndarray]:
    centre, yaw = env.pin_pose()
    grids.dirty = True
    return _run_particles(positions(env.solver), np.full(env.n_envs, env.particle_mass), env.solver, centre, yaw,
                          grids.mass, grids.cols)


def env_stats(env, goals, threshold: float) -> tuple[np.ndarray, np.ndarray, GoalStack]:
    """Per-env sums for ``metrics.evaluate``: node stats [B, 8], particle stats [B, 2], and the goals."""
    with _LOCK:
        g = goal_stack(goals, env)
        grids = _grids(env.solver)
        pstats, box = _scatter(env, grids)
        spread = _spread(env.cfg.arch, env.n_envs, env.cfg.n_grid ** 3)
        partial = np.zeros((env.n_envs, spread, N_NODE_STATS))
        _nodes(grids.mass, g.mass, g.sdf, g.goal_of, grids.cols, float(threshold), spread, box, g.box, partial)
        grids.dirty = False
    nstats = partial.sum(axis=1)
    nstats[:, 4] = partial[:, :, 4].max(axis=1)
    return nstats, pstats, g


def grid_mass(env) -> np.ndarray:
    """The envs' grid mass [B, n, n, n] (float64, sim units) from the kernels, copied to the host."""
    with _LOCK:
        grids = _grids(env.solver)
        _scatter(env, grids)
        out = grids.mass.to_numpy()
        grids.clean()
    return out


@ti.kernel
def _inside(x: vec3_2, solids: f64_2, offset_x: ti.f64, offset_y: ti.f64, offset_z: ti.f64, scale: ti.f64,
            tol: ti.f64, spread: ti.i32, partial: f64_2):
    """partial[e, c]: particles of chunk c of env e inside env e's goal solid (``solids`` [B, 7]);
    partial[e, spread + c]: those inside its outline at any height."""
    for t in range(x.shape[0] * spread):
        e, lo, hi = chunk_of(t, spread, x.shape[1], False)
        cx, cy, a, b = solids[e, 0], solids[e, 1], solids[e, 2], solids[e, 3]
        co, si, h = solids[e, 4], solids[e, 5], solids[e, 6]
        count, outline = ti.cast(0.0, ti.f64), ti.cast(0.0, ti.f64)
        for p in range(lo, hi):
            xs = ti.cast(x[e, p], ti.f64)  # to the board frame in f64, then f32, as env.particles() does
            q = ti.cast(ti.cast((xs - ti.Vector([offset_x, offset_y, offset_z])) * scale, ti.f32), ti.f64)
            px, py, pz = q[0] - cx, q[1] - cy, q[2]
            u, v = co * px + si * py, -si * px + co * py
            ua, vb = u / (a + tol), v / (b + tol)
            if ua * ua + vb * vb <= 1.0:
                outline += 1.0
                if pz <= h + tol:
                    count += 1.0
        partial[e, t % spread] = count
        partial[e, spread + t % spread] = outline


def inside_fraction(env, goals, cfg: ShapeScoreConfig = ShapeScoreConfig()) -> tuple[np.ndarray, np.ndarray]:
    """[B] share of each env's particles inside its goal solid (``dgform.sim.metrics.shape_score``), and
    [B] the share inside its outline at any height, on the simulator's arch; equal to
    ``shape_score.inside_fraction_numpy``."""
    from dgform.sim.units import sim_offset

    B, N = env.n_envs, env.cfg.n_particles
    spread = max(1, math.ceil(CPU_MIN_ITEMS / B)) if env.cfg.arch == "cpu" else max(1, math.ceil(N / 64))
    partial = np.zeros((B, 2 * spread))
    off = sim_offset(env.cfg)
    _inside(positions(env.solver), np.ascontiguousarray(goal_solids(goals)), float(off[0]), float(off[1]),
            float(off[2]), float(env.cfg.m_per_unit), float(cfg.tolerance_m), spread, partial)
    return partial[:, :spread].sum(axis=1) / N, partial[:, spread:].sum(axis=1) / N

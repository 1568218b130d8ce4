"""Differentiable MLS-MPM for one dough env: the task loss at the end of a horizon and its gradient
with respect to the open-loop low-level actions (roll, yaw, height) of every step.

Physics: the same per-particle and per-node functions as ``dgform.sim.mpm.solver`` (``material_series``,
``material_svd``, ``kirchhoff``, ``stencil``, ``node_velocity``), in float64 by default, with one
thread per particle / node and atomic adds, as the solver's ``parallel`` driver. Reverse mode is
Taichi's autodiff, each kernel's adjoint called by hand (``kernel.grad``) in reverse order, except
the return mapping's, which is written by hand (``material_adjoint``: Taichi's took 3.0 of a quick
substep's 8 ms backward and cannot be compiled with its optimiser).

Memory: the per-substep state x[f], v[f], C[f], F[f] (f = 0..substeps) and grid of one env step and
their adjoints, plus the state at every step boundary (H + 1 checkpoints). The backward pass walks
the steps from the last: it reloads a step's starting checkpoint, runs that step forward again to
refill its substeps and their grids, and then runs the substeps' adjoints backwards. So memory grows
with H only by one state per step, and the backward pass costs one extra forward pass
(``benchmark_backward``). Keeping a grid per substep (quick: 10 x 3.7 MB, paper: 19 x 29.4 MB, with
adjoints) instead of recomputing each one before its adjoint, as PlasticineLab does, saves the
scatter a second time: 1.4 ms of a quick substep.

Not differentiated: the large-stretch branch of the return mapping (``ti.svd``, taken when det F <=
0.5 or |S - I| >= 0.1, a small share of the particles: see ``svd_share``). Its input is read through
a field without an adjoint, so those particles' elastic F and stress count as constants in the
backward pass (a stop-gradient); the forward values are those of the solver. Everywhere else the
gradient is exact to rounding (square roots are kept off zero in the adjoint, see ``mpm._sqrt``).

The pin: ``pin_schedule`` maps actions to each step's pin motion in torch, as ``pin.move_pin`` does
(per-step limits, yaw about the step's mid-yaw, roll without slip). The workspace and board clamps
are applied in the forward pass and passed straight through in the backward pass (their gradient is
taken as 1), so a pin held at a clamp still gets a gradient toward the inside.

Loss (``metrics.LossWeights``): 10 sum |m - m*| + 10 sum m sdf* + (min_p max(sdf_pin(x_p), 0))^2 on
the grid mass of the final state, as ``metrics.evaluate`` computes it.
"""


import contextlib
import json
import sys
import time

import numpy as np
import taichi as ti

from dgform.sim.config import SimConfig
from dgform.sim.metrics.scores import LossWeights
from dgform.sim.mpm.material_adjoint import material_vjp
from dgform.sim.mpm.solver import (
    PIN_FIELDS,
    _pool_key,
    set_physics_constants,
    in_grid,
    kirchhoff,
    material_series,
    material_svd,
    node_velocity,
    stencil,
)
from dgform.sim.units import sim_offset

_FAR = 1e30
# _svd_prep's test, with a margin below the series path's own limits (det > 0.5, |S - I| < 0.1).
_SVD_DET = 0.55
_SVD_STRETCH = 0.09
_REALS = {"f64": ti.f64, "f32": ti.f32}


@contextlib.contextmanager
def _cfg_optimisation(on: bool):
    """Kernels first launched inside compile with Taichi's CFG optimisation ``on`` or off; the setting
    is restored on exit, so other kernels compile as before.

    Off for most kernels here: its store-to-load forwarding is quadratic in a block's length and took
    many minutes on Taichi's adjoint of the return mapping (LLVM still optimises the code). On for the
    scatter's and the gather's adjoints: without the forwarding every local variable of an adjoint
    that a product reads becomes an autodiff stack, which made the G2P adjoint 2.5x slower (2.48 vs
    0.97 ms per quick substep) for a compile of 35 s; the gradient is the same to rounding
    (``tests/test_mpm_diff.py`` checks it against central differences)."""
    cfg = ti.lang.impl.current_cfg()
    old = cfg.advanced_optimization
    cfg.advanced_optimization = on
    try:
        yield
    finally:
        cfg.advanced_optimization = old


def pin_schedule(actions, centre_m: np.ndarray, yaw: float, cfg: SimConfig):
    """Each step's pin parameters [H, PIN_FIELDS] (torch, the layout of ``MPMSolver.pin``, sim units)
    for low-level actions [H, 3] (torch, in [-1, 1]) from the pin at ``centre_m`` (board frame) and
    ``yaw``; also the final centre (m) and yaw. Differentiable; clamps are straight-through."""
    import torch

    pc, S, mpu = cfg.pin, cfg.substeps, cfg.m_per_unit
    a = actions
    dt = a.dtype
    c = torch.as_tensor(np.asarray(centre_m, np.float64), dtype=dt)
    y = torch.as_tensor(float(yaw), dtype=dt)
    off = torch.as_tensor(sim_offset(cfg), dtype=dt)
    lo = torch.tensor([-pc.workspace_half_m, -pc.workspace_half_m, pc.radius_m], dtype=dt)
    hi = torch.tensor([pc.workspace_half_m, pc.workspace_half_m, pc.max_height_m], dtype=dt)
    zero = torch.zeros((), dtype=dt)
    rows = []
    for t in range(a.shape[0]):
        d_yaw = a[t, 1] * pc.max_yaw
        ym = y + 0.5 * d_yaw
        direction = torch.stack([-torch.sin(ym), torch.cos(ym), zero])
        want = c + direction * (a[t, 0] * pc.max_roll * pc.radius_m)
        want = want + torch.stack([zero, zero, a[t, 2] * pc.max_dz_m])
        new = want + (torch.clamp(want, lo, hi) - want).detach()
        d_c = new - c
        d_roll = (d_c * direction).sum() / pc.radius_m
        rows.append(torch.cat([c / mpu + off, y[None], d_c / mpu / S, (d_yaw / S)[None], (d_roll / S)[None]]))
        c, y = new, y + d_yaw
    return torch.stack(rows), c, y


@ti.data_oriented
class DiffMPM:
    """One env's differentiable rollout of up to ``horizon`` steps (see the module docstring)."""

    def __init__(self, cfg: SimConfig, horizon: int, precision: str = "f64",
                 weights: LossWeights = LossWeights()):
        if precision not in _REALS:
            raise ValueError(f"precision must be one of {sorted(_REALS)}, got {precision!r}")
        self.cfg, self.H, self.precision, self.weights = cfg, int(horizon), precision, weights
        # Constants read by the shared physics functions of dgform.sim.mpm.solver (same names as MPMSolver's).
        self.real, self.ad = _REALS[precision], True
        self.N, self.n, self.S = cfg.n_particles, cfg.n_grid, cfg.substeps
        set_physics_constants(self, cfg)

        real, S, N, n, H = self.real, self.S, self.N, self.n, self.H
        self.x = ti.Vector.field(3, real, shape=(S + 1, N), needs_grad=True)
        self.v = ti.Vector.field(3, real, shape=(S + 1, N), needs_grad=True)
        self.C = ti.Matrix.field(3, 3, real, shape=(S + 1, N), needs_grad=True)
        self.F = ti.Matrix.field(3, 3, real, shape=(S + 1, N), needs_grad=True)
        self.stress = ti.Matrix.field(3, 3, real, shape=(S, N), needs_grad=True)
        # one grid per substep: the backward pass reads the grids the step's forward pass left
        self.grid_v_in = ti.Vector.field(3, real, shape=(S, n, n, n), needs_grad=True)  # momentum
        self.grid_m = ti.field(real, shape=(S, n, n, n), needs_grad=True)
        self.grid_v_out = ti.Vector.field(3, real, shape=(S, n, n, n), needs_grad=True)
        self.pin = ti.Vector.field(PIN_FIELDS, real, shape=H, needs_grad=True)
        self.ck_x = ti.Vector.field(3, real, shape=(H + 1, N))
        self.ck_v = ti.Vector.field(3, real, shape=(H + 1, N))
        self.ck_C = ti.Matrix.field(3, 3, real, shape=(H + 1, N))
        self.ck_F = ti.Matrix.field(3, 3, real, shape=(H + 1, N))
        self.mass = ti.field(real, shape=(n, n, n), needs_grad=True)
        self.target_m = ti.field(real, shape=(n, n, n))
        self.target_sdf = ti.field(real, shape=(n, n, n))
        self.loss = ti.field(real, shape=(), needs_grad=True)
        self.svd_Fe = ti.Matrix.field(3, 3, real, shape=N)  # no adjoints: the svd path's stop-gradient
        self.svd_R = ti.Matrix.field(3, 3, real, shape=N)
        self.svd_flag = ti.field(ti.i32, shape=N)
        self.n_svd_missed = ti.field(ti.i32, shape=())
        self.gaps = ti.field(real, shape=N)
        self.min_gap = ti.field(real, shape=())
        self.nearest = ti.field(ti.i32, shape=())
        self.p_mass = ti.field(real, shape=())
        self.p_vol = ti.field(real, shape=())
        self.fault = ti.field(ti.i32, shape=())
        self.n_svd = ti.field(ti.i32, shape=())
        self.pin_centre = np.zeros(3)  # start pose of the horizon, board frame (host: 4 numbers)
        self.pin_yaw = 0.0
        self.svd_particle_substeps = 0
        self.particle_substeps = 0
        self.svd_missed = 0
        self.end_centre, self.end_yaw = self.pin_centre, 0.0  # the pin after the last pass's actions

    # ------------------------------------------------------------------ memory
    def memory_mb(self, steps: int | None = None) -> float:
        """Bytes of the fields a horizon of ``steps`` (default: this rollout's capacity) needs, primal
        and adjoint, MB per env (only the checkpoints and pin parameters grow with the horizon)."""
        b = 8 if self.precision == "f64" else 4
        S1, N, n3, H = self.S + 1, self.N, self.n ** 3, self.H if steps is None else int(steps)
        frames = S1 * N * (3 + 3 + 9 + 9) * 2 + self.S * N * 9 * 2  # state and stress, with adjoints
        grid = self.S * n3 * (3 + 1 + 3) * 2 + n3 * 2 + n3 * 2  # grids + adjoints, mass + adjoint, targets
        ckpt = (H + 1) * N * 24
        other = H * PIN_FIELDS * 2 + N * (9 + 9 + 1 + 1)
        return (frames + grid + ckpt + other) * b / 1e6

    # ------------------------------------------------------------------ set-up (device copies)
    @_cfg_optimisation(False)
    def set_start(self, env, env_id: int) -> None:
        """Start state: env ``env_id``'s solver fields copied on the device, and its pin pose."""
        s = env.solver
        self._load_env(s.x, s.v, s.C, s.F, s.p_mass, s.p_vol, int(env_id))
        centre, yaw = env.pin_pose()
        self.pin_centre, self.pin_yaw = centre[env_id].astype(np.float64), float(yaw[env_id])

    @ti.kernel
    def _load_env(self, xs: ti.template(), vs: ti.template(), Cs: ti.template(), Fs: ti.template(),
                  pm: ti.template(), pv: ti.template(), e: ti.i32):
        for p in range(self.N):
            self.ck_x[0, p] = ti.cast(xs[e, p], self.real)
            self.ck_v[0, p] = ti.cast(vs[e, p], self.real)
            self.ck_C[0, p] = ti.cast(Cs[e, p], self.real)
            self.ck_F[0, p] = ti.cast(Fs[e, p], self.real)
        self.p_mass[None] = ti.cast(pm[e], self.real)
        self.p_vol[None] = ti.cast(pv[e], self.real)

    @_cfg_optimisation(False)
    def set_goal(self, goal) -> None:
        """The goal's target grid mass and distance field (once per goal, not per horizon)."""
        self.target_m.from_numpy(np.asarray(goal.grid_mass, dtype=_np(self.precision)))
        self.target_sdf.from_numpy(np.asarray(goal.sdf, dtype=_np(self.precision)))

    @_cfg_optimisation(False)
    def advance_start(self, steps: int, end_centre: np.ndarray, end_yaw: float) -> None:
        """Make the state after ``steps`` steps of the last forward pass the next horizon's start."""
        self._copy_ckpt(int(steps), 0)
        self.pin_centre, self.pin_yaw = np.asarray(end_centre, np.float64), float(end_yaw)

    @ti.kernel
    def _copy_ckpt(self, src: ti.i32, dst: ti.i32):
        for p in range(self.N):
            self.ck_x[dst, p] = self.ck_x[src, p]
            self.ck_v[dst, p] = self.ck_v[src, p]
            self.ck_C[dst, p] = self.ck_C[src, p]
            self.ck_F[dst, p] = self.ck_F[src, p]

    def final_positions(self, steps: int) -> np.ndarray:
        """[N, 3] positions (sim units) after ``steps`` steps of the last forward pass (host copy; checks)."""
        return self.ck_x.to_numpy()[steps]

    # ------------------------------------------------------------------ kernels: state
    @ti.kernel
    def _load(self, t: ti.i32):
        for p in range(self.N):
            self.x[0, p] = self.ck_x[t, p]
            self.v[0, p] = self.ck_v[t, p]
            self.C[0, p] = self.ck_C[t, p]
            self.F[0, p] = self.ck_F[t, p]

    @ti.kernel
    def _save(self, t: ti.i32):
        for p in range(self.N):
            self.ck_x[t, p] = self.x[self.S, p]
            self.ck_v[t, p] = self.v[self.S, p]
            self.ck_C[t, p] = self.C[self.S, p]
            self.ck_F[t, p] = self.F[self.S, p]

    @ti.kernel
    def _carry_grad(self):
        """The adjoint of a step's start becomes the adjoint of the previous step's end."""
        for p in range(self.N):
            self.x.grad[self.S, p] = self.x.grad[0, p]
            self.v.grad[self.S, p] = self.v.grad[0, p]
            self.C.grad[self.S, p] = self.C.grad[0, p]
            self.F.grad[self.S, p] = self.F.grad[0, p]
            for f in range(self.S):
                self.x.grad[f, p] = ti.Vector.zero(self.real, 3)
                self.v.grad[f, p] = ti.Vector.zero(self.real, 3)
                self.C.grad[f, p] = ti.Matrix.zero(self.real, 3, 3)
                self.F.grad[f, p] = ti.Matrix.zero(self.real, 3, 3)

    # ------------------------------------------------------------------ kernels: one substep
    @ti.kernel
    def _clear_grid(self, s: ti.i32):
        for i, j, k in ti.ndrange(self.n, self.n, self.n):
            self.grid_v_in[s, i, j, k] = ti.Vector.zero(self.real, 3)
            self.grid_m[s, i, j, k] = 0.0
            self.grid_v_out[s, i, j, k] = ti.Vector.zero(self.real, 3)
            self.grid_v_in.grad[s, i, j, k] = ti.Vector.zero(self.real, 3)
            self.grid_m.grad[s, i, j, k] = 0.0
            self.grid_v_out.grad[s, i, j, k] = ti.Vector.zero(self.real, 3)

    @ti.kernel
    def _svd_prep(self, f: ti.i32):
        """The svd path of the return mapping for every particle that may take it (never differentiated:
        Taichi has no adjoint for ti.svd). |F^T F - I| >= |S - I| for the stretch S, so a particle
        outside this test's margin takes the series path in ``_p2g``."""
        for p in range(self.N):
            I = ti.Matrix.identity(self.real, 3)
            Ft = (I + self.dt * self.C[f, p]) @ self.F[f, p]
            flag = 0
            if Ft.determinant() <= _SVD_DET or (Ft.transpose() @ Ft - I).norm_sqr() >= _SVD_STRETCH ** 2:
                Fe, R = material_svd(Ft, self)
                self.svd_Fe[p] = Fe
                self.svd_R[p] = R
                flag = 1
            self.svd_flag[p] = flag

    @ti.kernel
    def _material_k(self, f: ti.i32):
        """Return mapping of every particle: F[f + 1] and the Kirchhoff stress of substep f (its adjoint:
        ``_material_grad``)."""
        for p in range(self.N):
            Ft = (ti.Matrix.identity(self.real, 3) + self.dt * self.C[f, p]) @ self.F[f, p]
            fast, Fe, R = material_series(Ft, self)
            if not fast:
                if self.svd_flag[p] != 0:  # from _svd_prep: constants for the adjoint
                    Fe = self.svd_Fe[p]
                    R = self.svd_R[p]
                    self.n_svd[None] += 1
                else:
                    self.n_svd_missed[None] += 1
            self.F[f + 1, p] = Fe
            self.stress[f, p] = kirchhoff(Fe, R, self)

    @ti.kernel
    def _material_grad(self, f: ti.i32):
        """The adjoint of ``_material_k``, written by hand (``material_adjoint``): F.grad[f] and
        C.grad[f] from F.grad[f + 1] and stress.grad[f], which it consumes (zeroes), as the adjoint of
        a store does: the next step back accumulates into them afresh."""
        for p in range(self.N):
            A = ti.Matrix.identity(self.real, 3) + self.dt * self.C[f, p]
            F0 = self.F[f, p]
            Ft_bar = material_vjp(A @ F0, self.svd_flag[p] != 0, self.F.grad[f + 1, p], self.stress.grad[f, p], self)
            self.F.grad[f + 1, p] = ti.Matrix.zero(self.real, 3, 3)
            self.stress.grad[f, p] = ti.Matrix.zero(self.real, 3, 3)
            self.F.grad[f, p] += A.transpose() @ Ft_bar
            self.C.grad[f, p] += self.dt * Ft_bar @ F0.transpose()

    @ti.kernel
    def _p2g(self, f: ti.i32):
        for p in range(self.N):
            xp = self.x[f, p]
            if in_grid(xp, self):
                base, fx, w = stencil(xp, self)
                m = self.p_mass[None]
                affine = ((-self.dt * self.p_vol[None] * 4.0 * self.inv_dx * self.inv_dx) * self.stress[f, p]
                          + m * self.C[f, p])
                mv = m * self.v[f, p]
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = (ti.cast(off, self.real) - fx) * self.dx
                    weight = w[i][0] * w[j][1] * w[k][2]
                    I = base + off
                    self.grid_v_in[f, I[0], I[1], I[2]] += weight * (mv + affine @ dpos)
                    self.grid_m[f, I[0], I[1], I[2]] += weight * m
            else:
                self.fault[None] = 1

    @ti.kernel
    def _grid_op(self, t: ti.i32, s: ti.i32):
        for i, j, k in ti.ndrange(self.n, self.n, self.n):
            m = self.grid_m[s, i, j, k]
            if m > 0:
                self.grid_v_out[s, i, j, k] = node_velocity(self.pin[t], ti.Vector([i, j, k]), s,
                                                            self.grid_v_in[s, i, j, k], m, self)

    @ti.kernel
    def _g2p(self, f: ti.i32):
        for p in range(self.N):
            xp = self.x[f, p]
            new_v = ti.Vector.zero(self.real, 3)
            new_C = ti.Matrix.zero(self.real, 3, 3)
            if in_grid(xp, self):
                base, fx, w = stencil(xp, self)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = ti.cast(off, self.real) - fx
                    weight = w[i][0] * w[j][1] * w[k][2]
                    I = base + off
                    gv = self.grid_v_out[f, I[0], I[1], I[2]]
                    new_v += weight * gv
                    new_C += (4.0 * self.inv_dx * weight) * gv.outer_product(dpos)
            self.v[f + 1, p] = new_v
            self.C[f + 1, p] = new_C
            self.x[f + 1, p] = xp + self.dt * new_v

    # ------------------------------------------------------------------ kernels: loss
    @ti.kernel
    def _scatter_mass(self):
        for p in range(self.N):
            xp = self.x[self.S, p]
            if in_grid(xp, self):
                base, fx, w = stencil(xp, self)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    self.mass[base + ti.Vector([i, j, k])] += w[i][0] * w[j][1] * w[k][2] * self.p_mass[None]

    @ti.kernel
    def _loss_grid(self):
        for I in ti.grouped(self.mass):
            m = self.mass[I]
            self.loss[None] += (self.weights.density * ti.abs(m - self.target_m[I])
                                + self.weights.sdf * m * self.target_sdf[I])

    @ti.func
    def _pin_gap(self, xp, t):
        """Distance of xp outside the pin's capsule at the end of step t (sim units)."""
        pin = self.pin[t]
        S = ti.cast(self.S, self.real)
        c = ti.Vector([pin[0], pin[1], pin[2]]) + S * ti.Vector([pin[4], pin[5], pin[6]])
        yaw = pin[3] + S * pin[7]
        axis = ti.Vector([ti.cos(yaw), ti.sin(yaw), 0.0])
        rel = xp - c
        s = ti.min(ti.max(rel.dot(axis), -self.pin_hl), self.pin_hl)
        return ti.sqrt(ti.max((rel - s * axis).norm_sqr(), 1e-30)) - self.pin_r

    @ti.kernel
    def _find_nearest(self, t: ti.i32):
        """The particle nearest the final pin (not differentiated: the contact term's argmin)."""
        for p in range(self.N):
            self.gaps[p] = self._pin_gap(self.x[self.S, p], t)
            ti.atomic_min(self.min_gap[None], self.gaps[p])
        for p in range(self.N):
            if self.gaps[p] == self.min_gap[None]:
                ti.atomic_min(self.nearest[None], p)

    @ti.kernel
    def _loss_contact(self, t: ti.i32):
        for _ in range(1):
            g = self._pin_gap(self.x[self.S, self.nearest[None]], t)
            if g > 0:
                self.loss[None] += self.weights.contact * g * g

    # ------------------------------------------------------------------ passes
    def _substep(self, t: int, s: int) -> None:
        self._clear_grid(s)
        self._svd_prep(s)
        self._material_k(s)
        self._p2g(s)
        self._grid_op(t, s)
        self._g2p(s)

    def _step(self, t: int) -> None:
        self._load(t)
        for s in range(self.S):
            self._substep(t, s)

    @_cfg_optimisation(False)
    def forward(self, params: np.ndarray) -> float:
        """Run len(params) steps with pin parameters [h, PIN_FIELDS] from checkpoint 0; the task loss of
        the final state. The chunk then holds the last step's substeps, as ``backward`` needs."""
        h = len(params)
        if not 1 <= h <= self.H:
            raise ValueError(f"horizon {h} outside 1..{self.H}")
        buf = np.zeros((self.H, PIN_FIELDS), _np(self.precision))
        buf[:h] = params
        self.pin.from_numpy(buf)
        self.fault[None] = 0
        self.n_svd[None] = 0
        self.n_svd_missed[None] = 0
        for t in range(h):
            self._step(t)
            self._save(t + 1)
        self.svd_particle_substeps = int(self.n_svd[None])
        self.svd_missed = int(self.n_svd_missed[None])
        self.particle_substeps = h * self.S * self.N
        self.mass.fill(0.0)
        self.loss[None] = 0.0
        self.min_gap[None] = _FAR
        self.nearest[None] = self.N
        self._scatter_mass()
        self._loss_grid()
        self._find_nearest(h - 1)
        self._loss_contact(h - 1)
        self._h = h
        return float(self.loss[None])

    @_cfg_optimisation(False)
    def backward(self) -> np.ndarray:
        """d loss / d pin parameters [h, PIN_FIELDS] of the last ``forward``."""
        h = self._h
        for fld in (self.x, self.v, self.C, self.F, self.stress, self.pin, self.mass):
            fld.grad.fill(0.0)
        self.loss.grad[None] = 1.0
        self._loss_contact.grad(h - 1)
        self._loss_grid.grad()
        self._scatter_mass.grad()
        for t in reversed(range(h)):
            if t < h - 1:
                self._step(t)
            for s in reversed(range(self.S)):
                with _cfg_optimisation(True):
                    self._g2p.grad(s)
                self._grid_op.grad(t, s)
                with _cfg_optimisation(True):
                    self._p2g.grad(s)
                self._svd_prep(s)
                self._material_grad(s)
            self._carry_grad()
        return self.pin.grad.to_numpy()[:h].astype(np.float64)

    @property
    def svd_share(self) -> float:
        """Share of the last forward pass's particle updates that took the (stop-gradient) svd path."""
        return self.svd_particle_substeps / max(1, self.particle_substeps)

    @property
    def faulted(self) -> bool:
        """A particle left the grid in the last forward pass (its loss and gradient are not to be used)."""
        return bool(self.fault[None])

    # ------------------------------------------------------------------ actions
    def _schedule(self, actions: np.ndarray, requires_grad: bool):
        import torch

        a = torch.tensor(np.asarray(actions, np.float64), dtype=torch.float64, requires_grad=requires_grad)
        params, c, y = pin_schedule(a, self.pin_centre, self.pin_yaw, self.cfg)
        return a, params, c, y

    def loss_of(self, actions: np.ndarray) -> float:
        """Task loss after the actions [h, 3] from the start state (forward only)."""
        _, params, self.end_centre, self.end_yaw = self._schedule(actions, False)
        return self.forward(params.detach().numpy())

    def loss_and_grad(self, actions: np.ndarray) -> tuple[float, np.ndarray]:
        """Task loss after the actions [h, 3] from the start state, and its gradient [h, 3]."""
        import torch

        a, params, c, y = self._schedule(actions, True)
        loss = self.forward(params.detach().numpy())
        g = self.backward()
        params.backward(torch.from_numpy(g))
        self.end_centre, self.end_yaw = c.detach().numpy(), float(y.detach())
        return loss, a.grad.numpy().copy()


def _np(precision: str):
    return np.float64 if precision == "f64" else np.float32


_CACHE: dict[tuple, DiffMPM] = {}


def acquire(cfg: SimConfig, horizon: int, precision: str = "f64") -> DiffMPM:
    """A rollout for this physics holding at least ``horizon`` steps, reused between calls: one per
    physics, sized for the preset's horizon (or more), as its kernels compile per instance."""
    key = (_pool_key(cfg, 1), precision)
    d = _CACHE.get(key)
    if d is None or d.H < horizon:
        d = _CACHE[key] = DiffMPM(cfg, max(int(horizon), cfg.horizon), precision)
    return d


def benchmark_backward(preset: str = "quick", steps: int | None = None, precision: str = "f64",
                       arch: str = "cpu", seed: int = 0, repeats: int = 1) -> dict:
    """Forward and backward pass of one env's horizon, timed in the same run (kernels compiled first);
    ``repeats`` > 1 times that many pairs and reports the medians (one pass varies by about 20 % on
    a shared CPU).

    ``backward_ms_per_step`` covers all of ``backward``: the loss's adjoint, the recomputation of
    every step but the last from its checkpoint, and the substeps' adjoints."""
    from dgform.core.runtime import init_taichi
    from dgform.sim.env import DoughEnv
    from dgform.sim.goals import Goal, GoalShape

    cfg = SimConfig.preset(preset).replace(arch=arch)
    init_taichi(cfg.arch)
    steps = int(steps or (cfg.horizon if preset == "quick" else 3))
    env = DoughEnv(cfg, n_envs=1, seed=seed)
    goal = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), cfg)
    rng = np.random.default_rng(seed)
    d = acquire(cfg, steps, precision)
    d.set_start(env, 0)
    d.set_goal(goal)
    _, params, _, _ = d._schedule(rng.uniform(-1, 1, (steps, 3)), False)
    params = params.numpy()
    d.forward(params[:2])
    d.backward()  # compiles every kernel (the recomputation too)
    times = []
    for _ in range(max(1, int(repeats))):
        ti.sync()
        t0 = time.perf_counter()
        d.forward(params)
        ti.sync()
        t1 = time.perf_counter()
        d.backward()
        ti.sync()
        times.append((t1 - t0, time.perf_counter() - t1))
    fwd, bwd = (float(np.median(t)) * 1e3 / steps for t in zip(*times))
    return {"preset": preset, "arch": arch, "precision": precision, "steps": steps, "substeps": cfg.substeps,
            "particles": cfg.n_particles, "grid": cfg.n_grid, "forward_ms_per_step": fwd,
            "backward_ms_per_step": bwd, "backward_over_forward": bwd / fwd, "repeats": len(times),
            "memory_mb_per_env_horizon": d.memory_mb(steps), "memory_mb_allocated": d.memory_mb(),
            "svd_share": d.svd_share}


if __name__ == "__main__":  # python -m dgform.sim.mpm.differentiable quick [steps [repeats]]
    args = sys.argv[1:]
    print(json.dumps(benchmark_backward(args[0] if args else "quick", int(args[1]) if len(args) > 1 else None,
                                        repeats=int(args[2]) if len(args) > 2 else 1)))

"""Batched MLS-MPM in Taichi: B independent dough envs advanced by the same kernel launches.

Everything here is in sim units inside the unit cube, z up (``dgform.sim.env`` converts to the board
frame). Physics per substep, as PlasticineLab's Rollingpin: P2G with quadratic B-splines and APIC
affine momentum, fixed-corotated stress after a von Mises return mapping on Hencky strain, a grid
update with gravity, the capsule pin (soft SDF coupling with friction) and a Coulomb-friction board,
then G2P.

Two drivers share the same per-particle and per-node functions:

* ``env_serial`` (CPU): one thread owns one env for a whole action step, so its P2G needs no atomics
  (``g = g + c``), only the grid box its particles touched is updated and cleared, and all substeps
  of a step run in one kernel launch. The env loop is spread over ``B * spread >= 1024`` iterations
  because Taichi runs shorter parallel loops on a single thread.
* ``parallel`` (GPU): one thread per particle / node with atomic adds, one launch per phase.

The material update avoids a full SVD for the common case: a Newton polar decomposition gives R,
S = R^T F is the symmetric stretch, and when |S - I| is small the Hencky strain log(S) and the
return-mapped exp(.) are matrix power series (coaxial with S, so R is unchanged). Larger stretches
fall back to ``ti.svd``. Envs whose particles become non-finite or leave the grid raise a per-env
fault flag and stop advancing; they never write outside their own grid.
"""

import dataclasses
import math

import numpy as np
import taichi as ti

from dgform.sim.config import SceneConfig, SimConfig

# Size of the small-strain fast path: |S - I|_F below this uses 4th-order log/exp series (error
# below 1e-6, far under the f32 resolution of the strains involved).
_SERIES_LIMIT = 0.1
# Taichi on CPU runs parallel loops shorter than this on one thread.
_MIN_PARALLEL_ITERS = 1024
PIN_FIELDS = 9  # per env: centre (3), yaw, per-substep d_centre (3), d_yaw, d_roll



# ---------------------------------------------------------------- shared physics
# Module-level so that this solver and the differentiable one (``mpm_diff``) run the same code. ``phys``
# is the solver (a compile-time template): its ``real`` is the float type, its ``ad`` says whether the
# kernels are differentiated (then square roots of zero are kept off, as their adjoint would be 0 * inf
# = NaN even where their value is unused; the forward values are the same), and its scalar members
# (mu, lam, dt, pin_r, ...) are the constants.
@ti.func
def _sqrt(x, phys: ti.template()):
    y = x
    if ti.static(phys.ad):
        y = ti.max(x, 1e-30)
    return ti.sqrt(y)


@ti.func
def _norm(v, phys: ti.template()):
    if ti.static(phys.ad):
        return ti.sqrt(ti.max(v.norm_sqr(), 1e-30))
    else:
        return v.norm()


@ti.func
def polar_newton(F):
    """Rotation of F's polar decomposition by Newton's iteration X <- (X + X^-T) / 2."""
    X = F
    for _ in ti.static(range(3)):
        X = 0.5 * (X + X.inverse().transpose())
    return X


@ti.func
def material_series(F, phys: ti.template()):
    """The small-strain path of the return mapping: (taken, elastic F, rotation R). Taken when F has
    det > 0.5 and its stretch S = R^T F has |S - I| < _SERIES_LIMIT; log/exp are power series."""
    I = ti.Matrix.identity(phys.real, 3)
    Fe = F
    R = I
    fast = False
    if F.determinant() > 0.5:
        R = polar_newton(F)
        S = R.transpose() @ F
        S = 0.5 * (S + S.transpose())
        X = S - I
        if X.norm_sqr() < _SERIES_LIMIT * _SERIES_LIMIT:
            fast = True
            _, dn, Lp, plastic = series_return_map(X, phys)
            if plastic:
                Fe = R @ exp_series(Lp, phys)
    return fast, Fe, R


@ti.func
def series_return_map(X, phys: ti.template()):
    """The Hencky strain L = log(I + X) of a stretch S = I + X as a power series, and its return to
    the von Mises yield surface: (L's deviator D, |D|, the returned strain Lp, whether it yielded)."""
    I = ti.Matrix.identity(phys.real, 3)
    X2 = X @ X
    L = X - 0.5 * X2 + (X2 @ X) / 3.0 - 0.25 * (X2 @ X2)
    tr = L.trace() / 3.0
    D = L - tr * I
    dn = _sqrt(D.norm_sqr(), phys)
    Lp = L
    plastic = dn > phys.yield_strain
    if plastic:
        Lp = tr * I + D * (phys.yield_strain / dn)
    return D, dn, Lp, plastic


@ti.func
def exp_series(Lp, phys: ti.template()):
    """exp(Lp) as a power series (the elastic stretch of a returned Hencky strain)."""
    Lp2 = Lp @ Lp
    return ti.Matrix.identity(phys.real, 3) + Lp + 0.5 * Lp2 + (Lp2 @ Lp) / 6.0 + (Lp2 @ Lp2) / 24.0


@ti.func
def material_svd(F, phys: ti.template()):
    """The large-stretch path: return mapping on the singular values of ``ti.svd``; (elastic F, R)."""
    U, sig, V = ti.svd(F, phys.real)
    eps = ti.Vector([ti.log(ti.max(sig[i, i], phys.sig_min)) for i in ti.static(range(3))])
    eps_hat = eps - eps.sum() / 3.0
    en = eps_hat.norm() + 1e-12
    dgamma = en - phys.yield_strain
    if dgamma > 0:
        eps -= dgamma / en * eps_hat
    sig_new = ti.Matrix.zero(phys.real, 3, 3)
    for i in ti.static(range(3)):
        sig_new[i, i] = ti.exp(eps[i])
    return U @ sig_new @ V.transpose(), U @ V.transpose()


@ti.func
def kirchhoff(Fe, R, phys: ti.template()):
    """Fixed-corotated Kirchhoff stress P F^T of the elastic F with rotation R."""
    J = Fe.determinant()
    return 2.0 * phys.mu * (Fe - R) @ Fe.transpose() + phys.lam * J * (J - 1.0) * ti.Matrix.identity(phys.real, 3)


@ti.func
def material(F, phys: ti.template()):
    """Return mapping of a trial F; gives the elastic F and the Kirchhoff stress P F^T."""
    fast, Fe, R = material_series(F, phys)
    if not fast:
        Fe, R = material_svd(F, phys)
    return Fe, kirchhoff(Fe, R, phys)


@ti.func
def stencil(x, phys: ti.template()):
    """Base node, offset within it (in cells) and quadratic B-spline weights of position x."""
    base = ti.cast(x * phys.inv_dx - 0.5, ti.i32)
    fx = x * phys.inv_dx - ti.cast(base, phys.real)
    w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
    return base, fx, w


@ti.func
def in_grid(x, phys: ti.template()):
    base = ti.cast(x * phys.inv_dx - 0.5, ti.i32)
    ok = (x == x).all()  # false for NaN
    return ok and (base >= 0).all() and (base <= phys.n - 3).all()


@ti.func
def node_velocity(pin, I, s, mom, m, phys: ti.template()):
    """Grid velocity after gravity, the pin (``pin``: PIN_FIELDS values, pose at substep s of this step)
    and the walls."""
    v = mom / m
    v[2] -= phys.dt * phys.gravity
    c = ti.Vector([pin[0], pin[1], pin[2]]) + ti.cast(s, phys.real) * ti.Vector([pin[4], pin[5], pin[6]])
    yaw = pin[3] + ti.cast(s, phys.real) * pin[7]
    axis = ti.Vector([ti.cos(yaw), ti.sin(yaw), 0.0])
    xg = ti.cast(I, phys.real) * phys.dx
    rel = xg - c
    t = ti.min(ti.max(rel.dot(axis), -phys.pin_hl), phys.pin_hl)
    diff = rel - t * axis
    dist = _norm(diff, phys)
    d = dist - phys.pin_r
    influence = ti.min(ti.exp(-d * phys.softness), 1.0)
    if (phys.softness > 0 and influence > 0.1) or d <= 0:
        normal = diff / ti.max(dist, 1e-12)
        omega = (-pin[8] / phys.dt) * axis + ti.Vector([0.0, 0.0, pin[7] / phys.dt])
        v_col = ti.Vector([pin[4], pin[5], pin[6]]) / phys.dt + omega.cross(rel)
        rv = v - v_col
        vn = rv.dot(normal)
        if vn < 0:
            tangent = rv - vn * normal
            tn = _norm(tangent, phys)
            out = ti.Vector.zero(phys.real, 3)
            if tn + phys.pin_mu * vn > 0:
                out = tangent * (1.0 + phys.pin_mu * vn / tn)
            v = v * (1.0 - influence) + (out + v_col) * influence
    for a in ti.static(range(3)):
        if I[a] < phys.bound and v[a] < 0:
            if ti.static(a == 2):
                vt = ti.Vector([v[0], v[1]])
                tn = _norm(vt, phys)
                scale = ti.cast(0.0, phys.real)
                if tn + phys.floor_mu * v[2] > 0:
                    scale = 1.0 + phys.floor_mu * v[2] / tn
                v = ti.Vector([v[0] * scale, v[1] * scale, 0.0])
            else:
                v[a] = 0.0
        if I[a] > phys.n - phys.bound and v[a] > 0:
            v[a] = 0.0
    return v


def set_physics_constants(solver, cfg: SimConfig) -> None:
    """The constants the shared physics functions read from a solver, in sim units (both the batched
    solver and the differentiable one of ``dgform.sim.mpm.differentiable`` carry them under these names)."""
    solver.dx, solver.inv_dx, solver.dt = 1.0 / cfg.n_grid, float(cfg.n_grid), cfg.dt
    mat = cfg.material
    solver.mu, solver.lam = mat.mu, mat.lam
    solver.yield_strain = mat.yield_stress / (2.0 * mat.mu)
    solver.sig_min = mat.min_singular_value
    solver.gravity, solver.floor_mu, solver.bound = cfg.gravity, cfg.floor_friction, cfg.bound
    pin = cfg.pin
    solver.pin_r = pin.radius_m / cfg.m_per_unit
    solver.pin_hl = pin.half_length_m / cfg.m_per_unit
    solver.pin_mu, solver.softness = pin.friction, pin.softness


@ti.data_oriented
class MPMSolver:
    """Fields of B envs (env axis first) and the kernels that advance them.

    Kernels compile per instance, for its field shapes and constants, so envs take solvers from
    ``acquire_solver`` (a pool) instead of building their own.
    """

    def __init__(self, cfg: SimConfig, n_envs: int):
        self.cfg = cfg
        self.B, self.N, self.n = n_envs, cfg.n_particles, cfg.n_grid
        set_physics_constants(self, cfg)
        self.serial = cfg.kernel_resolved == "env_serial"
        self.real, self.ad = ti.f32, False  # read by the shared physics functions
        self.spread = max(1, math.ceil(_MIN_PARALLEL_ITERS / n_envs))

        B, N, n = self.B, self.N, self.n
        self.x = ti.Vector.field(3, ti.f32, shape=(B, N))
        self.v = ti.Vector.field(3, ti.f32, shape=(B, N))
        self.C = ti.Matrix.field(3, 3, ti.f32, shape=(B, N))
        self.F = ti.Matrix.field(3, 3, ti.f32, shape=(B, N))
        self.grid = ti.Vector.field(4, ti.f32, shape=(B, n, n, n))  # momentum (then velocity), mass
        self.p_mass = ti.field(ti.f32, shape=B)
        self.p_vol = ti.field(ti.f32, shape=B)
        self.fault = ti.field(ti.i32, shape=B)
        self.pin = ti.Vector.field(PIN_FIELDS, ti.f32, shape=B)

    def advance(self, n_substeps: int, first: int = 0) -> None:
        """Advance all envs by n substeps using the pin motion in ``self.pin``, the first of them
        being substep ``first`` of the action step (so a step may be advanced in pieces, with the
        same result as in one call)."""
        if self.serial:
            self._advance_serial(n_substeps, first)
        else:
            for s in range(first, first + n_substeps):
                self._grid_clear()
                self._p2g_parallel()
                self._grid_update_parallel(s)
                self._g2p_parallel()

    # ---------------------------------------------------------------- per-particle / per-node physics
    @ti.func
    def _material(self, F):
        return material(F, self)

    @ti.func
    def _in_grid(self, x):
        return in_grid(x, self)

    @ti.func
    def _p2g(self, e, p, atomic: ti.template()):
        x = self.x[e, p]
        base, fx, w = stencil(x, self)
        Fe, stress = self._material((ti.Matrix.identity(ti.f32, 3) + self.dt * self.C[e, p]) @ self.F[e, p])
        self.F[e, p] = Fe
        m = self.p_mass[e]
        affine = (-self.dt * self.p_vol[e] * 4.0 * self.inv_dx * self.inv_dx) * stress + m * self.C[e, p]
        mv = m * self.v[e, p]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            off = ti.Vector([i, j, k])
            dpos = (ti.cast(off, ti.f32) - fx) * self.dx
            weight = w[i][0] * w[j][1] * w[k][2]
            mom = weight * (mv + affine @ dpos)
            c = ti.Vector([mom[0], mom[1], mom[2], weight * m])
            I = base + off
            if ti.static(atomic):
                self.grid[e, I[0], I[1], I[2]] += c
            else:
                self.grid[e, I[0], I[1], I[2]] = self.grid[e, I[0], I[1], I[2]] + c
        return base

    @ti.func
    def _g2p(self, e, p):
        x = self.x[e, p]
        base, fx, w = stencil(x, self)
        new_v = ti.Vector.zero(ti.f32, 3)
        new_C = ti.Matrix.zero(ti.f32, 3, 3)
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            off = ti.Vector([i, j, k])
            dpos = ti.cast(off, ti.f32) - fx
            weight = w[i][0] * w[j][1] * w[k][2]
            g = self.grid[e, base[0] + i, base[1] + j, base[2] + k]
            gv = ti.Vector([g[0], g[1], g[2]])
            new_v += weight * gv
            new_C += (4.0 * self.inv_dx * weight) * gv.outer_product(dpos)
        x_new = x + self.dt * new_v
        self.v[e, p] = new_v
        self.C[e, p] = new_C
        self.x[e, p] = x_new
        lo, hi = self.dx, 1.0 - self.dx
        ok = (x_new >= lo).all() and (x_new <= hi).all()  # false for NaN too
        if not ok:
            self.fault[e] = 1

    @ti.func
    def _node_velocity(self, e, I, s, mom, m):
        return node_velocity(self.pin[e], I, s, mom, m, self)

    # ---------------------------------------------------------------- env_serial driver
    @ti.kernel
    def _advance_serial(self, n_substeps: ti.i32, first: ti.i32):
        for t in range(self.B * self.spread):
            if t % self.spread == 0:
                e = t // self.spread
                for s in range(first, first + n_substeps):
                    if self.fault[e] == 0:
                        self._substep_env(e, s)

    @ti.func
    def _substep_env(self, e, s):
        lo = ti.Vector([self.n, self.n, self.n])
        hi = ti.Vector([-1, -1, -1])
        for p in range(self.N):
            if not self._in_grid(self.x[e, p]):
                self.fault[e] = 1
        if self.fault[e] == 0:
            for p in range(self.N):
                base = self._p2g(e, p, False)
                lo = ti.min(lo, base)
                hi = ti.max(hi, base + 2)
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    for k in range(lo[2], hi[2] + 1):
                        g = self.grid[e, i, j, k]
                        if g[3] > 0:
                            v = self._node_velocity(e, ti.Vector([i, j, k]), s, ti.Vector([g[0], g[1], g[2]]), g[3])
                            self.grid[e, i, j, k] = ti.Vector([v[0], v[1], v[2], g[3]])
            for p in range(self.N):
                self._g2p(e, p)
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    for k in range(lo[2], hi[2] + 1):
                        self.grid[e, i, j, k] = ti.Vector.zero(ti.f32, 4)

    # ---------------------------------------------------------------- parallel driver
    @ti.kernel
    def _grid_clear(self):
        for I in ti.grouped(self.grid):
            self.grid[I] = ti.Vector.zero(ti.f32, 4)

    @ti.kernel
    def _p2g_parallel(self):
        for e, p in self.x:
            if not self._in_grid(self.x[e, p]):
                self.fault[e] = 1
            elif self.fault[e] == 0:
                self._p2g(e, p, True)

    @ti.kernel
    def _grid_update_parallel(self, s: ti.i32):
        for e, i, j, k in self.grid:
            g = self.grid[e, i, j, k]
            if g[3] > 0 and self.fault[e] == 0:
                v = self._node_velocity(e, ti.Vector([i, j, k]), s, ti.Vector([g[0], g[1], g[2]]), g[3])
                self.grid[e, i, j, k] = ti.Vector([v[0], v[1], v[2], g[3]])

    @ti.kernel
    def _g2p_parallel(self):
        for e, p in self.x:
            if self.fault[e] == 0:
                self._g2p(e, p)

    # ---------------------------------------------------------------- checks
    def material(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The return mapping the kernels apply, for trial deformations F [M, 3, 3] (to check it)."""
        F = np.ascontiguousarray(F, dtype=np.float32)
        Fe, stress = np.zeros_like(F), np.zeros_like(F)
        self._material_kernel(F, Fe, stress)
        return Fe, stress

    @ti.kernel
    def _material_kernel(self, F: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                         Fe: ti.types.ndarray(dtype=ti.math.mat3, ndim=1),
                         stress: ti.types.ndarray(dtype=ti.math.mat3, ndim=1)):
        for i in range(F.shape[0]):
            Fe[i], stress[i] = self._material(F[i])

    # ---------------------------------------------------------------- reset
    def reset_envs(self, env_mask) -> None:
        """Zero velocity, affine velocity and grid, identity deformation, no fault, for masked envs."""
        self._reset_envs(env_mask)

    @ti.kernel
    def _reset_envs(self, mask: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        for e, p in self.x:
            if mask[e] != 0:
                self.v[e, p] = ti.Vector.zero(ti.f32, 3)
                self.C[e, p] = ti.Matrix.zero(ti.f32, 3, 3)
                self.F[e, p] = ti.Matrix.identity(ti.f32, 3)
        for e, i, j, k in self.grid:
            if mask[e] != 0:
                self.grid[e, i, j, k] = ti.Vector.zero(ti.f32, 4)
        for e in self.fault:
            if mask[e] != 0:
                self.fault[e] = 0


# Compiled kernels belong to the fields they touch, so a solver is reused rather than rebuilt: an env
# of the same physics and batch size takes a released solver instead of compiling its own.
_POOL: dict[tuple, list[MPMSolver]] = {}


def _pool_key(cfg: SimConfig, n_envs: int) -> tuple:
    return dataclasses.replace(cfg, scene=SceneConfig(), horizon=1), n_envs


def acquire_solver(cfg: SimConfig, n_envs: int) -> MPMSolver:
    free = _POOL.get(_pool_key(cfg, n_envs))
    return free.pop() if free else MPMSolver(cfg, n_envs)


def release_solver(solver: MPMSolver) -> None:
    _POOL.setdefault(_pool_key(solver.cfg, solver.B), []).append(solver)

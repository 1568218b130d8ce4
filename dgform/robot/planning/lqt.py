"""Linear quadratic tracking (LQT) for chains of integrators: Riccati recursion and the batch oracle.

The system is a chain of ``order`` integrators per degree of freedom (order 2: state [x, xdot],
control xddot; order 3: [x, xdot, xddot], control the jerk), exactly discretised with step ``dt``.
The state of ``D`` DoFs is stacked by derivative: [x (D), xdot (D), ...]. The cost is

    sum_t (s_t^T Q_t s_t - 2 b_t^T s_t) + r * sum_t |u_t|^2,    s_0 given,

with Q_t on the positions at every step (via-points, coupling terms), one terminal term on the whole
state, and b_t = sum of Q_i mu_i over the Gaussian terms at step t (a product of Gaussians needs no
inverse of a singular Q).

``solve_riccati`` is O(T) in time and memory: it splits the DoFs into the groups the cost couples
(connected components of the precision pattern) and runs one small Riccati recursion per group, all
groups of one size in a single compiled Taichi kernel (a Python loop over 10,000 steps would cost
far more than the arithmetic). ``solve_batch`` is the textbook least-squares form over the whole
control sequence, O(T^3): kept for small T as the oracle the recursion is tested against.
"""

# No `from __future__ import annotations` here: Taichi reads kernel annotations as objects.
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class LqtProblem:
    """One stacked tracking problem over ``D`` DoFs (state dimension n = D * order).

    Gaussian terms act on the positions at every step (via-points, coupling) and on the whole state
    at the last step (e.g. come to rest); states are never dense [T, n, n] arrays.
    """

    x0: np.ndarray              # [n] initial state
    precision: np.ndarray       # [T, D, D] Q_t on the positions
    linear: np.ndarray          # [T, D] b_t (= Q_t mu_t for one Gaussian term)
    final_precision: np.ndarray  # [n, n] extra terminal term on the whole state
    final_linear: np.ndarray    # [n]
    dt: float
    order: int
    control_weight: float       # r

    @property
    def dofs(self) -> int:
        return self.precision.shape[1]

    @property
    def steps(self) -> int:
        return self.linear.shape[0]


def integrator(order: int, dt: float, dofs: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation (A, B) of ``order`` chained integrators for ``dofs`` DoFs."""
    A1 = np.zeros((order, order))
    for k in range(order):
        A1 += np.diag(np.full(order - k, dt**k / math.factorial(k)), k)
    B1 = np.array([dt ** (order - i) / math.factorial(order - i) for i in range(order)])[:, None]
    eye = np.eye(dofs)
    return np.kron(A1, eye), np.kron(B1, eye)


def solve_batch(problem: LqtProblem) -> np.ndarray:
    """States [T, n] from the dense least-squares solution u = (Su'Q Su + R)^-1 Su'(b - Q Sx x0).

    Only the rows of Su that the cost weights are formed (positions at every step, the whole state
    at the last), so the oracle fits in memory up to T of about 1,000 for 6 DoFs.
    """
    T, O, D = problem.steps, problem.order, problem.dofs
    n, m = O * D, (T - 1) * D
    A, B = integrator(O, problem.dt, D)
    AjB = [B]
    for _ in range(T - 2):
        AjB.append(A @ AjB[-1])
    AjB = np.stack(AjB)                                              # [T-1, n, D]: A^j B
    lag = np.arange(T)[:, None] - 1 - np.arange(T - 1)[None, :]      # s_t depends on u_k via A^(t-1-k) B
    Su_pos = np.where((lag >= 0)[:, :, None, None], AjB[np.clip(lag, 0, None), :D], 0.0)  # [T, T-1, D, D]
    Su_pos = Su_pos.transpose(0, 2, 1, 3).reshape(T, D, m)
    Su_last = AjB[::-1].transpose(1, 0, 2).reshape(n, m)
    free = np.empty((T, n))                                          # Sx x0: the motion with u = 0
    free[0] = problem.x0
    for t in range(1, T):
        free[t] = A @ free[t - 1]
    QSu = np.einsum("tij,tjm->tim", problem.precision, Su_pos)
    lhs = Su_pos.reshape(T * D, m).T @ QSu.reshape(T * D, m) + Su_last.T @ problem.final_precision @ Su_last
    lhs[np.diag_indices(m)] += problem.control_weight
    residual = problem.linear - np.einsum("tij,tj->ti", problem.precision, free[:, :D])
    rhs = residual.reshape(T * D) @ Su_pos.reshape(T * D, m)
    rhs += Su_last.T @ (problem.final_linear - problem.final_precision @ free[-1])
    u = np.linalg.solve(lhs, rhs).reshape(T - 1, D)
    states = np.empty((T, n))
    states[0] = problem.x0
    for t in range(T - 1):
        states[t + 1] = A @ states[t] + B @ u[t]
    return states


def dof_groups(problem: LqtProblem, rtol: float = 1e-12) -> list[np.ndarray]:
    """DoFs the cost couples, as index arrays (connected components of the summed |Q| pattern).

    Couplings below ``rtol`` of the largest precision are round-off from a change of basis and are
    treated as zero, so a cost that decouples in exact arithmetic decouples here too.
    """
    O, D = problem.order, problem.dofs
    weight = np.abs(problem.precision).sum(axis=0)
    weight = weight + np.abs(problem.final_precision).reshape(O, D, O, D).sum(axis=(0, 2))
    pattern = weight > rtol * weight.max()
    count, labels = connected_components(pattern, directed=False)
    return [np.flatnonzero(labels == c) for c in range(count)]


def solve_riccati(problem: LqtProblem) -> np.ndarray:
    """States [T, n] by backward Riccati recursion and forward roll-out, per coupled DoF group."""
    T, O, D = problem.steps, problem.order, problem.dofs
    states = np.empty((T, O, D))
    x0 = problem.x0.reshape(O, D)
    final_Q = problem.final_precision.reshape(O, D, O, D)
    final_b = problem.final_linear.reshape(O, D)
    by_size: dict[int, list[np.ndarray]] = {}
    for group in dof_groups(problem):
        by_size.setdefault(len(group), []).append(group)
    for size, groups in by_size.items():
        idx = np.stack(groups)                                        # [G, s]
        G = len(groups)
        rows, cols = idx[:, :, None], idx[:, None, :]
        g_Q = np.ascontiguousarray(problem.precision[:, rows, cols].transpose(1, 0, 2, 3))   # [G, T, s, s]
        g_b = np.ascontiguousarray(problem.linear[:, idx].transpose(1, 0, 2))                # [G, T, s]
        g_fQ = final_Q[:, rows, :, cols].transpose(0, 3, 1, 4, 2).reshape(G, O * size, O * size)
        g_fb = final_b[:, idx].transpose(1, 0, 2).reshape(G, O * size)
        g_x0 = x0[:, idx].transpose(1, 0, 2).reshape(G, O * size)
        out = _run_kernel(size, O, problem.dt, problem.control_weight, g_x0, g_Q, g_b, g_fQ, g_fb)
        states[:, :, idx] = out.reshape(G, T, O, size).transpose(1, 2, 0, 3)
    return states.reshape(T, O * D)


def compile_kernels(order: int, sizes: tuple[int, ...]) -> None:
    """Compile the recursion for DoF groups of these sizes now (a first solve would pay it)."""
    for size in sizes:
        n = size * order
        _run_kernel(size, order, 0.01, 1.0, np.zeros((1, n)), np.zeros((1, 2, size, size)),
                    np.zeros((1, 2, size)), np.eye(n)[None], np.zeros((1, n)))


def _run_kernel(size: int, order: int, dt: float, r: float, *arrays: np.ndarray) -> np.ndarray:
    from dgform.core.runtime import init_taichi, taichi_arch

    if taichi_arch() is None:
        init_taichi("cpu")
    G, T = arrays[1].shape[:2]
    n = size * order
    A, B = integrator(order, dt, size)
    out = np.zeros((G, T, n))
    gains = np.zeros((G, T, size, n + 1))                            # [K | k] per step
    args = [np.ascontiguousarray(a, dtype=np.float64) for a in arrays]
    _riccati_kernel(size, order)(*args, A, B, float(r), gains, out)
    return out


@lru_cache(maxsize=None)
def _riccati_kernel(size: int, order: int):
    """Compile the Riccati recursion for groups of ``size`` DoFs (one thread per group)."""
    import taichi as ti

    n, m = size * order, size
    f64 = ti.f64
    arr = ti.types.ndarray(dtype=f64)

    @ti.kernel
    def riccati(x0: arr, Q: arr, b: arr, fQ: arr, fb: arr, A_in: arr, B_in: arr, r: f64,
                gains: arr, out: arr):
        for g in range(x0.shape[0]):
            A = ti.Matrix([[A_in[i, j] for j in range(n)] for i in range(n)], dt=f64)
            B = ti.Matrix([[B_in[i, j] for j in range(m)] for i in range(n)], dt=f64)
            T = b.shape[1]
            P = ti.Matrix([[fQ[g, i, j] for j in range(n)] for i in range(n)], dt=f64)
            p = ti.Vector([fb[g, i] for i in range(n)], dt=f64)
            for i, j in ti.static(ti.ndrange(m, m)):                 # positions lead the group state
                P[i, j] += Q[g, T - 1, i, j]
            for i in ti.static(range(m)):
                p[i] += b[g, T - 1, i]
            for step in range(T - 1):                               # backward: V_t = s'P s - 2 p's
                t = T - 2 - step
                PB = P @ B
                S = B.transpose() @ PB + r * ti.Matrix.identity(f64, m)
                Sinv = S.inverse()
                K = Sinv @ (PB.transpose() @ A)
                k = Sinv @ (B.transpose() @ p)
                for i, j in ti.static(ti.ndrange(m, n)):
                    gains[g, t, i, j] = K[i, j]
                for i in ti.static(range(m)):
                    gains[g, t, i, n] = k[i]
                Acl = A - B @ K
                P = A.transpose() @ P @ Acl
                P = 0.5 * (P + P.transpose())
                p = Acl.transpose() @ p
                for i, j in ti.static(ti.ndrange(m, m)):
                    P[i, j] += Q[g, t, i, j]
                for i in ti.static(range(m)):
                    p[i] += b[g, t, i]
            s = ti.Vector([x0[g, i] for i in range(n)], dt=f64)
            for i in ti.static(range(n)):
                out[g, 0, i] = s[i]
            for t in range(T - 1):                                  # forward: u_t = -K_t s_t + k_t
                K = ti.Matrix([[gains[g, t, i, j] for j in range(n)] for i in range(m)], dt=f64)
                k = ti.Vector([gains[g, t, i, n] for i in range(m)], dt=f64)
                s = A @ s + B @ (k - K @ s)
                for i in ti.static(range(n)):
                    out[g, t + 1, i] = s[i]

    return riccati

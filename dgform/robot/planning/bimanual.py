"""Bimanual planning: the policy's handle waypoints -> a smooth dual-arm trajectory (Bi-RP + LQT).

Both hands are one stacked LQT. Each hand tracks its own waypoints (via-points with precisions);
the Bi-RP coupling adds, at every step, the Gaussian of the relative motion x_l - x_r (GMR of the
demonstrations, or the pin's rigid length) as precision blocks [[W, -W], [-W, W]], so the plan is
the product of the hands' Gaussians with the relative one. Orientation is tracked in the tangent
space of one reference quaternion (rotation vectors), never by interpolating quaternion components.

The problem is solved in two exact stages: orientation first (its cost does not involve positions),
then position, whose coupling frame is the planned right-hand orientation (Bi-RP's dynamic task
frame A_c,t = R_r(t)). With equal via precisions for both hands, the cost diagonalises in the
orthonormal sum/difference coordinates (x_l +- x_r)/sqrt(2): the sum axes decouple, the difference
keeps one 3-DoF block, so the Riccati recursion runs on tiny groups.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from dgform.core.errors import InputError
from dgform.core.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_normalize, quat_from_yaw, quat_to_matrix
from dgform.robot.planning.lqt import LqtProblem, compile_kernels, solve_batch, solve_riccati
from dgform.robot.planning.relative import RelativeModel, rigid_pin_model
from dgform.core.rig import FromRig, rig_field


@dataclass(frozen=True)
class PlanConfig(FromRig):
    points: int = 10_000                 # the paper: 50 waypoints -> 10,000 points
    rate_hz: float = rig_field(lambda rig: rig.control_rate_hz)
    order: int = 2                       # 2: control = acceleration; 3: control = jerk
    via_pos_std_m: float = 5e-4          # via-point precision 1/std^2, same for both hands
    via_rot_std_rad: float = 5e-3
    control_weight: float = 3.0          # order 2: r per second (r_step = control_weight * dt)
    jerk_weight: float = 1e-3            # order 3: the same for the jerk
    stop_vel_std: float = 1e-3           # zero velocity at the end (m/s, rad/s)
    couple: bool = True                  # Bi-RP coupling on; False plans each hand on its own
    pin_length_m: float = rig_field(lambda rig: rig.pin_length_m)   # rigid relative reference without demonstrations
    rigid_std_m: float = 2e-4
    rot_coupling_std_rad: float = 2e-3   # the pin is rigid: both handles share one orientation
    coupling_weight: float = 1.0         # scales the relative precision at every step
    solver: Literal["riccati", "batch"] = "riccati"   # batch: the O(T^3) oracle, small T only
    workspace_lo: tuple[float, float, float] = (-0.6, -0.45, -0.02)   # reachable box (board frame)
    workspace_hi: tuple[float, float, float] = (0.6, 0.45, 0.45)


@dataclass
class BimanualTrajectory:
    times: np.ndarray          # [T] seconds
    poses: np.ndarray          # [T, 2, 7] (left, right) position + quaternion wxyz
    velocities: np.ndarray     # [T, 2, 6] linear (m/s) + angular (rad/s, board frame)
    stats: dict = field(default_factory=dict)

    def save(self, path) -> None:
        from dgform.core.atomic import save_npz

        save_npz(path, times=self.times, poses=self.poses, velocities=self.velocities)


def validate_waypoints(waypoints, source: str = "<waypoints>", cfg: PlanConfig = PlanConfig()) -> np.ndarray:
    """Check shape, finiteness and reach; positions-only waypoints get the pin's yaw. -> [N, 2, 7]."""
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 3 or w.shape[1] != 2 or w.shape[2] not in (3, 7) or w.shape[0] < 2:
        raise InputError(source, "shape", f"expected waypoints [N, 2, 7] or [N, 2, 3] with N >= 2, got {list(w.shape)}")
    bad = ~np.isfinite(w).all(axis=(1, 2))
    if bad.any():
        raise InputError(source, f"waypoint {int(np.argmax(bad))}", "contains NaN or infinite values")
    lo, hi = np.array(cfg.workspace_lo), np.array(cfg.workspace_hi)
    outside = ((w[..., :3] < lo) | (w[..., :3] > hi)).any(axis=(1, 2))
    if outside.any():
        i = int(np.argmax(outside))
        raise InputError(source, f"waypoint {i}", f"handle position {w[i, :, :3].round(3).tolist()} is out of "
                         f"reach (workspace box {list(cfg.workspace_lo)} .. {list(cfg.workspace_hi)} m in the board frame)")
    if w.shape[2] == 3:
        axis = w[:, 1, :3] - w[:, 0, :3]
        quat = quat_from_yaw(np.arctan2(axis[:, 1], axis[:, 0]))
        return np.concatenate([w, np.repeat(quat[:, None], 2, axis=1)], axis=2)
    norm = np.linalg.norm(w[..., 3:], axis=-1)
    if (norm < 1e-6).any():
        raise InputError(source, f"waypoint {int(np.argmax((norm < 1e-6).any(axis=1)))}", "zero quaternion")
    w[..., 3:] = quat_normalize(w[..., 3:])
    return w


def plan_bimanual(waypoints, cfg: PlanConfig = PlanConfig(),
                  relative_model: RelativeModel | None = None) -> BimanualTrajectory:
    """Waypoints [N, 2, 7] or [N, 2, 3] -> a ``cfg.points`` trajectory at ``cfg.rate_hz``."""
    wp = validate_waypoints(waypoints, cfg=cfg)
    T, dt = cfg.points, 1.0 / cfg.rate_hz
    if T < len(wp):
        raise InputError("<plan>", "points", f"need at least as many points ({T}) as waypoints ({len(wp)})")
    start = time.perf_counter()
    via = via_steps(len(wp), T)
    model = relative_model or rigid_pin_model(cfg.pin_length_m, cfg.rigid_std_m)

    q_ref = wp[0, 1, 3:]
    rot_wp = quat_log(quat_mul(quat_conj(q_ref), wp[:, :, 3:]))                  # [N, 2, 3]
    rot_state = _solve(_stage_problem(rot_wp, via, T, dt, cfg, cfg.via_rot_std_rad,
                                      *_rotation_coupling(T, cfg)), cfg)
    quats = quat_normalize(quat_mul(q_ref, quat_exp(rot_state[:, 0])))           # [T, 2, 4]

    phase = np.linspace(0.0, 1.0, T)
    rel_mean, rel_cov = model.predict(phase)
    R_r = quat_to_matrix(quats[:, 1])
    nu = (R_r @ rel_mean[:, :, None])[:, :, 0]                                   # relative ref, board frame
    W = R_r @ np.linalg.inv(rel_cov) @ R_r.transpose(0, 2, 1) * cfg.coupling_weight  # (R S R^T)^-1
    pos_state = _solve(_stage_problem(wp[:, :, :3], via, T, dt, cfg, cfg.via_pos_std_m, W, nu), cfg)
    solve_ms = (time.perf_counter() - start) * 1e3

    poses = np.concatenate([pos_state[:, 0], quats], axis=-1)
    velocities = np.concatenate([pos_state[:, 1], _angular_velocity(quats, dt)], axis=-1)
    accel = np.diff(pos_state[:, 1], axis=0) / dt if cfg.order == 2 else pos_state[:, 2]
    rel = poses[:, 0, :3] - poses[:, 1, :3]
    stats = {
        "points": T, "duration_s": (T - 1) * dt, "solve_ms": solve_ms,
        "via_error_mm": float(np.linalg.norm(poses[via, :, :3] - wp[:, :, :3], axis=-1).max() * 1e3),
        "via_rot_error_deg": float(np.degrees(np.linalg.norm(
            quat_log(quat_mul(quat_conj(wp[:, :, 3:]), quats[via])), axis=-1).max())),
        "relative_error_mm": float(np.linalg.norm(rel - nu, axis=-1).max() * 1e3),
        "pin_length_error_mm": float(np.abs(np.linalg.norm(rel, axis=-1) - cfg.pin_length_m).max() * 1e3),
        "max_accel": float(np.linalg.norm(accel, axis=-1).max()),
    }
    return BimanualTrajectory(np.arange(T) * dt, poses, velocities, stats)


def via_steps(n_waypoints: int, points: int) -> np.ndarray:
    """Trajectory steps [N] the waypoints are via-points at: evenly spaced, the first at 0, the last at T-1."""
    return np.round(np.linspace(0, points - 1, n_waypoints)).astype(int)


def warm_up(cfg: PlanConfig = PlanConfig()) -> None:
    """Compile the Riccati kernels ``plan_bimanual`` needs (groups of 1 DoF: the sum axes and
    rotations; of 2 or 3: the difference positions, which a yaw-only or a general relative frame
    couples), so ``solve_ms`` measures solving only."""
    compile_kernels(cfg.order, (1, 2, 3))


def _rotation_coupling(T: int, cfg: PlanConfig) -> tuple[np.ndarray, np.ndarray]:
    """Both handles share the pin's orientation: relative rotation 0 with an isotropic precision."""
    W = np.broadcast_to(np.eye(3) / cfg.rot_coupling_std_rad**2, (T, 3, 3))
    return W, np.zeros((T, 3))


_HALF = np.sqrt(0.5) * np.eye(3)
_M = np.block([[_HALF, _HALF], [_HALF, -_HALF]])   # (left, right) <-> (sum, difference); M = M^T = M^-1


def _stage_problem(targets: np.ndarray, via: np.ndarray, T: int, dt: float, cfg: PlanConfig,
                   via_std: float, W: np.ndarray, nu: np.ndarray) -> LqtProblem:
    """One stage's LQT (positions or rotation vectors), stated in sum/difference coordinates.

    In (left, right) coordinates the cost is q |x_h - target_h|^2 at the via-points for each hand
    plus (x_l - x_r - nu)^T W (x_l - x_r - nu) at every step, i.e. precision blocks
    [[W, -W], [-W, W]]. With s = M x this is q I at the via-points plus 2 W on the difference block
    only. targets [N, 2, 3] at steps ``via``; W [T, 3, 3]; nu [T, 3].
    """
    O, D = cfg.order, 6
    q_via = 1.0 / via_std**2
    Q = np.zeros((T, D, D))
    Q[via] = q_via * np.eye(D)
    b = np.zeros((T, D))                                                # (left, right) first
    b[via] = q_via * targets.reshape(len(via), D)
    if cfg.couple:
        Q[:, 3:, 3:] += 2.0 * W
        Wb = (W @ nu[:, :, None])[:, :, 0]
        b[:, :3] += Wb
        b[:, 3:] -= Wb
    b = b @ _M
    final_Q = np.zeros((O * D, O * D))
    final_Q[D:2 * D, D:2 * D] = np.eye(D) / cfg.stop_vel_std**2       # come to rest at the end
    # Start at rest at the product of the first waypoints with the coupling, weighted as along the
    # trajectory: the coupling acts at each of the T / N steps a via-point stands for.
    steps_per_via = T / len(via)
    via_b = q_via * targets[0].reshape(D) @ _M
    start_Q = q_via * np.eye(D) + (Q[0] - q_via * np.eye(D)) * steps_per_via
    start_b = via_b + (b[0] - via_b) * steps_per_via
    x0 = np.zeros(O * D)
    x0[:D] = np.linalg.solve(start_Q, start_b)
    weight = cfg.control_weight if O == 2 else cfg.jerk_weight
    return LqtProblem(x0, Q, b, final_Q, np.zeros(O * D), dt, O, weight * dt)


def _solve(problem: LqtProblem, cfg: PlanConfig) -> np.ndarray:
    """States [T, O, 2, 3] (left, right) of a sum/difference-coordinate stage problem.

    Riccati: in these coordinates, where the cost splits into small groups. Batch oracle: on the
    stacked (left, right) problem, so the oracle also checks the change of coordinates.
    """
    T, O = problem.steps, problem.order
    if cfg.solver == "batch":
        MO = np.kron(np.eye(O), _M)
        stacked = LqtProblem(MO @ problem.x0, _M @ problem.precision @ _M, problem.linear @ _M,
                             MO @ problem.final_precision @ MO, MO @ problem.final_linear,
                             problem.dt, O, problem.control_weight)
        states = solve_batch(stacked)
    else:
        states = solve_riccati(problem).reshape(T, O, 6) @ _M
    return states.reshape(T, O, 2, 3)


def _angular_velocity(quats: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity [T, 2, 3] from a quaternion trajectory: omega = 2 qdot q*."""
    qdot = np.gradient(quats, dt, axis=0)
    return 2.0 * quat_mul(qdot, quat_conj(quats))[..., 1:]

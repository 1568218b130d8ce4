"""Inverse kinematics for both hands at once: damped least squares on Pinocchio's Jacobians.

Joint limits are respected by projecting every step into the limits (minus a small margin); a target
the iteration cannot reach within tolerance is reported as a failure with its residual, never
returned as if it were a solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.robot.curi import CuriScene


@dataclass(frozen=True)
class IKConfig:
    use_torso: bool = False        # also move the 3 torso joints (otherwise they stay where they are)
    damping: float = 0.02          # DLS lambda
    max_iterations: int = 300
    max_step_rad: float = 0.2      # per-iteration joint step clamp
    tol_pos_m: float = 1e-4
    tol_rot_rad: float = 1e-3
    limit_margin_rad: float = 1e-3
    restarts: int = 3              # random joint seeds (fixed rng) tried after the first seed fails


@dataclass
class IKResult:
    q: np.ndarray          # [19] robot joints in scene order
    ok: bool
    error: np.ndarray      # [2, 2] per hand: position error (m), rotation error (rad)
    iterations: int


def solve_ik(scene: CuriScene, targets: np.ndarray, *, q_init: np.ndarray | None = None,
             cfg: IKConfig = IKConfig()) -> IKResult:
    """Robot joints that put the two grasp frames at ``targets`` [2, 7] (left, right).

    Starts from ``q_init`` (default: the home posture); on failure retries from ``cfg.restarts``
    random arm postures and returns the best attempt, flagged ``ok=False`` if none converged.
    """
    q_start = np.array(scene.cfg.home() if q_init is None else q_init, dtype=float)
    best = _dls(scene, targets, q_start, cfg)
    rng = np.random.default_rng(0)
    for _ in range(cfg.restarts):
        if best.ok:
            break
        seed = q_start.copy()
        arms = scene.rig.arm_slice
        seed[arms] = rng.uniform(scene.lower[arms], scene.upper[arms])
        attempt = _dls(scene, targets, seed, cfg)
        if attempt.ok or attempt.error.sum() < best.error.sum():
            best = attempt
    return best


def _dls(scene: CuriScene, targets: np.ndarray, q: np.ndarray, cfg: IKConfig) -> IKResult:
    """One damped least squares run from ``q``."""
    import pinocchio as pin

    model, data = scene.pin_model, scene.pin_data
    targets = np.asarray(targets, dtype=float)
    goal = [pin.SE3(pin.Quaternion(*t[3:7]).normalized().matrix(), t[:3]) for t in targets]
    q = q.copy()
    joints = np.arange(len(scene.joint_names))                        # scene order: torso, head, arms
    arms = joints[scene.rig.arm_slice]
    active = np.r_[joints[scene.rig.torso_slice], arms] if cfg.use_torso else arms
    lo = scene.lower[active] + cfg.limit_margin_rad
    hi = scene.upper[active] - cfg.limit_margin_rad
    q[active] = np.clip(q[active], lo, hi)
    cols = scene.pin_idx[active]                                      # pinocchio v index == q index (revolute)
    eye = np.eye(12)
    for it in range(cfg.max_iterations + 1):
        qp = scene.pin_configuration(q)
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        errs, jacs = [], []
        for frame, g in zip(scene.tcp_frames, goal):
            M = data.oMf[frame]
            err = np.r_[g.translation - M.translation, pin.log3(g.rotation @ M.rotation.T)]
            errs.append(err)
            jacs.append(pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)[:, cols])
        e = np.concatenate(errs)
        error = np.linalg.norm(e.reshape(2, 2, 3), axis=2)
        if (error[:, 0] < cfg.tol_pos_m).all() and (error[:, 1] < cfg.tol_rot_rad).all():
            return IKResult(q, True, error, it)
        if it == cfg.max_iterations:
            break
        J = np.concatenate(jacs)
        dq = J.T @ np.linalg.solve(J @ J.T + cfg.damping**2 * eye, e)
        dq *= min(1.0, cfg.max_step_rad / max(np.abs(dq).max(), 1e-12))
        q[active] = np.clip(q[active] + dq, lo, hi)
    return IKResult(q, False, error, cfg.max_iterations)

"""A 1 kHz Cartesian impedance controller for both CURI arms, tracking a planned handle trajectory.

Per arm, operational-space impedance (as CURI's Cartesian motion controller does, turning Cartesian
targets into joint torques): F = Lambda (a_d + Kp e + Kd (v_d - v)) + payload, tau = J^T F plus
gravity and Coriolis compensation (MuJoCo's bias forces of the same model) and a posture term in the
dynamically consistent nullspace (I - J^T Jbar^T). The torso and head hold their posture with joint
PD. Both arms are handled together as batched [2, ...] arrays: no per-joint Python loops.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dgform.core.errors import InputError
from dgform.core.geometry import matrix_to_quat, quat_conj, quat_log, quat_mul, quat_to_matrix
from dgform.robot.planning.bimanual import BimanualTrajectory
from dgform.core.progress import Progress
from dgform.robot.ik import IKConfig, solve_ik
from dgform.robot.curi import CuriScene


@dataclass(frozen=True)
class ControllerConfig:
    bandwidth_hz: float = 8.0          # Cartesian error dynamics: Kp = w^2, Kd = 2 zeta w
    damping_ratio: float = 1.0
    nullspace_stiffness: float = 20.0  # N m / rad toward the start posture
    nullspace_damping: float = 4.0
    posture_stiffness: float = 3000.0  # torso and head joint PD
    posture_damping: float = 150.0
    lambda_eps: float = 1e-6           # regularises Lambda near singularities
    ik_check_stride: int = 250         # IK reachability check every this many steps
    limit_tol_rad: float = 1e-4        # beyond a joint's range by more than this counts as a violation
    ik: IKConfig = field(default_factory=IKConfig)


@dataclass
class TrackingResult:
    handle_poses: np.ndarray   # [T, 2, 7] actual pin handle poses, board frame
    errors_mm: np.ndarray      # [T, 2] position error to the plan
    qpos: np.ndarray           # [T, nq] MuJoCo state per step (for replay: scene.set_qpos)
    stats: dict


class CartesianImpedance:
    """Joint torques for the current MuJoCo state given the hands' targets at this step."""

    def __init__(self, scene: CuriScene, cfg: ControllerConfig, q_posture: np.ndarray):
        m = scene.model
        self.scene, self.cfg = scene, cfg
        split = scene.rig.split_joints                           # torso + head, arms [2, 7]
        self.body_dofs, self.arm_dofs = split(scene.dof_idx)
        self.body_qpos, self.arm_qpos = split(scene.qpos_idx)
        self.body_act, self.arm_act = split(scene.actuator_of_joint)
        self.q_body0, self.q_arm0 = split(q_posture)
        w = 2 * np.pi * cfg.bandwidth_hz
        self.kp, self.kd = w * w, 2 * cfg.damping_ratio * w
        self.payload = np.zeros((2, 6, 1))
        self.payload[:, 2] = 0.5 * scene.pin_mass * -m.opt.gravity[2]   # each hand carries half the pin
        limit = np.empty(m.nu)
        limit[scene.actuator_of_joint] = scene.torque_limit
        self.limit = limit
        self._jac = np.zeros((2, 6, m.nv))
        self._M = np.zeros((m.nv, m.nv))
        # flat indices of each arm's Jacobian columns and inertia block: one gather per step
        nv = m.nv
        h = np.arange(2)[:, None, None]
        self._j_idx = (h * 6 + np.arange(6)[None, :, None]) * nv + self.arm_dofs[:, None, :]
        self._m_idx = self.arm_dofs[:, :, None] * nv + self.arm_dofs[:, None, :]
        self._eye6 = cfg.lambda_eps * np.eye(6)
        self._ctrl = np.empty(m.nu)
        self._err = np.empty((2, 6, 1))

    def torques(self, pos_d: np.ndarray, R_d: np.ndarray, vel_d: np.ndarray, acc_d: np.ndarray) -> np.ndarray:
        """Actuator commands [nu] for targets: positions [2, 3], rotations [2, 3, 3], twists [2, 6]."""
        import mujoco

        s, m, d, cfg = self.scene, self.scene.model, self.scene.data, self.cfg
        mujoco.mj_jacSite(m, d, self._jac[0, :3], self._jac[0, 3:], s.tcp_sites[0])
        mujoco.mj_jacSite(m, d, self._jac[1, :3], self._jac[1, 3:], s.tcp_sites[1])
        mujoco.mj_fullM(m, d, self._M)
        J = self._jac.reshape(-1)[self._j_idx]                                        # [2, 6, 7]
        JT = J.transpose(0, 2, 1)
        MinvJT = np.linalg.solve(self._M.reshape(-1)[self._m_idx], JT)                # [2, 7, 6]
        Lam = np.linalg.inv(J @ MinvJT + self._eye6)                                  # [2, 6, 6]
        q, qd = d.qpos[self.arm_qpos], d.qvel[self.arm_dofs][:, :, None]             # [2, 7], [2, 7, 1]
        R_err = R_d @ d.site_xmat[s.tcp_sites].reshape(2, 3, 3).transpose(0, 2, 1)   # R_d R^T
        err = self._err
        err[:, :3, 0] = pos_d - d.site_xpos[s.tcp_sites]
        err[:, 3:, 0] = 0.5 * (R_err[:, _VEE_A, _VEE_B] - R_err[:, _VEE_B, _VEE_A])  # sin(angle) * axis
        a = acc_d[:, :, None] + self.kp * err + self.kd * (vel_d[:, :, None] - J @ qd)
        F = Lam @ a + self.payload
        null = (cfg.nullspace_stiffness * (self.q_arm0 - q))[:, :, None] - cfg.nullspace_damping * qd
        null -= JT @ (Lam @ (MinvJT.transpose(0, 2, 1) @ null))                      # (I - J^T Jbar^T)
        tau_arm = (JT @ F + null)[:, :, 0] + d.qfrc_bias[self.arm_dofs]
        ctrl = self._ctrl
        ctrl[self.arm_act] = tau_arm
        ctrl[self.body_act] = (cfg.posture_stiffness * (self.q_body0 - d.qpos[self.body_qpos])
                               - cfg.posture_damping * d.qvel[self.body_dofs] + d.qfrc_bias[self.body_dofs])
        return np.clip(ctrl, -self.limit, self.limit)


_VEE_A = np.array([2, 0, 1])   # vee of the skew part: (R32 - R23, R13 - R31, R21 - R12) / 2
_VEE_B = np.array([1, 2, 0])


def start_configuration(scene: CuriScene, pose: np.ndarray, cfg: ControllerConfig, source: str) -> np.ndarray:
    """IK for the trajectory's first handle poses; unreachable -> InputError naming the step."""
    result = solve_ik(scene, pose, cfg=cfg.ik)
    if not result.ok:
        raise InputError(source, "step 0", f"start handle poses are out of reach for CURI (IK residual "
                         f"{result.error[:, 0].max() * 1e3:.1f} mm, {np.degrees(result.error[:, 1].max()):.1f} deg)")
    return result.q


def count_ik_failures(scene: CuriScene, poses: np.ndarray, q_start: np.ndarray, cfg: ControllerConfig) -> int:
    """Reachability along the plan: IK every ``ik_check_stride`` steps, warm-started from the last."""
    failures, q = 0, q_start
    for pose in poses[::cfg.ik_check_stride]:
        result = solve_ik(scene, pose, q_init=q, cfg=cfg.ik)
        failures += not result.ok
        q = result.q if result.ok else q
    return failures


def track(trajectory: BimanualTrajectory, scene: CuriScene | None = None,
          cfg: ControllerConfig = ControllerConfig(), progress: Progress | None = None,
          source: str = "<trajectory>", strict: bool = False) -> TrackingResult:
    """Execute a planned handle trajectory on CURI in MuJoCo at the model's step (the rig's control rate).

    ``strict`` refuses (InputError, nothing executed) a plan with steps IK cannot reach: a
    deployment must not start a motion it cannot finish; otherwise they are only counted."""
    import mujoco

    scene = scene or CuriScene()
    m, d = scene.model, scene.data
    poses, vel = np.asarray(trajectory.poses), np.asarray(trajectory.velocities)
    T = len(poses)
    dt = float(m.opt.timestep)
    if len(trajectory.times) > 1 and not np.isclose(trajectory.times[1] - trajectory.times[0], dt, rtol=1e-3):
        raise InputError(source, "times", f"trajectory step {trajectory.times[1] - trajectory.times[0]:.4g} s "
                         f"does not match the controller's {dt:.4g} s (plan at {scene.rig.control_rate_hz:g} Hz)")
    q0 = start_configuration(scene, poses[0], cfg, source)
    ik_failures = count_ik_failures(scene, poses, q0, cfg)
    if strict and ik_failures:
        raise InputError(source, "plan", f"{ik_failures} of {len(poses[::cfg.ik_check_stride])} checked steps "
                         "are out of reach for CURI (IK)")
    scene.reset(q0)
    ctl = CartesianImpedance(scene, cfg, q0)
    R_d = quat_to_matrix(poses[:, :, 3:])
    acc = np.gradient(vel, dt, axis=0)
    site_pos = np.empty((T, 2, 3))
    site_mat = np.empty((T, 2, 9))
    qpos = np.empty((T, m.nq))
    start = time.perf_counter()
    for t in range(T):
        mujoco.mj_step1(m, d)
        site_pos[t] = d.site_xpos[scene.handle_sites]
        site_mat[t] = d.site_xmat[scene.handle_sites]
        qpos[t] = d.qpos
        d.ctrl[:] = ctl.torques(poses[t, :, :3], R_d[t], vel[t], acc[t])
        mujoco.mj_step2(m, d)
        if progress is not None and t % 500 == 0:
            progress.update(t, T, "tracking")
    wall = time.perf_counter() - start
    q = qpos[:, scene.qpos_idx]
    violations = int(((q < scene.lower - cfg.limit_tol_rad) | (q > scene.upper + cfg.limit_tol_rad)).any(axis=1).sum())
    handles = np.concatenate([site_pos, matrix_to_quat(site_mat.reshape(T, 2, 3, 3))], axis=2)
    errors = np.linalg.norm(site_pos - poses[:, :, :3], axis=2) * 1e3
    rot_errors = np.linalg.norm(quat_log(quat_mul(quat_conj(poses[:, :, 3:]), handles[:, :, 3:])), axis=2)
    margin = np.minimum(q - scene.lower, scene.upper - q).min()
    stats = {
        "steps": T,
        "tracking_rms_mm": float(np.sqrt(np.mean(errors**2))),
        "tracking_max_mm": float(errors.max()),
        "tracking_rot_max_deg": float(np.degrees(rot_errors.max())),
        "joint_limit_violations": violations,
        "min_limit_margin_rad": float(margin),
        "realtime_factor": T * dt / wall,
        "ik_failures": ik_failures,
    }
    return TrackingResult(handles, errors, qpos, stats)

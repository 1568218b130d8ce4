"""CURI in MuJoCo, with Pinocchio reading the same MJCF (one kinematic source of truth).

``static/curi/curi.xml`` holds the robot (3-DoF torso, two Panda-kinematics arms, pan/tilt head with
the ZED camera), the table with the board and the rolling pin welded to both hands at its handles.
The world frame is the board frame. Each hand's ``*_tcp`` site is the handle frame it holds, so a
planned handle pose is directly the hand's target. The pin, the board and the time step are the
scene's ``Rig``'s, set on the MJCF as it loads; the joints are the rig's groups.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgform.core.camera import Camera, intrinsics
from dgform.core.geometry import matrix_to_quat, quat_to_matrix
from dgform.core.rig import HANDS, RIG, Rig

CURI_XML = Path(__file__).resolve().parents[2] / "static" / "curi" / "curi.xml"


def _rig_model(path: Path, rig: Rig):
    """The MJCF compiled with the rig's pin (capsule and handle sites), board size and control step."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(path))
    spec.option.timestep = 1.0 / rig.control_rate_hz
    spec.geom("pin_geom").size[:2] = rig.pin_radius_m, rig.pin_half_length_m
    for sign, hand in zip((-1.0, 1.0), HANDS):
        spec.site(f"pin_{hand}").pos[0] = sign * rig.pin_half_length_m
    spec.geom("board").size[:2] = rig.board_size_m[0] / 2, rig.board_size_m[1] / 2
    return spec.compile()


@dataclass(frozen=True)
class SceneConfig:
    """Home posture (radians): torso leaning over the table, head looking at the board, arms holding
    the pin level above the dough centre. It seeds IK and is the controller's nullspace posture."""

    torso_home: tuple[float, ...] = (0.0, 0.3, 0.0)
    head_home: tuple[float, ...] = (0.0, 0.45)
    arm_home: tuple[tuple[float, ...], tuple[float, ...]] = (
        (-1.662, 1.214, 1.088, -2.461, 1.996, 2.449, 0.058),
        (1.485, 0.941, -0.964, -2.493, -2.067, 2.195, 1.377),
    )
    camera_width: int = 1280          # ZED 2i HD720
    camera_height: int = 720

    def home(self) -> np.ndarray:
        """The robot joints in scene order (``Rig.joint_names``): torso (3), head (2), left arm (7), right arm (7)."""
        return np.concatenate([self.torso_home, self.head_home, *self.arm_home])


@dataclass
class GeomPoses:
    """Every geom's world pose, for drawing CURI with primitives (MuJoCo geom types by name)."""

    names: list[str]
    types: list[str]
    positions: np.ndarray      # [G, 3]
    quats: np.ndarray          # [G, 4] wxyz
    sizes: np.ndarray          # [G, 3] MuJoCo size parameters
    rgba: np.ndarray           # [G, 4]


@dataclass
class CuriScene:
    path: Path = CURI_XML
    cfg: SceneConfig = field(default_factory=SceneConfig)
    rig: Rig = RIG

    def __post_init__(self):
        import mujoco
        import pinocchio as pin

        self.model = _rig_model(self.path, self.rig)
        self.data = mujoco.MjData(self.model)
        self.pin_model = pin.buildModelFromMJCF(str(self.path))   # the robot's kinematics: no rig part
        self.pin_data = self.pin_model.createData()
        names = self.rig.joint_names
        self.joint_names = names
        jid = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        self.qpos_idx = self.model.jnt_qposadr[jid]                    # robot joints in MuJoCo qpos
        self.dof_idx = self.model.jnt_dofadr[jid]
        self.pin_idx = np.array([self.pin_model.idx_qs[self.pin_model.getJointId(n)] for n in names])
        self.lower = self.model.jnt_range[jid, 0].copy()
        self.upper = self.model.jnt_range[jid, 1].copy()
        actuated = self.model.actuator_trnid[:, 0]
        self.actuator_of_joint = np.array([int(np.flatnonzero(actuated == j)[0]) for j in jid])
        self.torque_limit = self.model.actuator_ctrlrange[self.actuator_of_joint, 1].copy()
        site = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, n)
        self.tcp_sites = np.array([site(f"{h}_tcp") for h in HANDS])
        self.handle_sites = np.array([site(f"pin_{h}") for h in HANDS])
        self.tcp_frames = [self.pin_model.getFrameId(f"{h}_tcp") for h in HANDS]
        pin_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "pin")
        self.pin_qpos = self.model.jnt_qposadr[self.model.body_jntadr[pin_body]]
        self.pin_mass = float(self.model.body_mass[pin_body])
        self.pin_half_length = float(np.abs(self.model.site_pos[self.handle_sites[0], 0]))
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "zed")
        self.reset()

    # --- state ---------------------------------------------------------------------------------
    def reset(self, q: np.ndarray | None = None) -> None:
        """Set the robot joints (scene order, default home), at rest, with the pin in both hands."""
        import mujoco

        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_idx] = self.cfg.home() if q is None else q
        mujoco.mj_kinematics(self.model, self.data)
        left = self.tcp_poses()[0]                                    # the pin centre is L/2 along +x
        R = quat_to_matrix(left[3:])
        self.data.qpos[self.pin_qpos:self.pin_qpos + 3] = left[:3] + R[:, 0] * self.pin_half_length
        self.data.qpos[self.pin_qpos + 3:self.pin_qpos + 7] = left[3:]
        mujoco.mj_forward(self.model, self.data)

    def set_qpos(self, qpos: np.ndarray) -> None:
        """Show a recorded MuJoCo state (e.g. ``TrackingResult.qpos[t]``): positions only, no physics."""
        import mujoco

        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.qpos_idx].copy()

    def _site_poses(self, sites: np.ndarray) -> np.ndarray:
        pos = self.data.site_xpos[sites]
        quat = matrix_to_quat(self.data.site_xmat[sites].reshape(-1, 3, 3))
        return np.concatenate([pos, quat], axis=1)

    def tcp_poses(self) -> np.ndarray:
        """Hands' grasp frames [2, 7] (left, right) in the board frame."""
        return self._site_poses(self.tcp_sites)

    def handle_poses(self) -> np.ndarray:
        """The rolling pin's handle frames [2, 7] (left, right) in the board frame."""
        return self._site_poses(self.handle_sites)

    # --- kinematics (Pinocchio) ----------------------------------------------------------------
    def pin_configuration(self, q: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        qp = pin.neutral(self.pin_model)
        qp[self.pin_idx] = q
        return qp

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """Hands' grasp frames [2, 7] for robot joints ``q`` (scene order), by Pinocchio."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.pin_model, self.pin_data, self.pin_configuration(q))
        T = np.stack([self.pin_data.oMf[f].homogeneous for f in self.tcp_frames])
        return np.concatenate([T[:, :3, 3], matrix_to_quat(T[:, :3, :3])], axis=1)

    # --- for the app and synthetic recordings --------------------------------------------------
    def head_camera(self, width: int | None = None, height: int | None = None) -> Camera:
        """The head's ZED as a dgform Camera (OpenCV axes) at the current posture."""
        w = width or self.cfg.camera_width
        h = height or self.cfg.camera_height
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[self.camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = self.data.cam_xpos[self.camera_id]
        return Camera(intrinsics(w, h, float(self.model.cam_fovy[self.camera_id])), T, w, h)

    def geom_poses(self) -> GeomPoses:
        import mujoco

        m, d = self.model, self.data
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}" for i in range(m.ngeom)]
        types = [mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower() for t in m.geom_type]
        rgba = m.geom_rgba.copy()
        has_mat = m.geom_matid >= 0
        rgba[has_mat] = m.mat_rgba[m.geom_matid[has_mat]]
        return GeomPoses(names, types, d.geom_xpos.copy(), matrix_to_quat(d.geom_xmat.reshape(-1, 3, 3)),
                         m.geom_size.copy(), rgba)

"""Rolling-pin kinematics on the host (numpy, float64, board frame, metres).

The pin state per env is its centre, its yaw about z and its barrel's roll angle. Two ways to command
it, both limited per step by ``PinConfig``:

* low-level (roll, yaw, height) in [-1, 1]: roll turns the barrel by ``roll * max_roll`` and, rolling
  without slipping, moves the centre by that angle times the radius along ``up x axis``; yaw turns
  the axis by ``yaw * max_yaw``; height moves the centre by ``height * max_dz_m``;
* handle targets: the desired next positions of the left and right handles (the pin ends, the
  paper's manipulator nodes) are projected onto that motion: yaw toward the targets' direction,
  the centre toward their midpoint along the rolling direction (the along-axis part is dropped,
  as a rolling pin cannot slide sideways while rolling) and vertically toward their mean height.

After the limits, the centre is clipped to the workspace and kept above the board; the roll is then
recomputed from the translation that actually happened, so the barrel never slips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.sim.config import PinConfig

LIFT = np.array([0.0, 0.0, 1.0])
"""The low-level action (roll, yaw, height) that lifts the pin at full speed and moves nothing else."""


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def pin_axis(yaw: np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=float)
    return np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)


def roll_direction(yaw: np.ndarray) -> np.ndarray:
    """up x axis: where a positive roll moves the pin (+y at yaw 0, away from the robot)."""
    yaw = np.asarray(yaw, dtype=float)
    return np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=-1)


@dataclass
class PinMotion:
    """One step's motion per env: translation (m), yaw and roll increments (rad)."""

    d_centre: np.ndarray  # [B, 3]
    d_yaw: np.ndarray  # [B]
    d_roll: np.ndarray  # [B]


def handle_poses_of(centre: np.ndarray, yaw: np.ndarray, cfg: PinConfig) -> np.ndarray:
    """[B, 2, 7]: left/right handle positions (centre -/+ half_length * axis) + the yaw's wxyz quaternion
    (handles do not spin with the barrel)."""
    yaw = np.asarray(yaw, dtype=float)
    off = cfg.half_length_m * pin_axis(yaw)
    pos = np.stack([centre - off, centre + off], axis=1)
    z = np.zeros_like(yaw)
    q = np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)
    return np.concatenate([pos, np.repeat(q[:, None, :], 2, axis=1)], axis=-1)


def pin_from_handles(handle_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre [B, 3] and yaw [B] of pins whose handles are at ``handle_poses`` [B, 2, >=3]."""
    pos = np.asarray(handle_poses, dtype=np.float64)[..., :3]
    span = pos[:, 1] - pos[:, 0]
    return pos.mean(axis=1), np.arctan2(span[:, 1], span[:, 0])


def lowlevel_from_targets(centre: np.ndarray, yaw: np.ndarray, targets: np.ndarray, cfg: PinConfig) -> np.ndarray:
    """Project handle targets [B, 2, 3] onto the pin's (roll, yaw, height) action [B, 3], unclipped."""
    mid = targets.mean(axis=1)
    span = targets[:, 1] - targets[:, 0]
    d_yaw = wrap_angle(np.arctan2(span[:, 1], span[:, 0]) - yaw)
    yaw_mid = yaw + 0.5 * np.clip(d_yaw, -cfg.max_yaw, cfg.max_yaw)
    d = mid - centre
    along = np.einsum("bi,bi->b", d, roll_direction(yaw_mid))
    return np.stack([along / (cfg.max_roll * cfg.radius_m), d_yaw / cfg.max_yaw, d[:, 2] / cfg.max_dz_m], axis=-1)


def move_pin(centre: np.ndarray, yaw: np.ndarray, actions: np.ndarray, cfg: PinConfig) -> PinMotion:
    """The motion one (roll, yaw, height) action [B, 3] makes: clipped to [-1, 1] and the per-step
    limits, the centre kept in the workspace and above the board, the roll recomputed from the
    translation that happened (no slip)."""
    a = np.clip(actions, -1.0, 1.0)
    d_yaw = a[:, 1] * cfg.max_yaw
    direction = roll_direction(yaw + 0.5 * d_yaw)
    want = centre + direction * (a[:, 0] * cfg.max_roll * cfg.radius_m)[:, None]
    want[:, 2] += a[:, 2] * cfg.max_dz_m
    new = want.copy()
    new[:, :2] = np.clip(want[:, :2], -cfg.workspace_half_m, cfg.workspace_half_m)
    new[:, 2] = np.clip(want[:, 2], cfg.radius_m, cfg.max_height_m)
    d_centre = new - centre
    return PinMotion(d_centre=d_centre, d_yaw=d_yaw, d_roll=np.einsum("bi,bi->b", d_centre, direction) / cfg.radius_m)


def start_centre(points: np.ndarray, cfg: PinConfig) -> np.ndarray:
    """The pin's initial centre [B, 3] over doughs given by points [B, N, 3] (particles, or a graph's
    nodes): over the middle of their footprint, ``start_depth_m`` into their top (the paper's pin
    reset between short horizons; the real robot starts each rollout from the same pose)."""
    pts = np.asarray(points, dtype=np.float64)
    centre = np.zeros((len(pts), 3))
    centre[:, :2] = 0.5 * (pts[:, :, :2].min(axis=1) + pts[:, :, :2].max(axis=1))
    centre[:, 2] = np.maximum(pts[:, :, 2].max(axis=1) - cfg.start_depth_m + cfg.radius_m, cfg.radius_m)
    return centre


def executed_handle_poses(handle_poses: np.ndarray, targets: np.ndarray, cfg: PinConfig) -> np.ndarray:
    """The one action semantics: handle poses [B, 2, 7] the pin reaches when commanded to handle
    targets [B, 2, 3] from ``handle_poses`` (rigid pin, rolling without slipping, per-step limits).

    ``DoughEnv.step`` executes exactly this; the model-based rollout calls it on its imagined poses,
    so the transition model is trained and queried on poses the pin can take.
    """
    centre, yaw = pin_from_handles(handle_poses)
    m = move_pin(centre, yaw, lowlevel_from_targets(centre, yaw, np.asarray(targets, np.float64), cfg), cfg)
    return handle_poses_of(centre + m.d_centre, yaw + m.d_yaw, cfg)


class PinState:
    """Poses of B pins, with the per-step limits of one ``PinConfig``."""

    def __init__(self, cfg: PinConfig, n_envs: int):
        self.cfg = cfg
        self.centre = np.zeros((n_envs, 3))
        self.yaw = np.zeros(n_envs)
        self.roll = np.zeros(n_envs)

    def set(self, ids: np.ndarray, centre: np.ndarray, yaw: np.ndarray) -> None:
        self.centre[ids] = centre
        self.yaw[ids] = yaw
        self.roll[ids] = 0.0

    def handle_positions(self) -> np.ndarray:
        """[B, 2, 3]: left (centre - half_length * axis) and right handle positions."""
        return self.handle_poses()[..., :3]

    def handle_poses(self) -> np.ndarray:
        """[B, 2, 7]: handle positions + quaternion wxyz of the pin's yaw (handles do not spin)."""
        return handle_poses_of(self.centre, self.yaw, self.cfg)

    def lowlevel_from_handles(self, targets: np.ndarray) -> np.ndarray:
        """Project handle targets [B, 2, 3] onto the pin's (roll, yaw, height) action, unclipped.

        The projection reads the pin's pose from its handle poses, exactly as ``executed_handle_poses``
        does, so the env and the imagined rollout execute the same numbers."""
        centre, yaw = pin_from_handles(self.handle_poses())
        return lowlevel_from_targets(centre, yaw, targets, self.cfg)

    def apply(self, actions: np.ndarray) -> PinMotion:
        """Clip low-level actions to [-1, 1], move the pins and return the motion that happened."""
        centre, yaw = pin_from_handles(self.handle_poses())
        m = move_pin(centre, yaw, actions, self.cfg)
        self.centre = centre + m.d_centre
        self.yaw = yaw + m.d_yaw
        self.roll = self.roll + m.d_roll
        return m


def capsule_sdf(points: np.ndarray, centre: np.ndarray, yaw: np.ndarray, radius: float,
                half_length: float) -> np.ndarray:
    """Signed distance of points [B, N, 3] to each env's pin capsule, [B, N]."""
    axis = pin_axis(yaw)[:, None, :]
    rel = points - centre[:, None, :]
    t = np.clip(np.sum(rel * axis, axis=-1, keepdims=True), -half_length, half_length)
    return np.linalg.norm(rel - t * axis, axis=-1) - radius

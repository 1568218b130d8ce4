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
        off = self.cfg.half_length_m * pin_axis(self.yaw)
        return np.stack([self.centre - off, self.centre + off], axis=1)

    def handle_poses(self) -> np.ndarray:
        """[B, 2, 7]: handle positions + quaternion wxyz of the pin's yaw (handles do not spin)."""
        pos = self.handle_positions()
        q = np.stack([np.cos(self.yaw / 2), np.zeros_like(self.yaw), np.zeros_like(self.yaw),
                      np.sin(self.yaw / 2)], axis=-1)
        return np.concatenate([pos, np.repeat(q[:, None, :], 2, axis=1)], axis=-1)

    def lowlevel_from_handles(self, targets: np.ndarray) -> np.ndarray:
        """Project handle targets [B, 2, 3] onto the pin's (roll, yaw, height) action, unclipped."""
        c = self.cfg
        mid = targets.mean(axis=1)
        span = targets[:, 1] - targets[:, 0]
        d_yaw = wrap_angle(np.arctan2(span[:, 1], span[:, 0]) - self.yaw)
        yaw_mid = self.yaw + 0.5 * np.clip(d_yaw, -c.max_yaw, c.max_yaw)
        d = mid - self.centre
        along = np.einsum("bi,bi->b", d, roll_direction(yaw_mid))
        return np.stack([along / (c.max_roll * c.radius_m), d_yaw / c.max_yaw, d[:, 2] / c.max_dz_m], axis=-1)

    def apply(self, actions: np.ndarray) -> PinMotion:
        """Clip low-level actions to [-1, 1], move the pins and return the motion that happened."""
        c = self.cfg
        a = np.clip(actions, -1.0, 1.0)
        d_yaw = a[:, 1] * c.max_yaw
        direction = roll_direction(self.yaw + 0.5 * d_yaw)
        want = self.centre + direction * (a[:, 0] * c.max_roll * c.radius_m)[:, None]
        want[:, 2] += a[:, 2] * c.max_dz_m
        new = want.copy()
        new[:, :2] = np.clip(want[:, :2], -c.workspace_half_m, c.workspace_half_m)
        new[:, 2] = np.clip(want[:, 2], c.radius_m, c.max_height_m)
        d_centre = new - self.centre
        d_roll = np.einsum("bi,bi->b", d_centre, direction) / c.radius_m
        self.centre = new
        self.yaw = self.yaw + d_yaw
        self.roll = self.roll + d_roll
        return PinMotion(d_centre=d_centre, d_yaw=d_yaw, d_roll=d_roll)


def capsule_sdf(points: np.ndarray, centre: np.ndarray, yaw: np.ndarray, radius: float,
                half_length: float) -> np.ndarray:
    """Signed distance of points [B, N, 3] to each env's pin capsule, [B, N]."""
    axis = pin_axis(yaw)[:, None, :]
    rel = points - centre[:, None, :]
    t = np.clip(np.sum(rel * axis, axis=-1, keepdims=True), -half_length, half_length)
    return np.linalg.norm(rel - t * axis, axis=-1) - radius

"""The action: a displacement of the two handles, and its map to next handle poses and back.

``action`` [B,6] = (left dx, dy, dz, right dx, dy, dz) in units of ``ActionConfig`` (one step's
reach); next handle poses [B,2,7] are the current positions plus ``action * scale`` with the
orientation of the pin's yaw (the direction left -> right), as ``PinState.handle_poses`` reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dgform.core.errors import require
from dgform.core.rig import FromRig, rig_field
from dgform.sim.config import PinConfig

ACTION_DIM = 6


@dataclass(frozen=True)
class ActionConfig(FromRig):
    """The action is a displacement of the two handles (left, right: dx, dy, dz each), in units of
    the pin's per-step limits, so a unit-variance Gaussian explores about one step's reach.

    The next handle poses (the paper's next manipulator node features) are the current ones plus
    ``action * scale``; their orientation is the yaw of the left -> right span.
    """

    step_xy_m: float = rig_field(lambda rig: PinConfig.from_rig(rig).max_roll * rig.pin_radius_m)
    """PinConfig.max_roll * radius_m: the farthest the pin rolls in one step."""
    step_z_m: float = rig_field(lambda rig: PinConfig.from_rig(rig).max_dz_m)
    """PinConfig.max_dz_m."""
    demo_clip: float = 3.0
    """Demonstrated displacements are clipped to +-clip (demos may be recorded at a lower rate)."""

    def __post_init__(self) -> None:
        require(self.step_xy_m > 0 and self.step_z_m > 0, "ActionConfig", "step_xy_m/step_z_m", "must be > 0")
        require(self.demo_clip > 0, "ActionConfig", "demo_clip", "must be > 0")


def _scale(cfg: ActionConfig, like: torch.Tensor) -> torch.Tensor:
    return like.new_tensor([cfg.step_xy_m, cfg.step_xy_m, cfg.step_z_m])


def yaw_quaternion(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """wxyz quaternion [B,4] of the yaw of the span left -> right (about board z)."""
    d = right - left
    yaw = torch.atan2(d[..., 1], d[..., 0])
    z = torch.zeros_like(yaw)
    return torch.stack([torch.cos(yaw / 2), z, z, torch.sin(yaw / 2)], dim=-1)


def handles_from_action(manip: torch.Tensor, action: torch.Tensor, cfg: ActionConfig) -> torch.Tensor:
    """Next handle poses [B,2,7] from poses [B,2,7] and actions [B,6]."""
    pos = manip[..., :3] + action.reshape(*action.shape[:-1], 2, 3) * _scale(cfg, action)
    q = yaw_quaternion(pos[..., 0, :], pos[..., 1, :])
    return torch.cat([pos, q.unsqueeze(-2).expand(*q.shape[:-1], 2, 4)], dim=-1)


def action_from_handles(manip: torch.Tensor, next_manip: torch.Tensor, cfg: ActionConfig) -> torch.Tensor:
    """The (clipped) action [B,6] that moves handles from ``manip`` to ``next_manip`` (demonstrations)."""
    a = (next_manip[..., :3] - manip[..., :3]) / _scale(cfg, manip)
    return a.clamp(-cfg.demo_clip, cfg.demo_clip).reshape(*manip.shape[:-2], ACTION_DIM)

"""Observation batches the agents read, and the fixed feature normalisation.

One ``Obs`` type for every representation of Table 2 so the PPO buffer and the update are shared:
``obj`` [B,9,4] object graph, ``manip`` [B,2,7] handle poses, ``goal`` [B,9,4] goal graph (every
policy is goal-conditioned), ``particles`` [B,N,6] positions and velocities (PPO-f), ``rgbd`` [B,4,H,W] and ``goal_rgbd``
[B,4,H,W] (DiffSkill). Fields a representation does not use are None. Raw units: board frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch

from dgform.learn.config import FeatureNorm


@dataclass
class Obs:
    obj: torch.Tensor
    manip: torch.Tensor
    goal: torch.Tensor
    particles: torch.Tensor | None = None
    rgbd: torch.Tensor | None = None
    goal_rgbd: torch.Tensor | None = None

    def _map(self, fn) -> "Obs":
        return Obs(**{f.name: None if getattr(self, f.name) is None else fn(getattr(self, f.name))
                      for f in fields(self)})

    def __getitem__(self, idx) -> "Obs":
        return self._map(lambda t: t[idx])

    def __len__(self) -> int:
        return self.obj.shape[0]

    def with_graph(self, obj: torch.Tensor, manip: torch.Tensor) -> "Obs":
        return replace(self, obj=obj, manip=manip)

    @staticmethod
    def stack(items: list["Obs"]) -> "Obs":
        """[T] observations of [B] envs -> one batch of T*B (time-major)."""
        out = {}
        for f in fields(Obs):
            vals = [getattr(o, f.name) for o in items]
            out[f.name] = None if vals[0] is None else torch.cat(vals)
        return Obs(**out)


def norm_obj(x: torch.Tensor, n: FeatureNorm) -> torch.Tensor:
    """Object / goal node features (x, y, height, depth) -> O(1)."""
    scale = x.new_tensor([n.xy_m, n.xy_m, n.height_m, n.depth_m])
    offset = x.new_tensor([0.0, 0.0, 0.0, n.depth_offset_m])
    return (x - offset) / scale


def denorm_obj(z: torch.Tensor, n: FeatureNorm) -> torch.Tensor:
    scale = z.new_tensor([n.xy_m, n.xy_m, n.height_m, n.depth_m])
    offset = z.new_tensor([0.0, 0.0, 0.0, n.depth_offset_m])
    return z * scale + offset


def norm_manip(x: torch.Tensor, n: FeatureNorm) -> torch.Tensor:
    """Handle poses (x, y, z, qw, qx, qy, qz): positions scaled, the unit quaternion kept."""
    scale = x.new_tensor([n.xy_m, n.xy_m, n.height_m, 1.0, 1.0, 1.0, 1.0])
    return x / scale


def norm_points(x: torch.Tensor, n: FeatureNorm) -> torch.Tensor:
    """Particle states [B,N,6] (position, velocity) -> O(1)."""
    v = n.velocity_mps
    return x / x.new_tensor([n.xy_m, n.xy_m, n.height_m, v, v, v])

"""Observation batches: what the task shows a learner, one type for every representation of Table 2.

``obj`` [B,9,4] object graph, ``manip`` [B,2,7] handle poses, ``goal`` [B,9,4] goal graph (every
policy is goal-conditioned), ``particles`` [B,N,6] positions and velocities (PPO-f), ``rgbd`` [B,4,H,W]
and ``goal_rgbd`` [B,4,H,W] (DiffSkill). Fields a representation does not use are None. Raw units:
board frame, metres. One type, so the PPO buffer and the update are shared by every method.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch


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

    def to(self, device) -> "Obs":
        return self._map(lambda t: t.to(device))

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

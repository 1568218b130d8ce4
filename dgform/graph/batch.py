"""The one batched graph type: ``Obs``, what the dataset, the task, the agents and imitation exchange.

A batch of B heterogeneous graphs (paper Section III-A) as dense torch tensors, not per-sample
objects, because every frame has the same structure:
- ``obj`` [B,9,4]: object nodes (x, y, height, raw depth), node 0 the centre, 1..8 the crossings;
- ``manip`` [B,2,7]: manipulator nodes, the left and right handle poses (position + quaternion wxyz);
- ``goal`` [B,9,4]: the goal shape's object graph (every policy is goal-conditioned).
The typed adjacency is the paper's fixed graph, shared by every batch, so it is not stored per batch:
``object_adjacency()`` (object <-> object, ``EDGES_OO``) and ``manipulator_adjacency()`` (every
manipulator node to every object node). PPO-Ho's homogeneous graph is the object part of the same
batch (its network reads ``obj`` and ``goal`` only).

The class is called ``Obs`` because it is a batch of observations: besides the graph it carries the
other state representations of Table 2, None where a representation is not used: ``particles``
[B,N,6] positions and velocities (PPO-f), ``rgbd`` and ``goal_rgbd`` [B,4,H,W] (DiffSkill). One
type, so the PPO buffer and the update are shared by every method. Raw units: board frame, metres.
It lives in the graph package (below the dataset and the task) so that ``DynamicGraph.batch()``
can return it; the graph code itself stays free of torch except for this module.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch

from dgform.graph.abstraction import EDGES_OO, N_OBJECT_NODES

N_MANIPULATOR_NODES = 2
POSE_DIM = 7
"""Manipulator node features: position (3) + unit quaternion wxyz (4)."""


def object_adjacency() -> torch.Tensor:
    """Symmetric 0/1 [9,9] object-object adjacency (no self loops)."""
    a = torch.zeros(N_OBJECT_NODES, N_OBJECT_NODES)
    i, j = torch.tensor(EDGES_OO).T
    a[i, j] = 1.0
    a[j, i] = 1.0
    return a


def manipulator_adjacency() -> torch.Tensor:
    """0/1 [2,9] manipulator -> object adjacency: fully connected (its transpose is object -> manipulator)."""
    return torch.ones(N_MANIPULATOR_NODES, N_OBJECT_NODES)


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

    def to(self, device) -> "Obs":
        return self._map(lambda t: t.to(device))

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

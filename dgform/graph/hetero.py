"""Batched graph tensors (torch): the heterogeneous graph of DGform/PPO-He and the homogeneous
object-only graph of PPO-Ho (paper Section III-A).

Dense, not per-sample objects: node features are [B, nodes, F] tensors and the typed adjacency is
shared by the batch, because every frame has the same 9 object nodes and 2 manipulator nodes.
- object nodes: 9 x (x, y, height, raw depth); edges centre-boundary and boundary ring (``EDGES_OO``)
- manipulator nodes: left and right handle poses, 2 x (x, y, z, qw, qx, qy, qz)
- goal object nodes (optional): the goal shape's 9-node graph, same features as the object nodes
- manipulator <-> object edges: fully connected, one adjacency per direction.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
import torch

from dgform.graph.abstraction import EDGES_OO, N_FEATURES, N_OBJECT_NODES

N_MANIPULATOR_NODES = 2
POSE_DIM = 7


def object_adjacency() -> torch.Tensor:
    """Symmetric 0/1 [9,9] object-object adjacency (no self loops)."""
    a = torch.zeros(N_OBJECT_NODES, N_OBJECT_NODES)
    i, j = torch.tensor(EDGES_OO).T
    a[i, j] = 1.0
    a[j, i] = 1.0
    return a


def _tensor(x, name: str, shape: tuple[int, ...]) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.from_numpy(np.asarray(x, dtype=np.float32))
    t = t.to(torch.float32)
    if t.ndim == len(shape) - 1:
        t = t.unsqueeze(0)
    if tuple(t.shape[1:]) != shape[1:]:
        raise ValueError(f"HeteroGraph.{name} must be [B,{','.join(map(str, shape[1:]))}], got {list(t.shape)}")
    return t


@dataclass
class HomoGraph:
    """Object-only graph for PPO-Ho: x [B,9,4] (and goal [B,9,4] or None), adjacency [9,9]."""

    x: torch.Tensor
    goal: torch.Tensor | None
    adj: torch.Tensor

    def to(self, device) -> "HomoGraph":
        return HomoGraph(self.x.to(device), None if self.goal is None else self.goal.to(device), self.adj.to(device))


@dataclass
class HeteroGraph:
    """``HeteroGraph(obj, manip, goal=None)``: arrays or tensors, [B,...] or one frame without the
    batch axis; the typed adjacency is filled in (the paper's fixed graph) unless given."""

    obj: torch.Tensor
    """[B,9,4] object node features."""
    manip: torch.Tensor
    """[B,2,7] manipulator node features (left, right handle poses)."""
    goal: torch.Tensor | None = None
    """[B,9,4] goal object node features, or None (a single [9,4] goal is shared by the batch)."""
    adj_oo: torch.Tensor | None = None
    """[9,9] object-object."""
    adj_mo: torch.Tensor | None = None
    """[2,9] manipulator -> object."""
    adj_om: torch.Tensor | None = None
    """[9,2] object -> manipulator."""

    def __post_init__(self):
        o = _tensor(self.obj, "obj", (0, N_OBJECT_NODES, N_FEATURES))
        m = _tensor(self.manip, "manip", (0, N_MANIPULATOR_NODES, POSE_DIM)).to(o.device)
        if m.shape[0] != o.shape[0]:
            raise ValueError(f"HeteroGraph: {o.shape[0]} object frames but {m.shape[0]} manipulator frames")
        g = self.goal
        if g is not None:
            g = _tensor(g, "goal", (0, N_OBJECT_NODES, N_FEATURES)).to(o.device)
            if g.shape[0] == 1 and o.shape[0] != 1:
                g = g.expand(o.shape[0], -1, -1)
            if g.shape[0] != o.shape[0]:
                raise ValueError(f"HeteroGraph: {o.shape[0]} object frames but {g.shape[0]} goal frames")
        self.obj, self.manip, self.goal = o, m, g
        if self.adj_oo is None:
            self.adj_oo = object_adjacency().to(o.device)
        if self.adj_mo is None:
            self.adj_mo = torch.ones(N_MANIPULATOR_NODES, N_OBJECT_NODES, device=o.device)
        if self.adj_om is None:
            self.adj_om = self.adj_mo.T.contiguous()

    @classmethod
    def build(cls, obj, manip, goal=None) -> "HeteroGraph":
        """The graph batch of these node features with the paper's fixed adjacency."""
        return cls(obj, manip, goal)

    @property
    def batch_size(self) -> int:
        return self.obj.shape[0]

    def __len__(self) -> int:
        return self.batch_size

    def __getitem__(self, idx) -> "HeteroGraph":
        """Batch slicing/indexing (an int keeps the batch axis)."""
        if isinstance(idx, int):
            idx = slice(idx, idx + 1 if idx != -1 else None)
        return replace(self, obj=self.obj[idx], manip=self.manip[idx],
                       goal=None if self.goal is None else self.goal[idx])

    @staticmethod
    def stack(graphs: Sequence["HeteroGraph"]) -> "HeteroGraph":
        """Concatenate batches (all with or all without goals)."""
        if not graphs:
            raise ValueError("HeteroGraph.stack needs at least one graph")
        goals = [g.goal for g in graphs]
        if any(x is None for x in goals) and not all(x is None for x in goals):
            raise ValueError("HeteroGraph.stack: either every graph has a goal or none has")
        first = graphs[0]
        return replace(first, obj=torch.cat([g.obj for g in graphs]), manip=torch.cat([g.manip for g in graphs]),
                       goal=None if goals[0] is None else torch.cat(goals))

    def to(self, device) -> "HeteroGraph":
        return HeteroGraph(self.obj.to(device), self.manip.to(device),
                           None if self.goal is None else self.goal.to(device),
                           self.adj_oo.to(device), self.adj_mo.to(device), self.adj_om.to(device))

    def homogeneous(self) -> HomoGraph:
        """The object-only sub-graph (manipulator nodes and their edges dropped)."""
        return HomoGraph(self.obj, self.goal, self.adj_oo)

    def edge_index(self, kind: str = "oo") -> torch.Tensor:
        """[2,E] (source, target) index pairs of one edge type: 'oo', 'mo' or 'om'."""
        a = {"oo": self.adj_oo, "mo": self.adj_mo, "om": self.adj_om}[kind]
        return a.nonzero().T

"""Graph convolutions in plain torch on the dense, typed adjacency of ``dgform.graph.batch``.

The structure (9 object nodes, 2 manipulator nodes) is the same for every frame, so the normalised
adjacency matrices are fixed buffers and a layer is a few batched matmuls.

- ``HeteroGCNLayer``: one weight per relation (an R-GCN over the paper's edge types):
  object <- object through the Kipf-normalised ring/centre adjacency with self loops
  (D^-1/2 (A + I) D^-1/2), object <- manipulator and manipulator <- object as a mean over the
  (fully connected) neighbours, manipulator <- itself through its own weight. ``manip_pool="max"``
  takes the manipulator <- object messages' elementwise max instead: a handle can then single out one
  node (where to roll next), which a mean over all nine blurs.
- ``GCNLayer``: the homogeneous object-only version (PPO-Ho).
"""

from __future__ import annotations

import torch
from torch import nn

from dgform.graph.batch import manipulator_adjacency, object_adjacency
from dgform.learn.registry import ManipPool


def kipf_normalised(a: torch.Tensor) -> torch.Tensor:
    """D^-1/2 (A + I) D^-1/2 of a symmetric 0/1 adjacency."""
    a = a + torch.eye(a.shape[0], dtype=a.dtype)
    d = a.sum(dim=1).rsqrt()
    return d[:, None] * a * d[None, :]


def mean_aggregation(a: torch.Tensor) -> torch.Tensor:
    """Row-normalised [targets, sources] matrix from a [sources, targets] 0/1 adjacency."""
    t = a.T
    return t / t.sum(dim=1, keepdim=True).clamp(min=1.0)


class GCNLayer(nn.Module):
    def __init__(self, d_in: int, d_out: int):
        super().__init__()
        self.lin = nn.Linear(d_in, d_out)
        self.register_buffer("a_oo", kipf_normalised(object_adjacency()))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.a_oo @ self.lin(h)


class HeteroGCNLayer(nn.Module):
    def __init__(self, d_obj: int, d_manip: int, d_out: int, manip_pool: ManipPool = "mean"):
        super().__init__()
        self.manip_pool = manip_pool
        self.oo = nn.Linear(d_obj, d_out)
        self.mo = nn.Linear(d_manip, d_out, bias=False)
        self.om = nn.Linear(d_obj, d_out)
        self.mm = nn.Linear(d_manip, d_out, bias=False)
        mo = manipulator_adjacency()
        self.register_buffer("a_oo", kipf_normalised(object_adjacency()))
        self.register_buffer("a_mo", mean_aggregation(mo))  # [9 objects, 2 manipulators]
        self.register_buffer("a_om", mean_aggregation(mo.T))  # [2 manipulators, 9 objects]

    def forward(self, h_obj: torch.Tensor, h_manip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        obj = self.a_oo @ self.oo(h_obj) + self.a_mo @ self.mo(h_manip)
        msg = self.om(h_obj)
        if self.manip_pool == "max":  # every manipulator node neighbours every object node
            pooled = msg.max(dim=-2, keepdim=True).values
        else:
            pooled = self.a_om @ msg
        return obj, self.mm(h_manip) + pooled


class HeteroGCN(nn.Module):
    """Stacked ``HeteroGCNLayer`` with tanh between layers: node features -> node hidden features."""

    def __init__(self, d_obj: int, d_manip: int, hidden: int, layers: int, manip_pool: ManipPool = "mean"):
        super().__init__()
        dims = [(d_obj, d_manip)] + [(hidden, hidden)] * (layers - 1)
        self.layers = nn.ModuleList(HeteroGCNLayer(do, dm, hidden, manip_pool) for do, dm in dims)

    def forward(self, h_obj: torch.Tensor, h_manip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        for layer in self.layers:
            h_obj, h_manip = layer(h_obj, h_manip)
            h_obj, h_manip = torch.tanh(h_obj), torch.tanh(h_manip)
        return h_obj, h_manip


class GCN(nn.Module):
    def __init__(self, d_in: int, hidden: int, layers: int):
        super().__init__()
        self.layers = nn.ModuleList(GCNLayer(d_in if i == 0 else hidden, hidden) for i in range(layers))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            h = torch.tanh(layer(h))
        return h

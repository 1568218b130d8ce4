"""The fixed feature normalisation of observations (``dgform.graph.batch.Obs``) into network inputs."""

from __future__ import annotations

import torch

from dgform.learn.config import FeatureNorm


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

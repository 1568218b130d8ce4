"""The networks: DGform's unified dynamic heterogeneous graph model and the PPO baselines' agents.

Every agent maps an ``Obs`` to a Gaussian over the 6-D handle displacement (mean from the network,
a state-independent log standard deviation, as CleanRL's continuous PPO) and a value. DGform adds a
transition function Tr that predicts the next object node features (paper Eq. 1b).

DGform (paper Eqs. 1a-1c): a two-layer heterogeneous GCN over the object nodes (each concatenated
with its goal node, the goal condition X_SG_g) and the two manipulator nodes gives hidden features;
a two-layer MLP on each manipulator node's hidden feature gives that handle's next displacement
(policy), and a two-layer MLP on the mean of all nodes' hidden features gives the value. A second
heterogeneous GCN, whose manipulator nodes hold the commanded next poses and displacements, gives
the object nodes' hidden features, and a two-layer MLP turns each into the change of that node's
features (transition). Tr conditions on the commanded motion because the dough's next shape is
the effect of that motion.
"""

from __future__ import annotations

import abc
import math

import torch
from torch import nn
from torch.distributions import Normal

from dgform.graph.batch import Obs
from dgform.learn.config import FeatureNorm
from dgform.learn.gcn import GCN, HeteroGCN
from dgform.learn.features import denorm_obj, norm_manip, norm_obj, norm_points
from dgform.learn.registry import PolicyConfig
from dgform.task.actions import ACTION_DIM, ActionConfig, handles_from_action

OBJ_F, MANIP_F = 4, 7


def mlp(d_in: int, hidden: int, d_out: int, layers: int = 2, out_gain: float = 1.0) -> nn.Sequential:
    """``layers`` linear layers with tanh between; orthogonal init (CleanRL), small last-layer gain."""
    dims = [d_in] + [hidden] * (layers - 1) + [d_out]
    mods: list[nn.Module] = []
    for i in range(layers):
        lin = nn.Linear(dims[i], dims[i + 1])
        nn.init.orthogonal_(lin.weight, out_gain if i == layers - 1 else math.sqrt(2))
        nn.init.zeros_(lin.bias)
        mods += [lin] if i == layers - 1 else [lin, nn.Tanh()]
    return nn.Sequential(*mods)


class Agent(nn.Module, metaclass=abc.ABCMeta):
    """Base: subclasses implement ``mean_value(obs) -> (mean [B,6], value [B])``."""

    has_dynamics = False

    def __init__(self, cfg, norm: FeatureNorm, action: ActionConfig):
        super().__init__()
        self.cfg, self.norm, self.action_cfg = cfg, norm, action
        self.log_std = nn.Parameter(torch.full((ACTION_DIM,), float(cfg.log_std_init)))

    @abc.abstractmethod
    def mean_value(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean of the Gaussian over the normalised action [B,6] and the value estimate [B]."""

    def gaussian(self, mean: torch.Tensor) -> Normal:
        return Normal(mean, self.log_std.exp().expand_as(mean))

    def dist(self, obs: Obs) -> Normal:
        return self.gaussian(self.mean_value(obs)[0])

    def value(self, obs: Obs) -> torch.Tensor:
        return self.mean_value(obs)[1]

    def act(self, obs: Obs, action: torch.Tensor | None = None, deterministic: bool = False):
        """(action, log_prob, entropy, value); samples an action unless one is given."""
        mean, value = self.mean_value(obs)
        d = self.gaussian(mean)
        if action is None:
            action = mean if deterministic else d.sample()
        return action, d.log_prob(action).sum(-1), d.entropy().sum(-1), value


class HeteroAgent(Agent):
    """DGform (``with_dynamics``) and PPO-He (policy and value only)."""

    def __init__(self, cfg, norm: FeatureNorm, action: ActionConfig, with_dynamics: bool):
        super().__init__(cfg, norm, action)
        h = cfg.hidden
        self.encoder = HeteroGCN(2 * OBJ_F, MANIP_F, h, cfg.gcn_layers, cfg.manip_pool)
        self.policy_head = mlp(h, h, 3, cfg.mlp_layers, out_gain=0.01)
        self.value_head = mlp(h, h, 1, cfg.mlp_layers)
        self.has_dynamics = with_dynamics
        if with_dynamics:
            self.tr_encoder = HeteroGCN(OBJ_F, MANIP_F + 3, h, cfg.gcn_layers, cfg.manip_pool)
            self.tr_head = mlp(h, h, OBJ_F, cfg.mlp_layers, out_gain=0.1)

    def hidden(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        x_obj = torch.cat([norm_obj(obs.obj, self.norm), norm_obj(obs.goal, self.norm)], dim=-1)
        return self.encoder(x_obj, norm_manip(obs.manip, self.norm))

    def mean_value(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        h_obj, h_manip = self.hidden(obs)
        mean = self.policy_head(h_manip).flatten(-2)  # [B,2,3] -> [B,6]
        if self.has_dynamics and self.cfg.value_head == "paper":
            # the next state pi and Tr predict: pi's handle features, Tr's object features (commanded
            # poses of the mean action; the value needs no exact kinematics and stays differentiable)
            nxt = handles_from_action(obs.manip, mean.detach(), self.action_cfg)
            h_obj = self._tr_hidden(obs.obj, obs.manip, nxt)[0]
        pooled = torch.cat([h_obj, h_manip], dim=-2).mean(dim=-2)
        return mean, self.value_head(pooled).squeeze(-1)

    def _tr_hidden(self, obj: torch.Tensor, manip: torch.Tensor, next_manip: torch.Tensor):
        """Tr's hidden object features [B,9,h] and the normalised object features it starts from."""
        a = self.action_cfg
        disp = (next_manip[..., :3] - manip[..., :3]) / obj.new_tensor([a.step_xy_m, a.step_xy_m, a.step_z_m])
        x_manip = torch.cat([norm_manip(next_manip, self.norm), disp], dim=-1)
        z = norm_obj(obj, self.norm)
        return self.tr_encoder(z, x_manip)[0], z

    def transition(self, obj: torch.Tensor, manip: torch.Tensor, next_manip: torch.Tensor) -> torch.Tensor:
        """Tr: next object node features [B,9,4] (metres) when the handles move manip -> next_manip."""
        h_obj, z = self._tr_hidden(obj, manip, next_manip)
        return denorm_obj(z + self.tr_head(h_obj), self.norm)


class HomoAgent(Agent):
    """PPO-Ho: GCN over the object sub-graph only (each node with its goal node), mean-pooled."""

    def __init__(self, cfg, norm: FeatureNorm, action: ActionConfig):
        super().__init__(cfg, norm, action)
        h = cfg.hidden
        self.encoder = GCN(2 * OBJ_F, h, cfg.gcn_layers)
        self.policy_head = mlp(h, h, ACTION_DIM, cfg.mlp_layers, out_gain=0.01)
        self.value_head = mlp(h, h, 1, cfg.mlp_layers)

    def mean_value(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([norm_obj(obs.obj, self.norm), norm_obj(obs.goal, self.norm)], dim=-1)
        pooled = self.encoder(x).mean(dim=-2)
        return self.policy_head(pooled), self.value_head(pooled).squeeze(-1)


class ParticleAgent(Agent):
    """PPO-f: an MLP on the full state, every particle's position and velocity (fixed particle order),
    plus the pin's handle poses and the goal graph."""

    def __init__(self, cfg, norm: FeatureNorm, action: ActionConfig, n_particles: int):
        super().__init__(cfg, norm, action)
        h = cfg.hidden
        self.trunk = mlp(6 * n_particles + 2 * MANIP_F + 9 * OBJ_F, h, h, 2)
        self.policy_head = nn.Sequential(nn.Tanh(), mlp(h, h, ACTION_DIM, 1, out_gain=0.01))
        self.value_head = nn.Sequential(nn.Tanh(), mlp(h, h, 1, 1))

    def mean_value(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([norm_points(obs.particles, self.norm).flatten(1), norm_manip(obs.manip, self.norm).flatten(1),
                       norm_obj(obs.goal, self.norm).flatten(1)], 1)
        z = self.trunk(x)
        return self.policy_head(z), self.value_head(z).squeeze(-1)


def rgbd_channels(rgbd: torch.Tensor, norm: FeatureNorm) -> torch.Tensor:
    """[B,4,H,W] (rgb 0..255, depth m with NaN holes) -> normalised channels, holes as 0."""
    rgb = rgbd[:, :3] / 255.0
    depth = torch.nan_to_num((rgbd[:, 3:] - norm.depth_offset_m) / norm.depth_m, nan=0.0, posinf=0.0, neginf=0.0)
    return torch.cat([rgb, depth], dim=1)


class RGBDAgent(Agent):
    """DiffSkill-like PPO: a small CNN on the top-down RGB-D image and the goal's RGB-D image."""

    def __init__(self, cfg, norm: FeatureNorm, action: ActionConfig):
        super().__init__(cfg, norm, action)
        c1, c2, c3 = cfg.channels
        self.cnn = nn.Sequential(
            nn.Conv2d(8, c1, 8, stride=4), nn.ReLU(), nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2), nn.ReLU(), nn.AdaptiveAvgPool2d(4), nn.Flatten(),
            nn.Linear(16 * c3, cfg.hidden), nn.Tanh())
        self.policy_head = mlp(cfg.hidden, cfg.hidden, ACTION_DIM, 1, out_gain=0.01)
        self.value_head = mlp(cfg.hidden, cfg.hidden, 1, 1)

    def mean_value(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([rgbd_channels(obs.rgbd, self.norm), rgbd_channels(obs.goal_rgbd, self.norm)], dim=1)
        z = self.cnn(x)
        return self.policy_head(z), self.value_head(z).squeeze(-1)


def make_agent(cfg: PolicyConfig, n_particles: int, norm: FeatureNorm, action: ActionConfig) -> Agent:
    """The network for a policy config (``n_particles`` sizes PPO-f's input)."""
    if cfg.obs == "hetero":
        return HeteroAgent(cfg, norm, action, with_dynamics=cfg.model_based)
    if cfg.obs == "homo":
        return HomoAgent(cfg, norm, action)
    if cfg.obs == "particles":
        return ParticleAgent(cfg, norm, action, n_particles)
    return RGBDAgent(cfg, norm, action)

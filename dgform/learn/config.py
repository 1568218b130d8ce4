"""Typed configuration of DGform training: every paper / PPO number lives here, once.

``TrainConfig`` is what ``dgform train`` and the app build; it holds the policy's own config
(``dgform.learn.policies``), the PPO coefficients of the paper's loss
``L = E[L_clip + c1 L_vf + c2 L_dyn - c3 S[pi]]``, the demonstration guidance (imitation weight or
Lagrange threshold), and the task (sim preset, goal, scenes). Construction validates the fields and
raises ``InputError`` naming the bad one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from dgform.errors import InputError, require


@dataclass(frozen=True)
class FeatureNorm:
    """Fixed affine scaling of raw features (board frame, metres) into O(1) network inputs.

    Fixed rather than running statistics so a checkpoint means the same thing on every machine and
    the model-based rollout can map predictions back to metres exactly.
    """

    xy_m: float = 0.1
    """Board x, y (object nodes, handles, particles) are divided by this."""
    height_m: float = 0.05
    """Heights above the board (object node height, handle z, particle z)."""
    depth_offset_m: float = 1.0
    """Raw camera depth is centred on the top-down camera's height..."""
    depth_m: float = 0.1
    """...and divided by this (the camera height jitter is +-0.1 m)."""


@dataclass(frozen=True)
class ActionConfig:
    """The action is a displacement of the two handles (left, right: dx, dy, dz each), in units of
    the pin's per-step limits, so a unit-variance Gaussian explores about one step's reach.

    The next handle poses (the paper's next manipulator node features) are the current ones plus
    ``action * scale``; their orientation is the yaw of the left -> right span.
    """

    xy_m: float = 0.02
    """PinConfig.max_roll * radius_m: the farthest the pin rolls in one step."""
    z_m: float = 0.001
    """PinConfig.max_dz_m."""
    clip: float = 3.0
    """Demonstrated displacements are clipped to +-clip (demos may be recorded at a lower rate)."""

    def __post_init__(self) -> None:
        require(self.xy_m > 0 and self.z_m > 0, "ActionConfig", "xy_m/z_m", "must be > 0")
        require(self.clip > 0, "ActionConfig", "clip", "must be > 0")


@dataclass(frozen=True)
class PPOConfig:
    """PPO (CleanRL's continuous-action defaults) and the paper's loss coefficients c1, c2, c3."""

    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 4
    minibatches: int = 4
    vf_coef: float = 0.5
    """c1."""
    dyn_coef: float = 1.0
    """c2 (only models with a transition head use it)."""
    ent_coef: float = 1e-3
    """c3."""
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    reward_scale: float = 100.0
    """Rewards r_t = L_0 - L_t are multiplied by this for learning and reporting: the simulator's
    losses are O(0.05) in sim units, so improvements are O(1e-3) unscaled."""

    def __post_init__(self) -> None:
        o = "PPOConfig"
        require(self.learning_rate > 0, o, "learning_rate", "must be > 0")
        require(0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1, o, "gamma/gae_lambda", "must lie in (0, 1]")
        require(self.clip > 0, o, "clip", "must be > 0")
        require(self.epochs >= 1 and self.minibatches >= 1, o, "epochs/minibatches", "must be >= 1")
        for name in ("vf_coef", "dyn_coef", "ent_coef", "max_grad_norm", "reward_scale"):
            require(getattr(self, name) >= 0, o, name, "must be >= 0")


@dataclass(frozen=True)
class ImitationConfig:
    """Demonstration guidance (paper Section III-D).

    The policy config says which form a run uses (``PolicyConfig.imitation``).
    ``fixed``: DGform-i adds ``weight * L_imi``. ``lagrange``: DGform-il solves
    ``min_theta max_{alpha >= 0} alpha (L_imi - tau) + ...`` by dual ascent on alpha once per
    iteration: alpha grows while L_imi > tau and decays to 0 once the policy imitates well enough.
    L_imi is the mean negative log-likelihood of the demonstrated actions (a mean, not the paper's
    sum, so tau does not depend on the batch size).
    """

    weight: float = 1.0
    """DGform-i's fixed weight."""
    tau: float = 6.0
    """Imitation threshold (nats per demonstrated 6-D action, about 1 per coordinate): demonstrated
    strokes go both ways from similar states, so the likelihood cannot be made arbitrarily high and
    a tau below that floor would let alpha grow without bound."""
    alpha_init: float = 1.0
    alpha_lr: float = 0.05
    batch_size: int = 64

    def __post_init__(self) -> None:
        o = "ImitationConfig"
        require(self.weight >= 0 and self.alpha_init >= 0 and self.alpha_lr >= 0, o, "weight/alpha",
               "must be >= 0")
        require(math.isfinite(self.tau), o, "tau", "must be finite")
        require(self.batch_size >= 1, o, "batch_size", "must be >= 1")


@dataclass(frozen=True)
class TrainConfig:
    """One training run. ``policy`` is the algorithm's own config (see ``policies.POLICIES``)."""

    algo: str = "dgform-il"
    preset: Literal["quick", "paper"] = "quick"
    iterations: int = 20
    envs: int = 4
    seed: int = 0
    horizon: int | None = None
    """Steps per short horizon H (paper: 50); None = the sim preset's horizon (quick: 25)."""
    episode_horizons: int = 2
    """Short horizons per scene before a fresh scene is drawn (the pin is reset after each)."""
    goal_radius_m: float = 0.2
    """Radius of the disc goal centred on the board (the dough's volume)."""
    random_scenes: bool = True
    """Random initial shapes from the train seed set (test seeds are disjoint)."""
    camera_jitter: bool = True
    """Random top-down camera pose per scene (the paper's camera-position generalisation)."""
    occlusion: bool = False
    """Graph observations see the pin too (see ``World``); by default the dough alone is abstracted."""
    demos: str | None = None
    """Folder with demonstration MCAPs; needed by the imitation variants."""
    threads: int = 1
    """torch CPU threads (the machines this runs on are shared)."""
    arch: Literal["cpu", "cuda"] = "cpu"
    """Taichi arch of the simulator; the networks are small and stay on the CPU."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    norm: FeatureNorm = field(default_factory=FeatureNorm)
    policy: Any = None
    """The policy config (a registered dataclass); None = the registered default for ``algo``."""

    def __post_init__(self) -> None:
        from dgform.learn.policies import POLICIES, policy_config

        o = "TrainConfig"
        require(self.algo in POLICIES, o, "algo", f"unknown algorithm {self.algo!r}; expected one of {sorted(POLICIES)}")
        require(self.preset in ("quick", "paper"), o, "preset", f"must be quick or paper, got {self.preset!r}")
        require(isinstance(self.iterations, int) and self.iterations >= 1, o, "iterations", "must be an int >= 1")
        require(isinstance(self.envs, int) and self.envs >= 1, o, "envs", "must be an int >= 1")
        require(self.horizon is None or self.horizon >= 1, o, "horizon", "must be >= 1")
        require(self.episode_horizons >= 1, o, "episode_horizons", "must be >= 1")
        require(0.05 <= self.goal_radius_m <= 0.28, o, "goal_radius_m", "must lie in [0.05, 0.28] m")
        require(self.threads >= 1, o, "threads", "must be >= 1")
        if self.policy is None:
            object.__setattr__(self, "policy", policy_config(self.algo))
        require(self.policy.name == self.algo, o, "policy", f"config is for {self.policy.name!r}, not {self.algo!r}")

    def sim_horizon(self, sim_horizon: int) -> int:
        return self.horizon if self.horizon is not None else sim_horizon

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["policy"] = {"name": self.policy.name, **dataclasses.asdict(self.policy)}
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "<train config>") -> "TrainConfig":
        """Inverse of ``to_dict`` (a run's config.json or a checkpoint's stored config)."""
        from dgform.learn.policies import policy_config

        try:
            d = dict(d)
            pol = dict(d.pop("policy"))
            policy = policy_config(pol.pop("name"), **pol)
            subs = {"ppo": PPOConfig, "imitation": ImitationConfig, "action": ActionConfig, "norm": FeatureNorm}
            kw = {k: (subs[k](**v) if k in subs else v) for k, v in d.items()}
            return cls(policy=policy, **kw)
        except (KeyError, TypeError) as e:
            raise InputError(source, "config", f"not a DGform training config ({type(e).__name__}: {e})") from None

"""One dataclass config per policy, registered by name (LeRobot style); ``networks.make_agent`` builds
the network. Plain dataclasses without torch, so ``config`` can import them at module level.

The paper's Table 2 compares state representations (PPO-f: full particles, DiffSkill: RGB-D image,
PPO-Ho: homogeneous object graph, PPO-He: heterogeneous graph), all trained by PPO with step-by-step
interaction, against DGform and its variants, which roll out a short horizon through their own learned
object dynamics (``model_based``) with optional demonstration guidance (``imitation``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, get_args

from dgform.core.errors import InputError, require

ObsKind = Literal["hetero", "homo", "particles", "rgbd"]
ValueHead = Literal["paper", "pooled"]
"""What the value head reads (``GraphPolicyConfig.value_head``)."""
ManipPool = Literal["mean", "max"]
"""How a manipulator node gathers its object neighbours (``HeteroPolicyConfig.manip_pool``)."""
POLICIES: dict[str, type["PolicyConfig"]] = {}


def register(cls: type["PolicyConfig"]) -> type["PolicyConfig"]:
    POLICIES[cls.name] = cls
    return cls


@dataclass(frozen=True)
class PolicyConfig:
    name: ClassVar[str]
    obs: ClassVar[ObsKind]
    model_based: ClassVar[bool] = False
    """Act on a short horizon from the model's own predictions (DGform) instead of per-step observations."""
    imitation: ClassVar[Literal["off", "fixed", "lagrange"]] = "off"
    hidden: int = 64
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian over the (normalised) handle displacement."""


@dataclass(frozen=True)
class GraphPolicyConfig(PolicyConfig):
    gcn_layers: int = 2
    """The paper's two-layer heterogeneous GCN."""
    mlp_layers: int = 2
    """The paper's two-layer MLP heads."""
    value_head: ValueHead = "paper"
    """DGform's value (paper Eq. 1c): the mean of the hidden features of the next state that pi and
    Tr predict. ``pooled``: the mean of the current state's hidden features (the ablation; models
    without a transition head always use it)."""

    def __post_init__(self) -> None:
        require(self.value_head in get_args(ValueHead), self.name, "value_head",
                f"must be one of {get_args(ValueHead)}, got {self.value_head!r}")


@dataclass(frozen=True)
class HeteroPolicyConfig(GraphPolicyConfig):
    """The heterogeneous graph's networks (DGform's and PPO-He's)."""

    manip_pool: ManipPool = "mean"
    """How a manipulator node gathers the object nodes: the paper's GCN mean, or the elementwise max,
    with which a handle can single out one node (behaviour cloning of the expert on held-out scenes:
    0.300-0.310 vs 0.284-0.294 binary IoU, but DGform-il trained with it 0.287 vs 0.312; docs/results/imitation.md, "Why
    DGform-il stays below its demonstrator")."""

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.manip_pool in get_args(ManipPool), self.name, "manip_pool",
                f"must be one of {get_args(ManipPool)}, got {self.manip_pool!r}")


@register
@dataclass(frozen=True)
class DGformConfig(HeteroPolicyConfig):
    name: ClassVar[str] = "dgform"
    obs: ClassVar[ObsKind] = "hetero"
    model_based: ClassVar[bool] = True


@register
@dataclass(frozen=True)
class DGformIConfig(DGformConfig):
    name: ClassVar[str] = "dgform-i"
    imitation: ClassVar[str] = "fixed"


@register
@dataclass(frozen=True)
class DGformILConfig(DGformConfig):
    name: ClassVar[str] = "dgform-il"
    imitation: ClassVar[str] = "lagrange"


@register
@dataclass(frozen=True)
class PPOHeConfig(HeteroPolicyConfig):
    name: ClassVar[str] = "ppo-he"
    obs: ClassVar[ObsKind] = "hetero"


@register
@dataclass(frozen=True)
class PPOHoConfig(GraphPolicyConfig):
    name: ClassVar[str] = "ppo-ho"
    obs: ClassVar[ObsKind] = "homo"


@register
@dataclass(frozen=True)
class PPOFConfig(PolicyConfig):
    name: ClassVar[str] = "ppo-f"
    obs: ClassVar[ObsKind] = "particles"


@register
@dataclass(frozen=True)
class DiffSkillConfig(PolicyConfig):
    """PPO on the top-down RGB-D image with the goal's RGB-D image stacked as extra channels."""

    name: ClassVar[str] = "diffskill"
    obs: ClassVar[ObsKind] = "rgbd"
    channels: tuple[int, ...] = (16, 32, 32)


def policy_config(name: str, **fields) -> PolicyConfig:
    if name not in POLICIES:
        raise InputError("policy", "algo", f"unknown algorithm {name!r}; expected one of {sorted(POLICIES)}")
    try:
        return POLICIES[name](**fields)
    except TypeError as e:
        raise InputError("policy", name, f"bad policy fields ({e})") from None

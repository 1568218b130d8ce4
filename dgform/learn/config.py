"""Typed configuration of DGform training: every paper / PPO number lives here, once.

``TrainConfig`` is what ``dgform train`` and the app build; it holds the policy's own config
(``dgform.learn.registry``), the PPO coefficients of the paper's loss
``L = E[L_clip + c1 L_vf + c2 L_dyn - c3 S[pi]]``, the demonstration guidance (imitation weight or
Lagrange threshold), and the task (sim preset, goal, scenes). Construction validates the fields and
raises ``InputError`` naming the bad one.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import tyro

from dgform.core.checks import FLAT, check_types, tuples
from dgform.core.errors import InputError, require
from dgform.learn.registry import POLICIES, policy_config
from dgform.task.config import TASK_FIELDS, TaskConfig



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
    velocity_mps: float = 5.0
    """Particle velocities (PPO-f's full state); the pin moves up to 10 m/s in sim time."""


@dataclass(frozen=True)
class PPOConfig:
    """PPO (CleanRL's continuous-action defaults) and the paper's loss coefficients c1, c2, c3."""

    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 5
    minibatches: int = 4
    vf_coef: float = 0.5
    """c1."""
    dyn_coef: float = 1.0
    """c2 (only models with a transition head use it)."""
    ent_coef: float = 0.0
    """c3."""
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    episodes_per_update: int = 3
    """Episodes (of ``TaskConfig.horizons`` short horizons in every env) collected per PPO update:
    16 envs x 25 steps x 2 horizons x 3 = 2,400 transitions per update on ``quick``."""

    def __post_init__(self) -> None:
        o = "PPOConfig"
        require(self.learning_rate > 0, o, "learning_rate", "must be > 0")
        require(0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1, o, "gamma/gae_lambda", "must lie in (0, 1]")
        require(self.clip > 0, o, "clip", "must be > 0")
        require(self.epochs >= 1 and self.minibatches >= 1, o, "epochs/minibatches", "must be >= 1")
        require(self.episodes_per_update >= 1, o, "episodes_per_update", "must be >= 1")
        for name in ("vf_coef", "dyn_coef", "ent_coef", "max_grad_norm"):
            require(getattr(self, name) >= 0, o, name, "must be >= 0")


@dataclass(frozen=True)
class ImitationConfig:
    """Demonstration guidance (paper Section III-D).

    The policy config says which form a run uses (``PolicyConfig.imitation``).
    ``fixed``: DGform-i adds ``weight * L_imi``. ``lagrange``: DGform-il solves
    ``min_theta max_{alpha >= 0} alpha (L_imi - tau) + ...`` by dual ascent on alpha once per
    iteration: alpha grows while L_imi > tau and decays to 0 once the policy imitates well enough
    (by the dual step and, faster, by ``alpha_decay`` per update).
    L_imi is the mean negative log-likelihood of the demonstrated actions (a mean, not the paper's
    sum, so tau does not depend on the batch size).
    """

    weight: float = 1.0
    """DGform-i's fixed weight."""
    tau: float | None = None
    """Imitation threshold (nats per demonstrated 6-D action). None: set from the data when training
    starts (``DemoSampler.threshold``): the NLL the demonstrations have once the policy's error on them
    is ``tau_fraction`` of the untrained policy's. alpha rises while the policy imitates worse than
    that and decays to 0 once it imitates better."""
    tau_fraction: float = 0.5
    alpha_init: float = 1.0
    alpha_lr: float = 0.05
    alpha_decay: float = 0.8
    """Factor on alpha per update while L_imi <= tau, after the dual step (1: plain dual ascent, whose
    step of alpha_lr (tau - L_imi) left alpha near its peak long after the constraint held: with the
    expert's demonstrations DGform-il then fell behind PPO-He; docs/results/expert96.md, "Twice the budget")."""
    alpha_min: float = 0.0
    """alpha never falls below this (0: the paper's rule, alpha decays to 0 once L_imi <= tau). With 0,
    both teachers' students stalled once alpha had decayed (docs/results/teacher_student.md, 72,000 env steps)."""
    batch_size: int = 64

    def __post_init__(self) -> None:
        o = "ImitationConfig"
        require(self.weight >= 0 and self.alpha_init >= 0 and self.alpha_lr >= 0, o, "weight/alpha",
               "must be >= 0")
        require(0 < self.alpha_decay <= 1, o, "alpha_decay", "must lie in (0, 1]")
        require(math.isfinite(self.alpha_min) and self.alpha_min >= 0, o, "alpha_min", "must be finite and >= 0")
        require(self.tau is None or math.isfinite(self.tau), o, "tau", "must be finite")
        require(0 < self.tau_fraction < 1, o, "tau_fraction", "must lie in (0, 1)")
        require(self.batch_size >= 1, o, "batch_size", "must be >= 1")


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger with the privileged planner as teacher (``dgform.learn.dagger``): states the policy
    visits, labelled with the sampling planner's action, join the imitation term's demonstrations."""

    labels_per_update: int = 0
    """Visited states labelled per PPO update (0: no DAgger). Each costs the planner
    ``planner_candidates x planner_rounds x (5 + planner_release_steps)`` simulator steps."""
    planner_candidates: int = 8
    planner_rounds: int = 1
    planner_release_steps: int = 5
    """The teacher scores its candidates after lifting the pin this many steps (``CEMConfig.release_steps``).
    A run's config written before the field existed reads 0, the teacher it was trained with
    (``TrainConfig.from_stored``)."""
    planner_outside_weight: float = 1.0
    """The teacher's penalty on dough outside the goal's outline (``CEMConfig.outside_weight``); a
    run's config written before the field existed reads 0."""

    def __post_init__(self) -> None:
        o = "DaggerConfig"
        require(isinstance(self.labels_per_update, int) and self.labels_per_update >= 0, o, "labels_per_update",
                "must be an int >= 0")
        require(isinstance(self.planner_candidates, int) and self.planner_candidates >= 1
                and isinstance(self.planner_rounds, int) and self.planner_rounds >= 1, o,
                "planner_candidates/planner_rounds", "must be ints >= 1")
        require(isinstance(self.planner_release_steps, int) and self.planner_release_steps >= 0, o,
                "planner_release_steps", "must be an int >= 0")
        require(self.planner_outside_weight >= 0, o, "planner_outside_weight", "must be >= 0")


TEACHER_BEFORE = {"planner_release_steps": 0, "planner_outside_weight": 0.0}
"""The DAgger teacher's fields added since runs were first written, at the values of the teacher
before them: the planner scored pressed shapes, and did not penalise dough outside the outline."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run. ``policy`` is the algorithm's own config (see ``registry.POLICIES``)."""

    algo: str = "dgform-il"
    iterations: int = 20
    """PPO updates (each collects ``ppo.episodes_per_update`` episodes in every env)."""
    envs: int = 16
    seed: int = 0
    task: Annotated[TaskConfig, FLAT] = field(default_factory=TaskConfig)
    """The task trained on (preset, horizons, goals, cameras, action): the same settings evaluation,
    the gym env and deployment read."""
    demos: str | None = None
    """Folder with demonstration MCAPs; needed by the imitation variants (``dgform train`` defaults to
    ``demos/expert``, the demonstrations DGform-il learns fastest from)."""
    threads: int = 1
    """torch CPU threads (the machines this runs on are shared)."""
    arch: Literal["cpu", "cuda"] = "cpu"
    """Taichi arch of the simulator (and of the renders and metrics, which run on its fields)."""
    device: str = "cpu"
    """torch device of the learner: the networks, the rollout buffers and the PPO update (cpu, cuda,
    cuda:N). Observations move to it once per step; the simulator's arch is ``arch``."""
    ppo: Annotated[PPOConfig, FLAT] = field(default_factory=PPOConfig)
    imitation: Annotated[ImitationConfig, FLAT] = field(default_factory=ImitationConfig)
    norm: Annotated[FeatureNorm, FLAT] = field(default_factory=FeatureNorm)
    dagger: Annotated[DaggerConfig, FLAT] = field(default_factory=DaggerConfig)
    policy: tyro.conf.Suppress[Any] = None
    """The policy config (a registered dataclass); None = the registered default for ``algo``."""

    def __post_init__(self) -> None:
        o = "TrainConfig"
        require(self.algo in POLICIES, o, "algo", f"unknown algorithm {self.algo!r}; expected one of {sorted(POLICIES)}")
        for part in (self, self.ppo, self.imitation, self.norm, self.dagger):
            check_types(part)
        require(self.iterations >= 1, o, "iterations", "must be an int >= 1")
        require(self.envs >= 1, o, "envs", "must be an int >= 1")
        require(0 <= self.seed < 2**32, o, "seed", "must be an int in [0, 2**32)")
        require(self.threads >= 1, o, "threads", "must be an int >= 1")
        require(self.device == "cpu" or self.device == "cuda" or
                (self.device.startswith("cuda:") and self.device[5:].isdigit()), o, "device",
                f"must be cpu, cuda or cuda:N, got {self.device!r}")
        if self.policy is None or (self.policy.name != self.algo and self.policy == type(self.policy)()):
            # None, or another algorithm's untouched defaults (what the CLI carries over from the
            # default config when only --algo changes): this algorithm's defaults
            object.__setattr__(self, "policy", policy_config(self.algo))
        require(self.policy.name == self.algo, o, "policy", f"config is for {self.policy.name!r}, not {self.algo!r}")
        require(self.dagger.labels_per_update == 0 or self.policy.imitation != "off", o, "labels_per_update",
                f"DAgger's labels feed the imitation term, which {self.algo} does not have (use dgform-il or dgform-i)")
        check_types(self.policy)
        for f in dataclasses.fields(self.policy):  # layer widths, depths and channel counts
            v = getattr(self.policy, f.name)
            sizes = v if isinstance(v, tuple) else (v,)
            if all(isinstance(x, numbers.Integral) and not isinstance(x, bool) for x in sizes):
                require(len(sizes) > 0 and min(sizes) >= 1, self.policy.name, f.name, f"must be >= 1, got {v!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["policy"] = {"name": self.policy.name, **dataclasses.asdict(self.policy)}
        return d

    @classmethod
    def from_stored(cls, d: dict, source: str = "<train config>") -> "TrainConfig":
        """``from_dict`` for a config a run wrote (its config.json, a checkpoint): it holds every field of
        its day, so one it lacks was added since and reads as the behaviour the run had (a hand-written
        ``--config-file`` leaves fields out to take their defaults, and goes through ``from_dict``)."""
        d = dict(d)
        if isinstance(d.get("dagger"), dict):
            d["dagger"] = {**TEACHER_BEFORE, **d["dagger"]}
        return cls.from_dict(d, source)

    @classmethod
    def from_dict(cls, d: dict, source: str = "<train config>") -> "TrainConfig":
        """Inverse of ``to_dict`` (a run's config.json or a checkpoint's stored config)."""
        try:
            d = dict(d)
            pol = d.pop("policy", None)  # a hand-written config may leave the algorithm's defaults
            policy = None if pol is None else policy_config(dict(pol).pop("name"), **tuples({
                k: v for k, v in pol.items() if k != "name"}))
            subs = {"ppo": PPOConfig, "imitation": ImitationConfig, "norm": FeatureNorm, "dagger": DaggerConfig}
            task = d.pop("task", None) or {k: d.pop(k) for k in TASK_FIELDS if k in d}  # flat: written before TaskConfig
            kw = {k: (subs[k](**tuples(v)) if k in subs else v) for k, v in d.items()}
            kw["task"] = TaskConfig.from_dict(task)
            return cls(policy=policy, **kw)
        except (KeyError, TypeError, AttributeError) as e:
            raise InputError(source, "config", f"not a DGform training config ({type(e).__name__}: {e})") from None
        except InputError as e:  # a field's value: named in the file it came from
            raise InputError(source, f"{e.source}.{e.where}", e.problem) from None

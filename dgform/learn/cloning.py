"""Behaviour cloning of the graph-reading expert by the policy network: the ceiling imitation itself has
(``dgform bench imitation``).

DGform-il stays below its demonstrator (docs/journal.md; docs/results/imitation.md). This measures the ceiling that
imitation itself has, apart from the demonstrations' camera, goal labels and number, and from RL:

* the graph-reading expert (``dgform.task.expert``) rolls ``--scenes`` train scenes toward train goals
  in the task's own observation (top-down camera, jittered; the goal it pursues), and every step gives
  a pair (observation, the expert's action);
* the heterogeneous GCN policy (DGform's policy and its head, without the dynamics: PPO-He's network)
  is fitted to the pairs by behaviour cloning (squared error of the Gaussian mean, the NLL at a fixed
  std), and evaluated closed loop (observing every step) after each of ``--steps`` gradient steps;
* ``--dagger-rounds`` then run the cloned policy on new train scenes, label the states it visits with
  the expert's actions, and refit on everything (DAgger): what is left once the imitator is trained on
  the states its own mistakes lead to;
* the expert itself runs the same held-out split in the same run.

``unexplained_var`` is a fit's squared error on its training pairs over the actions' total variance
(0: the expert's actions reproduced, 1: no better than their mean).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dgform.core.errors import InputError
from dgform.learn.registry import ManipPool


@dataclass
class CloningStudy:
    """What to clone, how, and where to evaluate it."""

    preset: Literal["quick", "paper"] = "quick"
    scenes: int = 128
    """Train scenes (and goals) the expert demonstrates on; DAgger rounds take as many new ones each."""
    steps: tuple[int, ...] = (250, 1000, 3000)
    """Gradient steps after which the cloned policy is evaluated (increasing)."""
    dagger_rounds: int = 0
    dagger_steps: int = 3000
    """Gradient steps of each DAgger round's refit."""
    hidden: int = 64
    gcn_layers: int = 2
    manip_pool: ManipPool = "mean"
    """How the manipulator nodes gather the object nodes (``HeteroPolicyConfig.manip_pool``)."""
    batch: int = 128
    learning_rate: float = 1e-3
    split: Literal["initial", "camera", "goal", "all"] = "all"
    eval_scenes: int = 8
    seed: int = 0

    def check(self) -> None:
        where = "dgform bench imitation"
        if self.scenes < 1 or self.eval_scenes < 1:
            raise InputError(where, "--scenes/--eval-scenes", "must be >= 1")
        if not self.steps or min(self.steps) < 1 or list(self.steps) != sorted(set(self.steps)):
            raise InputError(where, "--steps", f"must be increasing and >= 1, got {list(self.steps)}")
        if self.dagger_rounds < 0 or self.dagger_steps < 1:
            raise InputError(where, "--dagger-rounds/--dagger-steps", "must be >= 0 / >= 1")
        if self.hidden < 1 or self.gcn_layers < 1 or self.batch < 1 or self.learning_rate <= 0:
            raise InputError(where, "--hidden/--gcn-layers/--batch/--learning-rate", "must be > 0")



def _train_config(b: CloningStudy):
    from dgform.learn.config import TrainConfig
    from dgform.task.config import TaskConfig
    from dgform.learn.registry import policy_config

    return TrainConfig(algo="ppo-he", seed=b.seed, policy=policy_config("ppo-he", hidden=b.hidden, gcn_layers=b.gcn_layers,
                                            manip_pool=b.manip_pool), task=TaskConfig(preset=b.preset))


class ExpertLabels:
    """A policy for ``run_episode`` that keeps (observation, the expert's action) at every step: the
    expert acts, or ``agent`` does (its mean) and the expert only labels. A held graph (the camera
    lost the dough) is not what the expert saw, so its step is not kept."""

    name = "expert-labels"

    def __init__(self, pin, action, agent=None):
        self.pin, self.action, self.agent = pin, action, agent
        self.states, self.actions = [], []

    def act(self, world, step: int):
        import torch

        from dgform.learn.rollout import next_handles
        from dgform.task.actions import action_from_handles
        from dgform.task.expert import expert_targets

        obs, ok = world.observe()
        target = expert_targets(obs, self.pin)
        label = action_from_handles(obs.manip, torch.as_tensor(target, dtype=obs.manip.dtype), self.action)
        if self.agent is not None:
            with torch.no_grad():
                target = next_handles(obs.manip, self.agent.mean_value(obs)[0], self.agent, self.pin)[..., :3].numpy()
        keep = torch.as_tensor(ok)
        self.states.append(obs[keep]), self.actions.append(label[keep])
        return target


def expert_pairs(cfg, scenes: int, start: int, agent=None):
    """(observations, the expert's actions [n,6]) over one episode of ``scenes`` train scenes from seed
    ``start``; ``agent`` None: the expert acts, else the agent does (its mean) and the expert labels."""
    import numpy as np
    import torch

    from dgform.graph.batch import Obs
    from dgform.learn.checkpoint import sim_config
    from dgform.sim.env import DoughEnv
    from dgform.sim.initial_dough import scene_seeds
    from dgform.task.episode import run_episode
    from dgform.task.world import World, cameras_for

    sim = sim_config(cfg)
    policy = ExpertLabels(sim.pin, cfg.task.action, agent)
    for k in range(start, start + scenes, 16):
        n = min(16, start + scenes - k)
        world = World(DoughEnv(sim, n, seed=k), cfg.task.goals.sample_split("train", n, start=k), "hetero")
        world.reset(scene_seeds("train", n, start=k), cameras_for(n, True, np.random.default_rng([k, 0x1A17])))
        run_episode(world, policy, cfg.task.horizons, cfg.task.sim_horizon(sim.horizon))
    return Obs.stack(policy.states), torch.cat(policy.actions)


def _squared_error(agent, obs, actions):
    """Mean squared distance of the policy's mean actions from ``actions``."""
    return ((agent.mean_value(obs)[0] - actions) ** 2).sum(-1).mean()


def _means(result: dict) -> dict[str, float]:
    return {k: result[k]["mean"] for k in ("binary_iou", "reward")}


def _fit(agent, opt, obs, actions, steps: int, batch: int, seed: int) -> float:
    """``steps`` gradient steps of behaviour cloning; the unexplained variance after them."""
    import torch

    from dgform.learn.imitation import DemoSampler

    sampler = DemoSampler(obs, actions, batch, seed)
    agent.train()
    for _ in range(steps):
        o, a = sampler.sample()
        loss = _squared_error(agent, o, a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    agent.eval()
    with torch.no_grad():
        return float(_squared_error(agent, obs, actions) / actions.var(0).sum())


def _closed_loop(agent, cfg, b: CloningStudy) -> dict[str, float]:
    from pathlib import Path

    from dgform.learn.checkpoint import Policy
    from dgform.learn.evaluate import evaluate_split

    return _means(evaluate_split(Policy(agent, cfg, {}, Path("behaviour-cloned")), b.split, b.eval_scenes,
                                 seed=b.seed))


def imitation_ceiling(b: CloningStudy) -> dict:
    """The bench's numbers (see the module docstring)."""
    import torch

    from dgform.graph.batch import Obs
    from dgform.learn.checkpoint import build_agent
    from dgform.learn.evaluate import evaluate_split

    b.check()
    cfg = _train_config(b)
    torch.manual_seed(b.seed)
    agent = build_agent(cfg)
    opt = torch.optim.Adam(agent.parameters(), lr=b.learning_rate)
    obs, actions = expert_pairs(cfg, b.scenes, b.seed * 100_000)
    fits, done = [], 0
    for steps in b.steps:
        var = _fit(agent, opt, obs, actions, steps - done, b.batch, b.seed + steps)
        done = steps
        fits.append({"steps": steps, "pairs": len(actions), "unexplained_var": var, **_closed_loop(agent, cfg, b)})
    dagger = []
    for r in range(1, b.dagger_rounds + 1):
        o, a = expert_pairs(cfg, b.scenes, b.seed * 100_000 + r * b.scenes, agent)
        obs, actions = Obs.stack([obs, o]), torch.cat([actions, a])
        var = _fit(agent, opt, obs, actions, b.dagger_steps, b.batch, b.seed + 7919 * r)
        dagger.append({"round": r, "pairs": len(actions), "unexplained_var": var, **_closed_loop(agent, cfg, b)})
    expert = _means(evaluate_split("expert", b.split, b.eval_scenes, seed=b.seed, cfg=cfg))
    best = max(f["binary_iou"] for f in fits + dagger)
    return {"fits": fits, "dagger": dagger, "expert": expert, "best_binary_iou": best,
            "best_over_expert": best / expert["binary_iou"]}


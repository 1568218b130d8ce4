"""Demonstration guidance: batches of demonstrated (state graph, next handle pose) pairs and their
log-likelihood under the current policy (paper Eq. 3: L_imi = -sum pi(zeta_t | SXG_zeta_t)).

Each demonstration's goal is its own final shape (see ``DemoSampler``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.distributions import Normal

from dgform.demos.dataset import Demo, transitions, usable_demos
from dgform.core.errors import InputError
from dgform.graph.batch import Obs
from dgform.learn.networks import Agent
from dgform.task.actions import ActionConfig, action_from_handles


def load_demos(root: str | Path) -> list[Demo]:
    """The usable demonstrations under ``root`` (``dgform.demos.dataset.usable_demos``) with at least one transition."""
    demos = [d for d in usable_demos(root) if len(transitions(d))]
    if not demos:
        raise InputError(root, "", "no usable demonstrations (*.mcap, not rejected, with valid graph pairs)")
    return demos


class DemoSampler:
    """Random minibatches over every demonstrated transition (state graph, handle poses -> next poses).

    Each demonstration is conditioned on its own final shape (the last good graph inside its trim):
    the demonstrator rolled toward it, so it is the goal those actions pursue (hindsight relabelling,
    which keeps imitation consistent with a goal-conditioned policy).
    """

    def __init__(self, obs: Obs, actions: torch.Tensor, batch_size: int, seed: int):
        self.obs, self.actions, self.batch_size = obs, actions, batch_size
        self.n_pairs = len(actions)
        self.rng = np.random.default_rng([seed, 0xDE30])

    @classmethod
    def from_demos(cls, demos: list[Demo], batch_size: int, seed: int, action: ActionConfig,
                   device: torch.device | str = "cpu") -> "DemoSampler":
        states, nexts = [], []
        for d in demos:
            idx = transitions(d)
            final = d.graph.obj[np.flatnonzero(d.graph.ok[:idx[-1] + 2])[-1]]  # the last good frame reached
            states.append(d.graph[idx].batch(goal=final, device=device))
            nexts.append(d.graph.manip[idx + 1])
        obs = Obs.stack(states)
        nxt = torch.as_tensor(np.concatenate(nexts), dtype=torch.float32, device=device)
        return cls(obs, action_from_handles(obs.manip, nxt, action), batch_size, seed)

    def add(self, obs: Obs, actions: torch.Tensor) -> None:
        """More (state, action) pairs: the planner's labels of states the policy visited (DAgger)."""
        self.obs, self.actions = Obs.stack([self.obs, obs]), torch.cat([self.actions, actions])
        self.n_pairs = len(self.actions)

    def sample(self) -> tuple[Obs, torch.Tensor]:
        """(demonstrated states with their goal, demonstrated actions [b,6])."""
        i = torch.as_tensor(self.rng.integers(0, self.n_pairs, min(self.batch_size, self.n_pairs)),
                            device=self.actions.device)
        return self.obs[i], self.actions[i]

    def threshold(self, agent: Agent, fraction: float) -> float:
        """The data's Lagrange threshold tau for ``agent`` (untrained): the NLL of the demonstrated
        actions once the policy's squared (std-scaled) error on them is ``fraction`` of what it is now.

        With a Gaussian policy NLL = const(std) + sum (a - mu)^2 / (2 std^2); tau keeps the const of the
        initial std and scales the error part, so it lies between the untrained policy (error as now)
        and a perfect imitator (no error), wherever the demonstrations' actions happen to lie."""
        with torch.no_grad():
            now = -float(demo_log_prob(agent, self.obs, self.actions).mean())
            std = agent.log_std.exp()
            perfect = -float(Normal(torch.zeros_like(std), std).log_prob(torch.zeros_like(std)).sum())
        return perfect + fraction * (now - perfect)


def demo_log_prob(agent: Agent, obs: Obs, actions: torch.Tensor) -> torch.Tensor:
    """log pi(demonstrated action | demonstrated state) [B]."""
    return agent.dist(obs).log_prob(actions).sum(-1)

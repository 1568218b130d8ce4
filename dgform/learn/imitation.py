"""Demonstration guidance: batches of demonstrated (state graph, next handle pose) pairs and their
log-likelihood under the current policy (paper Eq. 3: L_imi = -sum pi(zeta_t | SXG_zeta_t)).

Demonstrations carry no goal graph: the demonstrator rolled toward a large disc (paper Section IV-B),
so the run's own goal graph is the condition.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dgform.dataset import Demo, demo_batches, list_demos, load_demo, transitions
from dgform.errors import InputError
from dgform.learn.actions import action_from_handles
from dgform.learn.agents import Agent
from dgform.learn.config import ActionConfig
from dgform.learn.obs import Obs


def load_demos(root: str | Path) -> list[Demo]:
    """The usable (not rejected, with at least one transition) demonstrations under ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "", "demonstration folder not found")
    demos = [load_demo(d.path) for d in list_demos(root) if d.status != "rejected"]
    demos = [d for d in demos if len(transitions(d))]
    if not demos:
        raise InputError(root, "", "no usable demonstrations (*.mcap, not rejected, with valid graph pairs)")
    return demos


class DemoSampler:
    """Endless shuffled minibatches over all demonstrated transitions (reshuffled every epoch)."""

    def __init__(self, demos: list[Demo], batch_size: int, seed: int, action: ActionConfig):
        self.demos, self.batch_size, self.action = demos, batch_size, action
        self.rng = np.random.default_rng([seed, 0xDE30])
        self.n_pairs = sum(len(transitions(d)) for d in demos)
        self._it = iter(())

    def sample(self, goal: torch.Tensor) -> tuple[Obs, torch.Tensor]:
        """(demonstrated states with ``goal`` [9,4] as condition, demonstrated actions [B,6])."""
        batch = next(self._it, None)
        if batch is None:
            self._it = demo_batches(self.demos, self.batch_size, self.rng)
            batch = next(self._it)
        state, next_handles = batch
        obs = Obs(obj=state.obj, manip=state.manip, goal=goal.expand(len(state.obj), -1, -1))
        return obs, action_from_handles(state.manip, next_handles, self.action)


def demo_log_prob(agent: Agent, obs: Obs, actions: torch.Tensor) -> torch.Tensor:
    """log pi(demonstrated action | demonstrated state) [B]."""
    return agent.dist(obs).log_prob(actions).sum(-1)

"""Demonstration guidance: batches of demonstrated (state graph, next handle pose) pairs and their
log-likelihood under the current policy (paper Eq. 3: L_imi = -sum pi(zeta_t | SXG_zeta_t)).

Each demonstration's goal is its own final shape (see ``DemoSampler``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.distributions import Normal

from dgform.dataset import Demo, list_demos, load_demo, transitions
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
    """Random minibatches over every demonstrated transition (state graph, handle poses -> next poses).

    Each demonstration is conditioned on its own final shape (the last good graph inside its trim):
    the demonstrator rolled toward it, so it is the goal those actions pursue (hindsight relabelling,
    which keeps imitation consistent with a goal-conditioned policy).
    """

    def __init__(self, demos: list[Demo], batch_size: int, seed: int, action: ActionConfig):
        self.batch_size = batch_size
        self.rng = np.random.default_rng([seed, 0xDE30])
        objs, manips, nexts, goals = [], [], [], []
        for d in demos:
            idx = transitions(d)
            obj, manip, ok = (np.asarray(a) for a in (d.graph.obj, d.graph.manip, d.graph.ok))
            last = idx[-1] + 1  # the last frame a usable transition reaches
            final = obj[np.flatnonzero(ok[:last + 1])[-1]]
            objs.append(obj[idx]), manips.append(manip[idx]), nexts.append(manip[idx + 1])
            goals.append(np.repeat(final[None], len(idx), axis=0))
        obj, manip, nxt, goal = (torch.as_tensor(np.concatenate(a), dtype=torch.float32)
                                 for a in (objs, manips, nexts, goals))
        self.obs = Obs(obj=obj, manip=manip, goal=goal)
        self.actions = action_from_handles(manip, nxt, action)
        self.n_pairs = len(obj)

    def sample(self) -> tuple[Obs, torch.Tensor]:
        """(demonstrated states with their goal, demonstrated actions [b,6])."""
        i = torch.as_tensor(self.rng.integers(0, self.n_pairs, min(self.batch_size, self.n_pairs)))
        return self.obs[i], self.actions[i]

    def baseline_nll(self, std: float) -> float:
        """Mean NLL (nats per action) of the demonstrated actions under a Gaussian of the policy's
        initial spread ``std`` centred on the average demonstrated action: what a policy achieves that
        moves the average demonstrated way in every state. Demonstrated actions are recorded at the
        camera's frame rate, not one per simulator step, so their own spread says little about the
        policy's; its own initial spread does."""
        a = self.actions.double()
        return float(Normal(a.mean(dim=0), torch.full_like(a[0], std)).log_prob(a).sum(-1).mean().neg())


def demo_log_prob(agent: Agent, obs: Obs, actions: torch.Tensor) -> torch.Tensor:
    """log pi(demonstrated action | demonstrated state) [B]."""
    return agent.dist(obs).log_prob(actions).sum(-1)

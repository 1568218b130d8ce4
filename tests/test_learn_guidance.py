"""Demonstration guidance behaves as the paper describes: alpha rises while the policy imitates worse
than tau and decays to 0 once it imitates better; tau comes from the demonstrations themselves."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dgform.graph.batch import Obs
from dgform.learn import losses
from dgform.learn.networks import make_agent
from dgform.learn.config import FeatureNorm
from dgform.learn.imitation import DemoSampler, demo_log_prob
from dgform.learn.registry import policy_config
from dgform.task.actions import ActionConfig


def _demo_sampler(n: int = 256) -> DemoSampler:
    """Synthetic demonstrations whose action depends on the state: push the handles toward y = 0."""
    g = torch.Generator().manual_seed(0)
    obj = torch.rand(n, 9, 4, generator=g) * 0.2
    manip = torch.zeros(n, 2, 7)
    manip[..., 3] = 1.0
    manip[..., :3] = (torch.rand(n, 1, 3, generator=g) - 0.5) * 0.2
    manip[..., 2] = 0.1
    act = torch.zeros(n, 2, 3)
    act[..., 1] = -manip[..., 1] / 0.1  # ~[-1, 1]: state-dependent
    return DemoSampler(Obs(obj=obj, manip=manip, goal=obj.flip(0)), act.reshape(n, 6), 64, seed=0)


def test_alpha_rises_then_falls_as_imitation_crosses_tau():
    torch.manual_seed(0)
    cfg = policy_config("dgform-il")
    agent = make_agent(cfg, 100, FeatureNorm(), ActionConfig())
    demos = _demo_sampler()
    tau = demos.threshold(agent, 0.5)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-3)
    alpha, alphas, l_imis = 1.0, [], []
    for _ in range(60):  # iterations: a few imitation steps weighted by alpha, then dual ascent
        vals = []
        for _ in range(5):
            l_imi = losses.imitation_loss(demo_log_prob(agent, *demos.sample()))
            opt.zero_grad()
            (alpha * l_imi).backward()
            opt.step()
            vals.append(float(l_imi.detach()))
        l_imis.append(np.mean(vals))
        alpha = losses.dual_ascent(alpha, l_imis[-1], tau, lr=0.2)
        alphas.append(alpha)
    peak = int(np.argmax(alphas))
    assert l_imis[0] > tau and min(l_imis) < tau  # imitation crossed the threshold
    assert alphas[peak] > 1.0 and peak > 0  # alpha rose while L_imi > tau ...
    assert alphas[-1] < 0.5 * alphas[peak]  # ... and decayed once the policy imitated better


def test_tau_from_data_sits_between_the_untrained_and_a_perfect_imitator():
    torch.manual_seed(1)
    agent = make_agent(policy_config("dgform-il"), 100, FeatureNorm(), ActionConfig())
    demos = _demo_sampler()
    std = agent.log_std.exp().detach()
    untrained = -demo_log_prob(agent, demos.obs, demos.actions).mean().item()
    perfect = -torch.distributions.Normal(0.0, std).log_prob(torch.zeros(6)).sum().item()
    assert demos.threshold(agent, 0.5) == pytest.approx(0.5 * (untrained + perfect), rel=1e-6)
    assert perfect < demos.threshold(agent, 0.2) < demos.threshold(agent, 0.8) < untrained

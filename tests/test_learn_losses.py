"""Loss terms as pure functions: known values, and the imitation / Lagrange behaviour DGform-il relies on."""

from __future__ import annotations

import math

import pytest
import torch

from dgform.graph.batch import Obs
from dgform.learn import losses
from dgform.learn.networks import make_agent
from dgform.learn.config import FeatureNorm
from dgform.task.actions import ActionConfig
from dgform.learn.imitation import demo_log_prob
from dgform.learn.registry import policy_config


def test_ppo_clip_at_ratio_one_is_minus_mean_advantage():
    logp = torch.tensor([-1.0, -2.0, -0.5])
    adv = torch.tensor([1.0, -2.0, 0.5])
    assert losses.ppo_clip_loss(logp, logp.clone(), adv, 0.2).item() == pytest.approx(-adv.mean().item())


def test_ppo_clip_caps_the_gain_of_a_large_ratio():
    logp_old = torch.zeros(2)
    logp = torch.tensor([math.log(2.0), math.log(0.5)])  # ratios 2 and 0.5
    adv = torch.tensor([1.0, -1.0])
    # positive advantage: min(2, 1.2) * 1 = 1.2; negative: min(0.5 * -1, 0.8 * -1) = -0.8
    assert losses.ppo_clip_loss(logp, logp_old, adv, 0.2).item() == pytest.approx(-(1.2 - 0.8) / 2)


def test_gae_on_a_hand_computed_example():
    r = torch.ones(3, 1)
    v = torch.full((3, 1), 0.5)
    adv, ret = losses.gae(r, v, torch.tensor([[0.0], [0.0], [1.0]]), torch.tensor([0.5]), 0.9, 0.8)
    # t=2 terminal: 1 - 0.5; t=1: 1 + 0.9*0.5 - 0.5 + 0.72*0.5; t=0: 0.95 + 0.72*1.31
    assert adv[:, 0].tolist() == pytest.approx([1.8932, 1.31, 0.5])
    assert ret[:, 0].tolist() == pytest.approx([2.3932, 1.81, 1.0])


def test_gae_does_not_leak_across_an_episode_end():
    r = torch.ones(3, 1)
    v = torch.full((3, 1), 0.5)
    adv, _ = losses.gae(r, v, torch.tensor([[0.0], [1.0], [0.0]]), torch.tensor([2.0]), 0.9, 0.8)
    assert adv[:, 0].tolist() == pytest.approx([1.31, 0.5, 2.3])


def test_dynamics_loss_ignores_invalid_transitions():
    pred, target = torch.zeros(2, 9, 4), torch.zeros(2, 9, 4)
    target[1] = 100.0
    assert losses.dynamics_loss(pred, target, torch.tensor([True, False])).item() == 0.0
    assert losses.dynamics_loss(pred, target).item() == pytest.approx(5000.0)


def test_dual_ascent_rises_above_tau_and_decays_to_zero_below():
    alpha, trace = 1.0, []
    for l_imi in [5.0] * 5 + [1.0] * 20:
        alpha = losses.dual_ascent(alpha, l_imi, tau=3.0, lr=0.1)
        trace.append(alpha)
    assert trace[4] == pytest.approx(2.0)  # +0.2 per step while L_imi - tau = 2
    assert all(b < a for a, b in zip(trace[4:14], trace[5:15]))
    assert trace[-1] == 0.0  # projected onto alpha >= 0


def test_alpha_decay_lets_alpha_fall_quickly_once_the_policy_imitates_well_enough():
    """Just below tau the plain step barely moves alpha; the decay halves it per update there, and
    above tau the step is the plain one."""
    plain = decayed = 2.0
    for _ in range(5):
        plain = losses.dual_ascent(plain, 2.9, tau=3.0, lr=0.05)
        decayed = losses.dual_ascent(decayed, 2.9, tau=3.0, lr=0.05, decay=0.5)
    assert plain == pytest.approx(2.0 - 5 * 0.005) and decayed < 0.07
    assert losses.dual_ascent(1.0, 5.0, tau=3.0, lr=0.1, decay=0.5) == pytest.approx(1.2)


def test_an_alpha_floor_keeps_imitation_on_once_the_constraint_holds():
    alpha = 2.0
    for _ in range(30):
        alpha = losses.dual_ascent(alpha, 1.0, tau=3.0, lr=0.1, decay=0.8, floor=0.3)
    assert alpha == 0.3
    assert losses.dual_ascent(0.3, 5.0, tau=3.0, lr=0.1, decay=0.8, floor=0.3) == pytest.approx(0.5)  # rises as before


def test_alpha_decay_outside_0_1_is_refused_naming_it():
    from dgform.core.errors import InputError
    from dgform.learn.config import ImitationConfig

    for bad in (0.0, 1.5, -0.2):
        with pytest.raises(InputError, match="alpha_decay"):
            ImitationConfig(alpha_decay=bad)
    for bad in (-0.1, float("nan")):
        with pytest.raises(InputError, match="alpha_min"):
            ImitationConfig(alpha_min=bad)


def test_total_loss_combines_the_paper_terms():
    t = losses.total_loss(torch.tensor(1.0), torch.tensor(2.0), torch.tensor(3.0), torch.tensor(4.0),
                          torch.tensor(5.0), c1=0.5, c2=2.0, c3=0.1, imi_weight=0.2)
    assert t.total.item() == pytest.approx(1.0 + 1.0 + 6.0 - 0.4 + 1.0)


def _demo_pairs(n: int, gen: torch.Generator):
    """States of a dough near the centre with the handles at its +-x ends; the demonstrator rolls
    away from the robot (+y) and presses down, by a constant displacement."""
    obj = torch.randn(n, 9, 4, generator=gen) * 0.02 + torch.tensor([0.0, 0.0, 0.08, 0.92])
    manip = torch.zeros(n, 2, 7)
    manip[:, 0, :3] = torch.tensor([-0.15, 0.0, 0.11]) + torch.randn(n, 3, generator=gen) * 0.01
    manip[:, 1, :3] = manip[:, 0, :3] + torch.tensor([0.3, 0.0, 0.0])
    manip[:, :, 3] = 1.0
    action = torch.tensor([0.0, 0.8, -1.0, 0.0, 0.8, -1.0]).expand(n, 6)
    return Obs(obj=obj, manip=manip, goal=obj.mean(0, keepdim=True).expand(n, -1, -1)), action


@pytest.mark.slow
def test_imitation_moves_the_policy_mean_toward_the_demonstration():
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    agent = make_agent(policy_config("dgform-il"), 100, FeatureNorm(), ActionConfig())
    obs, demo_action = _demo_pairs(64, gen)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-3)
    with torch.no_grad():
        lp0 = demo_log_prob(agent, obs, demo_action).mean().item()
        err0 = (agent.dist(obs).mean - demo_action).abs().mean().item()
    for _ in range(150):
        loss = losses.imitation_loss(demo_log_prob(agent, obs, demo_action))
        opt.zero_grad()
        loss.backward()
        opt.step()
    test_obs, test_action = _demo_pairs(32, gen)
    with torch.no_grad():
        lp1 = demo_log_prob(agent, test_obs, test_action).mean().item()
        err1 = (agent.dist(test_obs).mean - test_action).abs().mean().item()
    assert lp1 > lp0 + 3.0
    assert err1 < 0.2 * err0

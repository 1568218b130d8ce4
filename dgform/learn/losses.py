"""The loss terms of DGform as pure functions of tensors (brax ``agents/ppo/losses.py`` style).

``L = E[L_clip + c1 L_vf + c2 L_dyn - c3 S[pi]]`` (paper Eq. 2), plus the demonstration guidance
``L_imi`` with a fixed weight (DGform-i) or a Lagrange multiplier alpha updated by dual ascent
(DGform-il, paper Eq. 4). Nothing here touches a network or the simulator.
"""

from __future__ import annotations

from typing import NamedTuple

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a [T,B] segment.

    ``dones[t]`` marks that the episode ended after step t (no bootstrap from t+1); ``last_value``
    [B] is V of the state after the segment. Returns (advantages, returns = advantages + values).
    """
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        live = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * live - values[t]
        running = delta + gamma * lam * live * running
        adv[t] = running
    return adv, adv + values


def ppo_clip_loss(logp: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor, clip: float) -> torch.Tensor:
    """L_clip = -E[min(r A, clip(r, 1-eps, 1+eps) A)], r = exp(logp - logp_old)."""
    ratio = (logp - logp_old).exp()
    return -torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv).mean()


def value_loss(value: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """L_vf = 1/2 E[(V - R)^2]."""
    return 0.5 * (value - returns).pow(2).mean()


def dynamics_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """L_dyn: mean squared error of predicted next object node features [B,9,F] (normalised units),
    over the transitions whose observed graph is valid (``mask`` [B])."""
    err = (pred - target).pow(2).mean(dim=(-2, -1))
    if mask is None:
        return err.mean()
    m = mask.to(err.dtype)
    return (err * m).sum() / m.sum().clamp(min=1.0)


def imitation_loss(logp_demo: torch.Tensor) -> torch.Tensor:
    """L_imi = -E[log pi(zeta_t | SXG_zeta_t)] over demonstrated (state, next handle pose) pairs."""
    return -logp_demo.mean()


def dual_ascent(alpha: float, l_imi: float, tau: float, lr: float, decay: float = 1.0, floor: float = 0.0) -> float:
    """One projected gradient-ascent step of max_{alpha >= floor} alpha (L_imi - tau), and while the
    constraint holds (L_imi <= tau) alpha times ``decay``: the gradient step alone shrinks alpha by
    only lr (tau - L_imi), which near the threshold keeps the imitation term at full weight long
    after the policy imitates well enough (1: the plain step). ``floor`` > 0 keeps some imitation on
    for good (0: the paper's rule)."""
    alpha = max(0.0, alpha + lr * (l_imi - tau))
    return max(floor, alpha * decay if l_imi <= tau else alpha)


class LossTerms(NamedTuple):
    total: torch.Tensor
    clip: torch.Tensor
    value: torch.Tensor
    dyn: torch.Tensor
    entropy: torch.Tensor
    imi: torch.Tensor


def total_loss(clip: torch.Tensor, value: torch.Tensor, dyn: torch.Tensor, entropy: torch.Tensor,
               imi: torch.Tensor, c1: float, c2: float, c3: float, imi_weight: float) -> LossTerms:
    """L_clip + c1 L_vf + c2 L_dyn - c3 S + w L_imi (w: DGform-i's weight or DGform-il's alpha)."""
    total = clip + c1 * value + c2 * dyn - c3 * entropy + imi_weight * imi
    return LossTerms(total, clip, value, dyn, entropy, imi)

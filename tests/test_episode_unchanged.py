"""The episode's owner changed how evaluation is written, not what it computes.

The numbers below were printed by ``evaluate_split`` at commit 46810c8, before ``dgform.task.episode``
and ``dgform.task.splits`` existed (the shipped checkpoint and the expert, 2 held-out scenes, 2
rollouts, seed 3). Today's code gives them bit for bit on this machine; the tolerance only allows for
another CPU's float rounding.
"""

from __future__ import annotations

import pytest

from dgform.learn.checkpoint import load_policy
from dgform.learn.evaluate import evaluate_split

CHECKPOINT = "tests/data/dgform-il-quick-obs48.pt"
"""The checkpoint shipped when those numbers were printed (docs/results/obs48_support.md, DGform-il seed 1)."""
BEFORE = {
    ("dgform-il", "all"): {"reward": 16.57390745234829, "binary_iou": 0.30284492468406915,
                           "paper_reward": 10.423982325318965, "iou": 0.18605175006781516},
    ("dgform-il", "initial"): {"reward": 18.506534895826228, "binary_iou": 0.2996829317135038,
                               "paper_reward": 10.021978301105474, "iou": 0.20022467014668294},
    ("expert", "all"): {"reward": 32.57378299646838, "binary_iou": 0.36499341869091784,
                        "paper_reward": 14.126907245129347},
}


@pytest.mark.slow
@pytest.mark.parametrize("who,split", list(BEFORE))
def test_an_episode_on_fixed_seeds_gives_the_same_rewards_as_before(taichi_cpu, who, split):
    policy = load_policy(CHECKPOINT)
    data = evaluate_split(policy if who == "dgform-il" else who, split, 2, 2, seed=3, cfg=policy.cfg)
    for key, value in BEFORE[who, split].items():
        assert data[key]["mean"] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert 0 < data["released"]["shape_iou"]["mean"] <= 1  # taken after the episode: it changes none of the above

"""An evaluated episode ends with the pin lifted off: its ``released`` scores are the dough a person
sees when the robot lets go (a dough held pressed springs back)."""

from __future__ import annotations

import numpy as np

from dgform.sim.config import SimConfig
from dgform.task.controllers import controller_policy
from dgform.task.episode import SCORE_KEYS, run_episode
from dgform.task.splits import draw_split

SIM = SimConfig.preset("quick")


def test_release_lifts_the_pin_after_the_last_horizon_and_changes_nothing_before(taichi_cpu):
    draw = draw_split("all", 2, seed=3)
    world = draw.world(SIM)
    plain = run_episode(world, controller_policy("scripted"), 2, 6)
    draw.reset(world)
    released = run_episode(world, controller_policy("scripted"), 2, 6, release_steps=4)
    assert plain.released is None
    for a, b in zip(plain.per_horizon, released.per_horizon):
        assert all(np.array_equal(a[key], b[key]) for key in SCORE_KEYS)
    assert set(released.released) == set(SCORE_KEYS)
    heights = world.env.pin_pose()[0][:, 2]
    end_heights = released.horizons[-1].executed[-1, :, :, 2].mean(axis=1)  # the handles at the last step
    assert np.allclose(heights - end_heights, 4 * SIM.pin.max_dz_m, atol=1e-6), (heights, end_heights)
    assert not np.array_equal(released.released["shape_iou"], released.per_horizon[-1]["shape_iou"])

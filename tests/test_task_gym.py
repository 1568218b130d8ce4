"""The gymnasium face of the task: gymnasium's own checker passes, and a random rollout through the
gymnasium API earns the same rewards as the project's own ``World`` for the same seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dgform.task.config import TaskConfig
from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.task import gym_env
from dgform.task.world import World

pytestmark = pytest.mark.slow
SMALL = TaskConfig(horizon=10, horizons=2)


def test_gymnasium_env_checker_passes(taichi_cpu):
    env = gym.make(gym_env.ENV_ID, config=SMALL)
    check_env(env.unwrapped, skip_render_check=True)


def test_random_vector_rollout_matches_the_projects_task(taichi_cpu):
    B, steps, seed = 2, 200, 7
    vec = gym.make_vec(gym_env.ENV_ID, num_envs=B, vectorization_mode="vector_entry_point", config=SMALL)
    assert vec.observation_space.shape == (B, gym_env.OBS_DIM) and vec.action_space.shape == (B, 6)
    obs, _ = vec.reset(seed=seed)
    vec.action_space.seed(seed)
    actions = [vec.action_space.sample() for _ in range(steps)]
    got = []
    for a in actions:
        obs, r, term, trunc, _ = vec.step(a)
        assert np.isfinite(obs).all() and not term.any()
        got.append(r)

    # the same episode draws and actions through World directly
    rng = np.random.default_rng(seed)
    world = World(DoughEnv(SimConfig.preset("quick").replace(scene=SceneConfig.random()), B),
                  SMALL.goals.sample_split("train", B), "hetero")
    scale = np.array([SMALL.action.step_xy_m] * 2 + [SMALL.action.step_z_m])
    episode = SMALL.horizon * SMALL.horizons
    want, t = [], 0
    gym_env.episode_draw(rng, B, SMALL).reset(world)
    for a in actions:
        if t == episode:  # the autoreset step: a fresh episode, no reward
            gym_env.episode_draw(rng, B, SMALL).reset(world)
            want.append(np.zeros(B))
            t = 0
            continue
        r, _ = world.step(world.env.handle_poses()[..., :3] + np.clip(a.reshape(B, 2, 3), -1, 1) * scale)
        t += 1
        if t % SMALL.horizon == 0:
            world.reset_pin()
        want.append(r)
    assert np.allclose(np.stack(got), np.stack(want), rtol=0, atol=1e-9)
    assert np.abs(np.stack(got)).sum() > 0

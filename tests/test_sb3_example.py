"""The Stable-Baselines3 example (docs/examples/sb3_ppo.py) trains on the env: SB3's PPO takes exactly
the env steps asked (counted at the env, not only by SB3), updates its policy, saves a model SB3 loads
back, and films an evaluation episode."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow
EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "sb3_ppo.py"


def _example():
    spec = importlib.util.spec_from_file_location("sb3_ppo_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_sb3_ppo_trains_the_steps_asked(taichi_cpu, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    import gymnasium as gym
    from dgform.task import gym_env

    sb3_check_env(gym.make(gym_env.ENV_ID).unwrapped)
    ex = _example()
    cfg = ex.PPOExample(steps=300, n_steps=100, batch_size=50, epochs=2, eval_episodes=1)
    res = ex.train(cfg, tmp_path, video=True)
    assert res["env_steps"] == res["learner_steps"] == 300
    assert json.loads((tmp_path / "result.json").read_text())["env_steps"] == 300
    for k in ("before", "after"):
        assert np.isfinite(res[k]["return"]) and 0.0 <= res[k]["binary_iou"] <= 1.0
    assert list((tmp_path / "video").glob("ppo*.mp4"))
    assert list((tmp_path / "tensorboard").rglob("events.out.tfevents.*"))

    model = PPO.load(tmp_path / "model.zip", device="cpu")
    untrained = PPO("MlpPolicy", gym.make(gym_env.ENV_ID), seed=cfg.seed, device="cpu")
    moved = [not np.allclose(a.detach().numpy(), b.detach().numpy())
             for a, b in zip(model.policy.parameters(), untrained.policy.parameters())]
    assert any(moved), "three PPO updates left every weight at its initial value"


def test_steps_that_are_not_whole_updates_are_refused():
    from dgform.core.errors import InputError

    ex = _example()
    with pytest.raises(InputError, match="multiple of n_steps"):
        ex.train(ex.PPOExample(steps=150, n_steps=100))


def test_sb3_video_recorder_films_the_env(taichi_cpu, tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecVideoRecorder

    from dgform.task import gym_env

    venv = DummyVecEnv([lambda: gym.make(gym_env.ENV_ID, render_mode="rgb_array")])
    venv = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=8,
                            name_prefix="sb3")
    venv.reset()
    for _ in range(9):
        venv.step(np.zeros((1, 6), np.float32))
    venv.close()
    videos = list(tmp_path.glob("sb3*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000

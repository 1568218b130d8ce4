"""Stable-Baselines3 PPO on ``DGform/DoughRolling-v0``: an outside learner on the task, through nothing
but the gymnasium API (install the dev extra: ``pip install -e ".[dev]"``).

    python docs/examples/sb3_ppo.py --steps 20000 --out runs/sb3-ppo --video

writes ``OUT/model.zip`` (SB3's own format), ``OUT/tensorboard/`` (SB3's curves: ``tensorboard
--logdir OUT``), ``OUT/result.json`` (env steps, evaluation return and binary IoU before and after
training) and with ``--video`` ``OUT/video/`` (one evaluation episode filmed by gymnasium's
``RecordVideo`` from the top-down camera). The suite runs a few hundred steps of it
(tests/test_sb3_example.py); docs/gym.md gives a longer run's numbers.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from dgform.core import atomic
from dgform.core.errors import InputError
from dgform.task import gym_env


@dataclass(frozen=True)
class PPOExample:
    steps: int = 20_000
    """Env steps to train (a multiple of ``n_steps``, so SB3 takes exactly this many)."""
    n_steps: int = 500
    """Env steps per PPO update: 10 episodes of the quick preset's 2 x 25 steps."""
    batch_size: int = 100
    epochs: int = 10
    learning_rate: float = 3e-4
    seed: int = 0
    eval_episodes: int = 4
    threads: int = 1


class StepCounter(gym.Wrapper):
    """Counts the env steps SB3 really takes (the check that the learner took what it was asked)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        return self.env.step(action)


def evaluate(model, episodes: int, seed: int, video: Path | None = None) -> dict:
    """Deterministic episodes on fresh train-seed scenes: mean return and final binary IoU."""
    env = gym.make(gym_env.ENV_ID, render_mode="rgb_array" if video else None)
    if video is not None:
        env = gym.wrappers.RecordVideo(env, str(video), episode_trigger=lambda e: e == 0, name_prefix="ppo")
    returns, ious = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done, total, info = False, 0.0, {}
        while not done:
            action = model.predict(obs, deterministic=True)[0] if model is not None else np.zeros(6, np.float32)
            obs, r, term, trunc, info = env.step(action)
            total, done = total + r, term or trunc
        returns.append(total)
        ious.append(float(info["binary_iou"]))
    env.close()
    return {"return": float(np.mean(returns)), "binary_iou": float(np.mean(ious))}


def train(cfg: PPOExample, out: Path | None = None, video: bool = False) -> dict:
    """Train SB3's PPO for ``cfg.steps`` env steps; returns the result.json object."""
    import torch
    from stable_baselines3 import PPO

    if cfg.steps % cfg.n_steps:
        raise InputError("--steps", str(cfg.steps), f"must be a multiple of n_steps ({cfg.n_steps})")
    torch.set_num_threads(cfg.threads)
    env = StepCounter(gym.make(gym_env.ENV_ID))
    model = PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.epochs,
                learning_rate=cfg.learning_rate, seed=cfg.seed, device="cpu", verbose=0,
                tensorboard_log=str(out / "tensorboard") if out else None)
    before = evaluate(model, cfg.eval_episodes, 10_000 + cfg.seed)
    model.learn(total_timesteps=cfg.steps, progress_bar=False)
    after = evaluate(model, cfg.eval_episodes, 10_000 + cfg.seed, out / "video" if out and video else None)
    result = {"config": asdict(cfg), "env_steps": env.steps, "learner_steps": int(model.num_timesteps),
              "before": before, "after": after}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / "model.zip")
        atomic.write_json(out / "result.json", result)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=PPOExample.steps)
    ap.add_argument("--seed", type=int, default=PPOExample.seed)
    ap.add_argument("--out", type=Path, default=Path("runs/sb3-ppo"))
    ap.add_argument("--video", action="store_true", help="film one evaluation episode after training")
    a = ap.parse_args()
    print(json.dumps(train(PPOExample(steps=a.steps, seed=a.seed), a.out, a.video), indent=2))


if __name__ == "__main__":
    main()

"""CLI: ``dgform train``, ``dgform eval`` and ``dgform infer`` (thin wrappers over train/evaluate)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError
from dgform.progress import stderr_progress


@dataclass
class Train(Command):
    """Train DGform (or a baseline) in the simulator; writes config.json, metrics.jsonl, checkpoint.pt."""

    algo: Literal["dgform", "dgform-i", "dgform-il", "ppo-he", "ppo-ho", "ppo-f", "diffskill"] = "dgform-il"
    preset: Literal["quick", "paper"] = "quick"
    iterations: int = 20
    """Short horizons per env (one PPO update each)."""
    envs: int = 4
    seed: int = 0
    horizon: int | None = None
    """Steps per short horizon; default: the preset's (quick 25, paper 50)."""
    goal_radius: float = 0.2
    """Radius (m) of the disc goal centred on the board."""
    demos: Path = Path("demos")
    """Demonstrations for dgform-i / dgform-il."""
    out: Path = Path("runs/dgform")
    resume: bool = False
    """Continue the run in --out from its checkpoint."""
    occlusion: bool = False
    """Observe the graph with the pin in view (held where it hides the outline), as a real camera."""
    threads: int = 1
    arch: Literal["cpu", "cuda"] = "cpu"

    def run(self) -> CommandResult:
        from dgform.learn.config import TrainConfig
        from dgform.learn.train import train

        cfg = TrainConfig(algo=self.algo, preset=self.preset, iterations=self.iterations, envs=self.envs,
                          seed=self.seed, horizon=self.horizon, goal_radius_m=self.goal_radius,
                          demos=str(self.demos), occlusion=self.occlusion, threads=self.threads, arch=self.arch)
        r = train(cfg, stderr_progress(), out=self.out, resume=self.resume)
        data = {"algo": r.algo, "iterations": r.iterations, "env_steps": r.env_steps, "wall_s": r.wall_s,
                "final_reward": r.final_reward, "final_binary_iou": r.final_binary_iou, "alpha": r.alpha,
                "checkpoint": r.checkpoint}
        return CommandResult(data, summary_lines(f"dgform train ({r.algo}, {self.preset})", data))


@dataclass
class Eval(Command):
    """Table 2 metrics of a checkpoint on test scenes with random initial shapes and camera poses."""

    checkpoint: Path = Path("demos/checkpoints/dgform-il-quick.pt")
    scenes: int = 4
    rollouts: int = 2
    """Short horizons per scene (the pin is reset after each)."""
    seed: int = 0
    goal_radius: float | None = None
    """Disc goal radius (m); default: the one the policy was trained for."""

    def run(self) -> CommandResult:
        from dgform.learn.checkpoint import load_policy
        from dgform.learn.evaluate import evaluate_policy

        policy = load_policy(self.checkpoint)
        data = evaluate_policy(policy, self.scenes, self.rollouts, self.seed, self.goal_radius, stderr_progress())
        keys = ["algo", "reward", "iou", "binary_iou", "sdf", "density", "scenes", "rollouts"]
        return CommandResult({k: data[k] for k in keys}, summary_lines(f"dgform eval ({policy.algo})", data, keys))


@dataclass
class Infer(Command):
    """The deployment loop in the simulator: observe -> H waypoints -> execute -> reset pin, K times."""

    checkpoint: Path = Path("demos/checkpoints/dgform-il-quick.pt")
    goal_radius: float = 0.2
    rollouts: int = 5
    """The paper's real-robot experiment uses 5 rollouts."""
    seed: int = 0
    split: Literal["train", "test"] = "test"
    """Scene seed set of the initial dough."""
    out: Path | None = None
    """Write the waypoints [K,H,2,7] here (.npy) for ``dgform plan``."""
    record: Path | None = None
    """Write a rerun recording (.rrd) of the rollouts here: simulated vs predicted graphs, pin, metrics."""

    def run(self) -> CommandResult:
        import numpy as np

        from dgform import atomic
        from dgform.learn.checkpoint import load_policy, sim_config
        from dgform.learn.evaluate import run_inference
        from dgform.sim.env import DoughEnv
        from dgform.sim.goals import Goal, GoalShape
        from dgform.sim.scene import scene_seeds

        if self.out is not None and self.out.suffix != ".npy":
            raise InputError(self.out, "", "waypoints are written as .npy; give a path ending in .npy")
        if self.record is not None and self.record.suffix != ".rrd":
            raise InputError(self.record, "", "recordings are rerun .rrd files; give a path ending in .rrd")
        policy = load_policy(self.checkpoint)
        sim = sim_config(policy.cfg, random_scenes=True)
        goal = Goal.from_shape(GoalShape("disc", radii=(self.goal_radius, self.goal_radius)), sim)
        env = DoughEnv(sim, 1)
        env.reset(seeds=scene_seeds(self.split, 1, start=self.seed))
        res = run_inference(policy, env, goal, self.rollouts, stderr_progress())
        wp = res.waypoints
        if self.out is not None:
            with atomic.atomic_path(self.out) as tmp, open(tmp, "wb") as f:
                np.save(f, wp)
        if self.record is not None:
            from dgform.record import record_inference

            record_inference(res, self.record)
        last = res.rollouts[-1].metrics
        data = {"algo": policy.algo, "rollouts": len(res.rollouts), "waypoints_shape": list(wp.shape),
                "reward": last["reward"], "binary_iou": last["binary_iou"],
                "prediction_error_m": res.prediction_error_m,
                "per_rollout": [r.metrics for r in res.rollouts],
                "waypoints": str(self.out) if self.out is not None else None,
                "recording": str(self.record) if self.record is not None else None}
        keys = ["algo", "rollouts", "waypoints_shape", "reward", "binary_iou", "prediction_error_m", "waypoints",
                "recording"]
        return CommandResult(data, summary_lines(f"dgform infer ({policy.algo})", data, keys))

"""``dgform bench plan``: where a planner's decision time goes, and what the state copy and the
gradient cost beside one simulator step (each measured in the same run).

Per planner and preset: decisions per second (one decision = one scene's next action chosen),
simulator steps per decision (single-env steps, a batched step of n envs counting n) and the split
of wall time into ``sim`` (stepping candidates), ``copy`` (the state copied to them on the device),
``metrics`` (scoring them), ``optimiser`` (sampling and refitting) and ``other``; they add to 1.
``state_copy_ms_per_env`` is one env's whole state copied to a batch, per destination env;
``step_ms`` one simulator step of that batch per env; ``backward_over_forward`` the gradient
planner's backward pass over its forward pass (``dgform.sim.mpm.differentiable``), where it is available.

With ``--checkpoint``, the learned policy's row on the same scenes: what amortising the planner
buys. ``ms_per_step`` is the thinking time per executed step and scene (the planner's decision is
held for ``hold`` steps; DGform observes once per short horizon and imagines its waypoints, a
step-by-step policy observes and acts every step), and ``policy_speedup_per_step``
the planner's over the policy's, measured in the same run.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError

SPLIT = ("sim", "copy", "metrics", "optimiser")


def _sampling_row(preset: str, scenes: int, candidates: int, decisions: int) -> tuple[dict, dict]:
    """The CEM planner's row and the copy / step timings, on the held-out split ``all``."""
    from dgform.sim.config import SimConfig
    from dgform.sim.mpm.state_copy import copy_envs
    from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
    from dgform.task.splits import draw_split
    from dgform.core.timing import Stopwatch, measuring

    sim = SimConfig.preset(preset)
    world = draw_split("all", scenes, 0).world(sim)
    planner = SamplingPlanner(CEMConfig(candidates=candidates, rounds=2))
    planner.decide(world, planner.cfg.hold)  # compiles the kernels
    steps0 = planner.cost.sim_steps
    sw = Stopwatch()
    t0 = time.perf_counter()
    with measuring(sw):
        for _ in range(decisions):
            planner.decide(world, planner.cfg.hold)
    wall = time.perf_counter() - t0
    row = {"planner": "cem", "preset": preset, "candidates": candidates, "scenes": scenes,
           "decisions_per_s": decisions * scenes / wall,
           "ms_per_step": wall / (decisions * scenes * planner.cfg.hold) * 1e3,
           "sim_steps_per_decision": (planner.cost.sim_steps - steps0) / (decisions * scenes),
           "split": sw.shares(wall, SPLIT)}
    scratch = planner._candidates_env(world.env, scenes)
    n = scratch.n_envs
    reps = 5
    t0 = time.perf_counter()
    for _ in range(reps):
        copy_envs(world.env, 0, scratch, np.arange(n))
    scratch.particles()  # the copies have landed
    copy_ms = (time.perf_counter() - t0) / reps / n * 1e3
    t0 = time.perf_counter()
    scratch.step_lowlevel(np.zeros((n, 3)))
    step_ms = (time.perf_counter() - t0) / n * 1e3
    return row, {"state_copy_ms_per_env": copy_ms, "step_ms": step_ms, "copy_over_step": copy_ms / step_ms}


def _policy_row(checkpoint: Path, scenes: int, horizons: int) -> dict:
    """A trained policy on the planner's scenes (split ``all``), thinking as it does when it is scored:
    DGform observes once per short horizon and imagines its H waypoints (the deployment loop), a
    step-by-step policy observes (render -> graph) and acts every step. The simulator's own steps are
    not counted, as the planner's executed steps are not."""
    import torch

    from dgform.learn.checkpoint import load_policy
    from dgform.learn.rollout import AgentPolicy, imagine

    policy = load_policy(checkpoint)
    world = _policy_world(policy, scenes)
    agent, pin = policy.agent, world.env.cfg.pin
    H = policy.cfg.task.sim_horizon(world.env.cfg.horizon)
    step_by_step = AgentPolicy(agent, False, policy.algo)
    step_by_step.act(world, 0)  # compiles the render and graph kernels
    thinking = 0.0
    for _ in range(horizons):
        if policy.cfg.policy.model_based:
            t0 = time.perf_counter()
            with torch.no_grad():
                waypoints = imagine(agent, world.observe()[0], H, pin, deterministic=True).waypoints
            thinking += time.perf_counter() - t0
            for t in range(H):
                world.step(waypoints[t][..., :3].numpy())
        else:
            for t in range(H):
                t0 = time.perf_counter()
                command = step_by_step.act(world, t)
                thinking += time.perf_counter() - t0
                world.step(command)
        world.reset_pin()
    steps = horizons * H
    return {"planner": f"policy:{policy.algo}", "preset": policy.cfg.task.preset, "checkpoint": str(checkpoint),
            "scenes": scenes, "acts_every": H if policy.cfg.policy.model_based else 1,
            "decisions_per_s": steps * scenes / thinking, "ms_per_step": thinking / (steps * scenes) * 1e3,
            "sim_steps_per_decision": 0.0}


def _policy_world(policy, scenes: int):
    """The planner's scenes (split ``all``, seed 0) in the simulator and observation ``policy`` was trained for."""
    from dgform.learn.checkpoint import sim_config
    from dgform.task.splits import draw_split

    return draw_split("all", scenes, 0).world(sim_config(policy.cfg, random_scenes=False), policy.cfg.policy.obs,
                                              policy.cfg.task.occlusion)


def _backward_over_forward(preset: str) -> float | None:
    try:
        from dgform.sim.mpm.differentiable import benchmark_backward
    except ImportError:
        return None
    return float(benchmark_backward(preset, repeats=3)["backward_over_forward"])  # medians: one pass varies ~20 %


@dataclass
class BenchPlan(Command):
    """Planner decisions per second and their split; state copy and gradient cost beside a step."""

    presets: tuple[Literal["quick", "paper"], ...] = ("quick", "paper")
    scenes: int = 2
    candidates: int = 8
    decisions: int = 2
    """Timed decisions per preset, after one that compiles the kernels."""
    gradient: bool = True
    """Also measure the gradient planner's backward / forward ratio."""
    checkpoint: Path | None = None
    """A trained policy (``dgform train``'s checkpoint.pt) timed on the same scenes, on its own preset."""
    policy_horizons: int = 2
    """Short horizons the policy is timed over."""

    def run(self) -> CommandResult:
        if min(self.scenes, self.candidates, self.decisions) < 1:
            raise InputError("dgform bench plan", "--scenes/--candidates/--decisions", "must be >= 1")
        t0 = time.perf_counter()
        rows, per_preset = [], {}
        for preset in self.presets:
            row, timings = _sampling_row(preset, self.scenes, self.candidates, self.decisions)
            if self.gradient:
                timings["backward_over_forward"] = _backward_over_forward(preset)
            rows.append(row)
            per_preset[preset] = timings
        first = per_preset[self.presets[0]]
        speedup = None
        if self.checkpoint is not None:
            learned = _policy_row(self.checkpoint, self.scenes, self.policy_horizons)
            same = [r for r in rows if r["preset"] == learned["preset"]]
            speedup = same[0]["ms_per_step"] / learned["ms_per_step"] if same else None
            rows.append(learned)
        data = {"rows": rows, "per_preset": per_preset, "state_copy_ms_per_env": first["state_copy_ms_per_env"],
                "step_ms": first["step_ms"], "backward_over_forward": first.get("backward_over_forward"),
                "policy_speedup_per_step": speedup,
                "wall_s": time.perf_counter() - t0, "load_avg": os.getloadavg()[0]}
        return CommandResult(data, summary_lines("dgform bench plan (decisions/s, split, copy and gradient cost)",
                                                 data))

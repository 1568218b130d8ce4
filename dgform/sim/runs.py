"""Headless simulator jobs behind ``dgform sim`` and ``dgform bench sim``.

Timings exclude kernel compilation: each job compiles first (a zero-substep launch and one step)
and then times only the stepping. The benchmark also reports work per CPU-second of this process
(``*_per_cpu_s``), which other jobs on a shared machine disturb less than wall-clock rates.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from dgform.core.progress import Progress
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.gridmass import grid_mass
from dgform.sim.metrics.scores import evaluate
from dgform.sim.scripted import RollingScript, scripted_rolling_targets


def _total_mass(env: DoughEnv) -> np.ndarray:
    return grid_mass(env.particles_sim(), env.cfg.n_grid, env.particle_mass).sum(axis=(1, 2, 3))


def _script_for(goal: Goal) -> RollingScript:
    return RollingScript(bottom_m=goal.shape.height(goal.volume_m3))


def run_scripted(cfg: SimConfig, n_envs: int, steps: int, seed: int, goal_shape: GoalShape,
                 progress: Progress | None = None) -> dict:
    """Roll B envs with the scripted policy toward ``goal_shape``; metrics at start and end."""
    t0 = time.perf_counter()
    env = DoughEnv(cfg, n_envs=n_envs, seed=seed)
    env.solver.advance(0)
    compile_s = time.perf_counter() - t0
    goal = Goal.from_shape(goal_shape, cfg)
    script = _script_for(goal)
    start, mass0 = evaluate(env, goal), _total_mass(env)
    t0 = time.perf_counter()
    for s in range(steps):
        env.step(scripted_rolling_targets(env.handle_poses(), s, env.pin_radius, goal_shape.centre, script))
        if progress is not None:
            progress.update(s + 1, steps, "rolling")
    wall = time.perf_counter() - t0
    end, mass1 = evaluate(env, goal), _total_mass(env)
    substeps = steps * cfg.substeps
    return {
        "particles": cfg.n_particles, "envs": n_envs, "steps": steps, "substeps": substeps,
        "compile_s": compile_s, "wall_s": wall,
        "substeps_per_s": substeps / wall if wall > 0 else 0.0,
        "particle_substeps_per_s": n_envs * cfg.n_particles * substeps / wall if wall > 0 else 0.0,
        "mass_drift": float(np.max(np.abs(mass1 - mass0) / mass0)),
        "nan_resets": env.nan_resets,
        "iou_start": float(start["iou"].mean()), "iou_end": float(end["iou"].mean()),
        "binary_iou_start": float(start["binary_iou"].mean()), "binary_iou_end": float(end["binary_iou"].mean()),
        "sdf_start": float(start["sdf"].mean()), "sdf_end": float(end["sdf"].mean()),
        "density_start": float(start["density"].mean()), "density_end": float(end["density"].mean()),
        "reward": float((start["loss"] - end["loss"]).mean()),
        "area_ratio": float((end["area_m2"] / start["area_m2"]).mean()),
        "height_ratio": float((end["max_height_m"] / start["max_height_m"]).mean()),
    }


@dataclass(frozen=True)
class BenchCase:
    preset: str
    n_envs: int

    @property
    def key(self) -> str:
        return f"{self.preset}_b{self.n_envs}"


def bench_case(case: BenchCase, seconds: float, arch: str = "cpu") -> dict:
    """Particle-substeps per second of scripted rolling, timed for about ``seconds`` after warm-up."""
    cfg = SimConfig.preset(case.preset).replace(arch=arch)
    env = DoughEnv(cfg, n_envs=case.n_envs, seed=0)
    goal_shape = GoalShape(radii=(0.25, 0.25))
    script = _script_for(Goal.from_shape(goal_shape, cfg))

    def step(s: int) -> None:
        env.step(scripted_rolling_targets(env.handle_poses(), s, env.pin_radius, goal_shape.centre, script))

    step(0)  # compiles
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while steps < 2 or time.perf_counter() - t0 < seconds:
        step(steps + 1)
        steps += 1
        if steps % cfg.horizon == 0:
            env.reset_pin()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    work = case.n_envs * cfg.n_particles * steps * cfg.substeps
    return {"steps": steps, "wall_s": wall, "particle_substeps_per_s": work / wall,
            "particle_substeps_per_cpu_s": work / cpu}


def run_bench(cases: list[BenchCase], seconds: float, arch: str = "cpu") -> dict:
    load_before = os.getloadavg()
    out: dict = {"cpus": os.cpu_count(), "arch": arch, "seconds_per_case": seconds}
    for case in cases:
        r = bench_case(case, seconds, arch)
        out[case.key] = r["particle_substeps_per_s"]
        out[f"{case.key}_steps"] = r["steps"]
        out[f"{case.key}_per_cpu_s"] = r["particle_substeps_per_cpu_s"]
    for case in cases:
        single = f"{case.preset}_b1"
        if case.n_envs > 1 and single in out:
            out[f"{case.key}_over_b1"] = out[case.key] / out[single]
    out["load_before"] = list(load_before)
    out["load_after"] = list(os.getloadavg())
    return out

"""``dgform bench render``: the observation and metric kernels against their NumPy oracles.

Per preset and batch size, on one env of scripted-rolled doughs with a jittered camera per env,
milliseconds per batch (median of repeats after a warm-up call that compiles; NumPy and kernel calls
alternate, so that both see the same load on a shared machine):

* ``render``: the view with the pin, ``render_rgbd_numpy(env.particles(), ...)`` vs ``render_env``;
* ``render_both``: the views with and without the pin, two NumPy renders vs one ``pin="both"``;
* ``metrics``: ``evaluate_numpy`` vs ``evaluate``;
* ``goals``: the targets of B new goals (an episode's), their host grid mass and scipy SDF
  (``Goal.grid_mass``, ``Goal.sdf``) vs the goal stack made on the device (``metric_kernels``).

Each ``*_speedup`` is NumPy time over kernel time measured in the same run, next to the load average.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate, evaluate_numpy
from dgform.sim.render.rgbd import render_env, topdown_camera
from dgform.sim.render.reference import render_rgbd_numpy
from dgform.sim.scripted import RollingScript, scripted_rolling_targets
from dgform.task.goal_distribution import GoalDistribution


def paired_ms(numpy_fn, kernel_fn, repeats: int) -> tuple[float, float]:
    """Median ms of each, timed in alternation after a warm-up call, so both see the same load."""
    numpy_fn(), kernel_fn()
    ts = np.empty((repeats, 2))
    for r in range(repeats):
        for i, fn in enumerate((numpy_fn, kernel_fn)):
            t0 = time.perf_counter()
            fn()
            ts[r, i] = time.perf_counter() - t0
    numpy_ms, kernel_ms = np.median(ts, axis=0) * 1e3
    return float(numpy_ms), float(kernel_ms)


def bench_render_case(preset: str, n_envs: int, repeats: int, arch: str = "cpu") -> dict[str, float]:
    from dgform.sim.metrics.kernels import goal_stack  # imports Taichi: not at the CLI's start (its banner

    cfg = SimConfig.preset(preset).replace(arch=arch)
    env = DoughEnv(cfg, n_envs=n_envs, seed=0)
    shape = GoalShape(radii=(0.25, 0.25))
    goal = Goal.from_shape(shape, cfg)
    script = RollingScript(bottom_m=shape.height(goal.volume_m3))
    for s in range(3):
        env.step(scripted_rolling_targets(env.handle_poses(), s, env.pin_radius, shape.centre, script))
    rng = np.random.default_rng(0)
    cams = [topdown_camera(rng=rng) for _ in range(n_envs)]

    def numpy_view(pin: bool):
        ends = dict(pin_ends=env.handle_poses()[:, :, :3], pin_radius=env.pin_radius) if pin else {}
        return render_rgbd_numpy(env.particles(), cams, **ends)

    shapes = GoalDistribution().sample_split("train", n_envs)

    def new_goals() -> list[Goal]:
        return [Goal.from_shape(s, cfg) for s in shapes]

    cases = {
        "render": (lambda: numpy_view(True), lambda: render_env(env, cams, pin=True)),
        "render_both": (lambda: (numpy_view(True), numpy_view(False)), lambda: render_env(env, cams, pin="both")),
        "metrics": (lambda: evaluate_numpy(env, goal), lambda: evaluate(env, goal)),
        "goals": (lambda: [(g.grid_mass, g.sdf) for g in new_goals()], lambda: goal_stack(new_goals(), env)),
    }
    out = {}
    for name, (numpy_fn, kernel_fn) in cases.items():
        numpy_ms, kernel_ms = paired_ms(numpy_fn, kernel_fn, repeats)
        out[f"{name}_numpy_ms"], out[f"{name}_kernel_ms"] = numpy_ms, kernel_ms
        out[f"{name}_speedup"] = numpy_ms / kernel_ms
    return out


def run_bench_render(presets: tuple[str, ...], batch_sizes: tuple[int, ...], repeats: int,
                     arch: str = "cpu") -> dict:
    out: dict = {"cpus": os.cpu_count(), "arch": arch, "repeats": repeats, "load_before": list(os.getloadavg())}
    for preset in presets:
        for b in batch_sizes:
            for k, v in bench_render_case(preset, b, repeats, arch).items():
                out[f"{preset}_b{b}_{k}"] = v
    out["load_after"] = list(os.getloadavg())
    return out


@dataclass
class BenchRender(Command):
    """Render and metrics: NumPy oracle vs Taichi kernels, ms per batch and their ratio (same run).

    Keys ``<preset>_b<B>_{render,render_both,metrics,goals}_{numpy_ms,kernel_ms,speedup}`` and the load
    average before and after (the module docstring says what each times).
    """

    repeats: int = 15
    """Timed calls of each, after one warm-up call."""
    arch: Literal["cpu", "cuda"] = "cpu"
    presets: tuple[Literal["paper", "quick"], ...] = ("quick", "paper")
    batch_sizes: tuple[int, ...] = (8, 32)

    def run(self) -> CommandResult:
        from dgform.core.runtime import init_taichi

        if self.repeats < 1:
            raise InputError("dgform bench render", "--repeats", f"must be >= 1, got {self.repeats}")
        if not self.batch_sizes or min(self.batch_sizes) < 1:
            raise InputError("dgform bench render", "--batch-sizes", f"must be ints >= 1, got {self.batch_sizes}")
        init_taichi(self.arch)
        data = run_bench_render(tuple(self.presets), tuple(self.batch_sizes), self.repeats, self.arch)
        return CommandResult(data, summary_lines("dgform bench render (ms per batch; speedup = numpy / kernel)", data))

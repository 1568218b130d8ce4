"""CLI: ``dgform sim`` (scripted rolling, metrics), ``dgform bench sim`` (particle-substeps/s) and
``dgform bench render`` (render and metric kernels vs NumPy)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError


@dataclass
class Sim(Command):
    """Roll the dough with the scripted back-and-forth policy toward a disc goal; print metrics."""

    preset: Literal["paper", "quick"] = "quick"
    envs: int = 4
    steps: int = 50
    seed: int = 0
    arch: Literal["cpu", "cuda"] = "cpu"
    goal_radius: float = 0.25
    """Radius (m) of the disc goal centred on the board; its volume is the dough's."""
    random_scenes: bool = False
    """Sample random initial shapes (the generalisation scene set) instead of the paper's box."""

    def run(self) -> CommandResult:
        from dgform.progress import stderr_progress
        from dgform.sim.config import SceneConfig, SimConfig
        from dgform.sim.goals import GoalShape
        from dgform.sim.runs import run_scripted

        if self.envs < 1:
            raise InputError("dgform sim", "--envs", f"must be >= 1, got {self.envs}")
        if self.steps < 1:
            raise InputError("dgform sim", "--steps", f"must be >= 1, got {self.steps}")
        cfg = SimConfig.preset(self.preset).replace(arch=self.arch)
        if self.random_scenes:
            cfg = cfg.replace(scene=SceneConfig.random())
        goal = GoalShape(kind="disc", radii=(self.goal_radius, self.goal_radius))
        progress = None if self.json else stderr_progress()
        data = run_scripted(cfg, self.envs, self.steps, self.seed, goal, progress)
        return CommandResult(data, summary_lines(f"dgform sim ({self.preset}, {self.arch})", data))


@dataclass
class BenchSim(Command):
    """Particle-substeps per second at B = 1 and B = 8 on both presets (compile time excluded).

    Keys ``<preset>_b<B>`` (wall clock), ``<preset>_b<B>_per_cpu_s`` (per CPU-second of this
    process), ``<preset>_b<B>_over_b1`` (batching speed-up, same run) and the load average.
    """

    seconds: float = 3.0
    """Timed stepping per measurement, after warm-up."""
    arch: Literal["cpu", "cuda"] = "cpu"
    presets: tuple[Literal["paper", "quick"], ...] = ("paper", "quick")
    batch_sizes: tuple[int, ...] = (1, 8)

    def run(self) -> CommandResult:
        from dgform.sim.runs import BenchCase, run_bench

        if not self.seconds > 0:
            raise InputError("dgform bench sim", "--seconds", f"must be > 0, got {self.seconds}")
        if not self.batch_sizes or min(self.batch_sizes) < 1:
            raise InputError("dgform bench sim", "--batch-sizes", f"must be ints >= 1, got {self.batch_sizes}")
        cases = [BenchCase(p, b) for p in self.presets for b in self.batch_sizes]
        data = run_bench(cases, self.seconds, self.arch)
        return CommandResult(data, summary_lines("dgform bench sim (particle-substeps/s)", data))


@dataclass
class BenchRender(Command):
    """Render and metrics: NumPy oracle vs Taichi kernels, ms per batch and their ratio (same run).

    Keys ``<preset>_b<B>_{render,render_both,metrics}_{numpy_ms,kernel_ms,speedup}`` and the load
    average before and after (``dgform.sim.bench_render`` says what each times).
    """

    repeats: int = 15
    """Timed calls of each, after one warm-up call."""
    arch: Literal["cpu", "cuda"] = "cpu"
    presets: tuple[Literal["paper", "quick"], ...] = ("quick", "paper")
    batch_sizes: tuple[int, ...] = (8, 32)

    def run(self) -> CommandResult:
        from dgform.runtime import init_taichi
        from dgform.sim.bench_render import run_bench_render

        if self.repeats < 1:
            raise InputError("dgform bench render", "--repeats", f"must be >= 1, got {self.repeats}")
        if not self.batch_sizes or min(self.batch_sizes) < 1:
            raise InputError("dgform bench render", "--batch-sizes", f"must be ints >= 1, got {self.batch_sizes}")
        init_taichi(self.arch)
        data = run_bench_render(tuple(self.presets), tuple(self.batch_sizes), self.repeats, self.arch)
        return CommandResult(data, summary_lines("dgform bench render (ms per batch; speedup = numpy / kernel)", data))

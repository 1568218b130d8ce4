"""``dgform bench sim``: MLS-MPM particle-substeps per second, batched against B = 1 in the same run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError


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

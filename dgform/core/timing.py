"""Where a run's wall time goes: named, exclusive timing sections (``sim``, ``render``, ``metrics``, ...).

Code marks its stages with ``with section("render"):``; nothing is measured (and almost nothing is
paid) unless a caller has started a ``Stopwatch`` with ``measuring()``, as ``dgform bench learn``
does. Sections are exclusive: time spent in a nested section counts only there, so the shares add up
to the measured wall time and "other" is what no section claimed.

On asynchronous devices (Taichi or torch on CUDA) a section's work may still be running when its
block ends; ``Stopwatch.sync`` (e.g. ``ti.sync`` and ``torch.cuda.synchronize``) is called at each
exit so the time lands in the section that launched the work.

Each section also records the process's CPU time (all its threads), so ``cores`` tells how many
cores a stage kept busy: about 1 for single-threaded Python and NumPy, up to the machine's cores for
the solver's kernels. On a machine whose cores are all busy, only less work makes a run faster.
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterator


@dataclass
class Stopwatch:
    sync: Callable[[], None] | None = None
    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    cpu_seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    """Process CPU seconds (every thread) per section, exclusive as ``seconds``."""
    _stack: list[list[float]] = field(default_factory=list)
    """Per open section: [start time, start CPU time, seconds and CPU seconds of its nested sections]."""

    def clear(self) -> None:
        self.seconds.clear()
        self.cpu_seconds.clear()

    def shares(self, wall_s: float, names: tuple[str, ...]) -> dict[str, float]:
        """Fraction of ``wall_s`` per name, plus ``other`` (the unclaimed rest); they add to 1."""
        out = {n: self.seconds.get(n, 0.0) / wall_s for n in names}
        out["other"] = max(0.0, 1.0 - sum(out.values()))
        total = sum(out.values())
        return {k: v / total for k, v in out.items()}

    def cores(self, wall_s: float, cpu_s: float, names: tuple[str, ...]) -> dict[str, float]:
        """Cores busy on average in each named section (CPU seconds / wall seconds; 0 for one that
        never ran), and in ``other``, the rest of ``wall_s`` and ``cpu_s``."""
        out = {n: self.cpu_seconds.get(n, 0.0) / self.seconds[n] if self.seconds.get(n) else 0.0 for n in names}
        rest_wall = wall_s - sum(self.seconds.get(n, 0.0) for n in names)
        rest_cpu = cpu_s - sum(self.cpu_seconds.get(n, 0.0) for n in names)
        out["other"] = max(rest_cpu, 0.0) / rest_wall if rest_wall > 1e-9 else 0.0
        return out


_active: Stopwatch | None = None


@contextmanager
def measuring(stopwatch: Stopwatch) -> Iterator[Stopwatch]:
    """Measure every ``section`` entered in this process while the block runs."""
    global _active
    previous, _active = _active, stopwatch
    try:
        yield stopwatch
    finally:
        _active = previous


@contextmanager
def section(name: str) -> Iterator[None]:
    sw = _active
    if sw is None:
        yield
        return
    frame = [time.perf_counter(), time.process_time(), 0.0, 0.0]
    sw._stack.append(frame)
    try:
        yield
    finally:
        if sw.sync is not None:
            sw.sync()
        sw._stack.pop()
        elapsed, cpu = time.perf_counter() - frame[0], time.process_time() - frame[1]
        sw.seconds[name] += elapsed - frame[2]
        sw.cpu_seconds[name] += cpu - frame[3]
        if sw._stack:
            sw._stack[-1][2] += elapsed
            sw._stack[-1][3] += cpu

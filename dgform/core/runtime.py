"""Process-wide runtime choices: the Taichi arch (initialised once, never at import) and torch device."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from pathlib import Path
from typing import Literal

Arch = Literal["cpu", "cuda"]

_lock = threading.Lock()
_taichi_arch: str | None = None
_pinned_workers: dict[int, int] = {}


def init_taichi(arch: Arch = "cpu", *, debug: bool = False, threads: int | None = None) -> str:
    """Initialise Taichi once for this process and return the arch in use.

    Later calls with the same arch are free; asking for another arch after init is an error,
    because Taichi fields and kernels compiled for one arch cannot be moved to another.
    ``threads`` caps Taichi's CPU threads (parallel experiment runs get one core each). On the CPU,
    Taichi's worker threads then get a core each where they are one per allowed core
    (``pin_cpu_workers``).
    """
    global _taichi_arch
    with _lock:
        if _taichi_arch is not None:
            if arch != _taichi_arch:
                raise RuntimeError(f"Taichi already initialised on {_taichi_arch!r}; cannot switch to {arch!r}")
            return _taichi_arch
        before = _thread_ids()
        # Taichi prints its banner on stdout; keep stdout for `--json` output alone.
        with contextlib.redirect_stdout(sys.stderr):
            import taichi as ti

            ti_arch = {"cpu": ti.cpu, "cuda": ti.cuda}[arch]
            extra = {"cpu_max_num_threads": threads} if threads else {}
            ti.init(arch=ti_arch, debug=debug, default_fp=ti.f32, fast_math=True,
                    offline_cache=True, log_level=ti.WARN, **extra)
        _taichi_arch = arch
        if arch == "cpu":
            _pinned_workers.update(pin_cpu_workers(_thread_ids() - before))
        return arch


def taichi_arch() -> str | None:
    return _taichi_arch


def torch_device(name: str = "cpu"):
    import torch

    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("torch device 'cuda' was asked for but CUDA is not available")
    return torch.device(name)


def pinned_workers() -> dict[int, int]:
    """Thread id -> core of the Taichi CPU workers ``init_taichi`` pinned (empty: none)."""
    return dict(_pinned_workers)


def _thread_ids() -> set[int]:
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:  # not Linux: nothing to pin
        return set()


def _cpu_ns(tid: int) -> int | None:
    try:
        return int(Path(f"/proc/self/task/{tid}/schedstat").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def pin_cpu_workers(new_threads: set[int]) -> dict[int, int]:
    """Pin each of Taichi's CPU worker threads (found among ``new_threads``, the threads its init
    started, as those that run a parallel probe loop) to its own allowed core; returns tid -> core.

    Why: Taichi gives each worker one contiguous share of a parallel loop (the solver's envs), so
    a step ends when the slower worker does, and Linux often wakes both workers on one core and
    moves one away only milliseconds later. On this project's 2-core machine, 26 of 40 quick B = 8
    solver steps took 15-23 ms instead of 12 ms that way (median 16.2 ms); pinned, none did (median
    11.7 ms). Skipped (nothing pinned) unless there are two or more workers, one per allowed core:
    with fewer workers, the process shares the machine by design (parallel runs would all be pinned
    to the same first cores), with more they cannot have a core each. Skipped too without Linux's
    per-thread CPU times."""
    import taichi as ti

    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    n = ti.lang.impl.current_cfg().cpu_max_num_threads
    if n < 2 or n != len(allowed):
        return {}
    probe = _probe(n)
    probe(1)  # compiles it: whatever threads compiling starts have run by now
    # Taichi's init also starts short-lived threads (its offline cache's); those already gone are no worker
    start = {t: ns for t in new_threads if (ns := _cpu_ns(t)) is not None}
    if not start:
        return {}
    used: dict[int, int] = {}
    for k in (1, 2, 4, 8, 16):  # a worker that wakes late may find the probe's work already taken
        probe(k)
        used = {t: (_cpu_ns(t) or 0) - ns for t, ns in start.items()}
        if sum(u > 0 for u in used.values()) >= n:
            break
    # the n busiest: one of the short-lived threads may have run a little during the probe too
    ran = sorted(sorted((t for t in used if used[t] > 0), key=lambda t: -used[t])[:n])
    if len(ran) != n:
        return {}
    out = {}
    for tid, core in zip(ran, allowed):
        try:
            os.sched_setaffinity(tid, {core})
        except OSError:  # the thread ended, or the affinity is not ours to set
            continue
        out[tid] = core
    return out


def _probe(workers: int):
    """A parallel loop that every CPU worker can take a share of: ``probe(k)`` runs for about k
    milliseconds on this project's machine."""
    import taichi as ti

    out = ti.field(ti.f32, shape=1024 * workers)
    rounds = ti.field(ti.i32, shape=())

    @ti.kernel
    def spin():
        for t in out:
            acc = 0.0
            for i in range(256 * rounds[None]):
                acc += ti.sin(ti.cast(i + t, ti.f32))
            out[t] = acc

    def probe(k: int) -> None:
        rounds[None] = k
        spin()

    return probe

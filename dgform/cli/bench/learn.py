"""``dgform bench learn``: training throughput (env steps per second) and where its wall time goes.

Each row trains one method for ``warmup`` + ``iterations`` PPO iterations on a preset at a batch size
B and times the measured iterations only (the warm-up pays kernel compilation and first-touch memory).
Wall time is split into ``sim, render, metrics, graph, learner, other`` by the task's and the learner's
own timing sections (``dgform.core.timing``); the shares add to 1. ``mb_per_env`` is the simulator state
each env adds (its share of the solver's fields), ``rss_mb`` the process's resident memory after the row.

``cpu_cores`` is the process's CPU time over the wall time (every thread: the solver's kernels run
on all cores, Python and NumPy on one), ``cores`` the same per section, and
``cpu_bound_env_steps_per_s`` the rate if the same CPU work kept all ``usable_cores`` busy all the
time: no scheduling of this work, overlapped or parallel, runs faster on this machine, only less work.
``pinned_workers`` is how many of Taichi's CPU worker threads ``init_taichi`` gave a core of their own.

``--baseline-commit C`` also trains ``dgform-il`` at B = 8 on ``quick`` with the code of commit C (a
temporary git worktree, the same Python) and with this checkout, each through ``dgform train`` in a
child process for the same number of env steps, alternating so both see the same load; the ratio of
their env steps per second after their first iteration (which pays the kernels' compilation or cache
loading, as a row's warm-up does) is ``speedup_vs_baseline``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dgform.cli.command import Command, CommandResult
from dgform.core.errors import InputError

SPLIT = ("sim", "render", "metrics", "graph", "learner")
ALL_METHODS = ("dgform-il", "dgform-i", "dgform", "ppo-he", "ppo-ho", "ppo-f", "diffskill")


def rss_mb() -> float:
    """This process's resident memory."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def solver_mb_per_env(env) -> float:
    """Simulator state per env: the bytes of the solver's batched Taichi fields (particles, grid, pin)
    divided by B. This is what grows with B; render and metric scratch are shared by the batch."""
    import taichi as ti

    size = {ti.f32: 4, ti.i32: 4, ti.f64: 8, ti.i64: 8, ti.u8: 1}
    total = 0
    for f in vars(env.solver).values():
        if isinstance(f, ti.Field):
            lanes = getattr(f, "n", 1) * (getattr(f, "m", 1) or 1)
            total += int(np.prod(f.shape)) * lanes * size[f.dtype]
    return total / env.n_envs / 2**20


def measure(method: str, preset: str, envs: int, iterations: int, warmup: int, episodes: int, arch: str,
            device: str) -> dict:
    """One row: env steps/s over the measured iterations and the shares of their wall time."""
    import taichi as ti
    import torch

    from dgform.learn.config import PPOConfig, TrainConfig
    from dgform.task.config import TaskConfig
    from dgform.learn.registry import policy_config
    from dgform.learn.train import train
    from dgform.core.timing import Stopwatch, measuring

    def sync() -> None:
        if arch == "cuda":
            ti.sync()
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    cfg = TrainConfig(algo=method, policy=policy_config(method), envs=envs, iterations=warmup + iterations, arch=arch, device=device, ppo=PPOConfig(episodes_per_update=episodes), task=TaskConfig(preset=preset))
    sw = Stopwatch(sync=sync if "cuda" in (arch, device[:4]) else None)
    marks: dict[str, float] = {}

    def on_metrics(row: dict) -> None:
        if row["iteration"] == warmup - 1:  # the measured iterations start now
            sw.clear()
            marks.update(t0=time.perf_counter(), cpu0=time.process_time(), steps0=row["env_steps"])

    with measuring(sw):
        if warmup == 0:
            marks.update(t0=time.perf_counter(), cpu0=time.process_time(), steps0=0)
        result = train(cfg, on_metrics=on_metrics)
    wall, cpu = time.perf_counter() - marks["t0"], time.process_time() - marks["cpu0"]
    steps = result.env_steps - marks["steps0"]
    n_cores = usable_cores()
    return {"method": method, "preset": preset, "envs": envs, "env_steps": steps, "wall_s": wall,
            "env_steps_per_s": steps / wall, "split": sw.shares(wall, SPLIT), "rss_mb": rss_mb(),
            "cpu_cores": cpu / wall, "cores": sw.cores(wall, cpu, SPLIT),
            "cpu_bound_env_steps_per_s": steps * n_cores / cpu}


def _train_rate(python: str, root: Path, steps_per_iteration: int, env_steps: int, out: Path) -> float:
    """Env steps/s of ``dgform train --algo dgform-il --envs 8 --preset quick`` with the code in ``root``."""
    iterations = max(2, round(env_steps / steps_per_iteration))
    module = "dgform.cli.main" if (root / "dgform" / "cli" / "main.py").exists() else "dgform.cli"  # older layout
    cmd = [python, "-m", module, "train", "--algo", "dgform-il", "--envs", "8", "--preset", "quick",
           "--iterations", str(iterations), "--out", str(out), "--json"]
    env = {**os.environ, "PYTHONPATH": str(root)}
    p = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise InputError(root, "dgform train", f"failed: {p.stderr.strip().splitlines()[-1:]}")
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if line.strip()]
    first, last = rows[0], rows[-1]  # the first iteration pays kernel loading and first-touch memory, as a row's warm-up
    return (last["env_steps"] - first["env_steps"]) / (last["wall_s"] - first["wall_s"])


def baseline_speedup(commit: str, env_steps: int, repeats: int) -> dict:
    """dgform-il, B = 8, quick: this checkout's training rate over commit ``commit``'s (same Python)."""
    here = _check_commit(commit)
    with tempfile.TemporaryDirectory(prefix="dgform-baseline-") as tmp:
        old = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(here), "worktree", "add", "--detach", str(old), commit], check=True,
                       capture_output=True)
        try:
            old_steps = _steps_per_iteration(old)
            new_steps = _steps_per_iteration(here)
            rates: dict[str, list[float]] = {"baseline": [], "current": []}
            for r in range(repeats):
                rates["baseline"].append(_train_rate(sys.executable, old, old_steps, env_steps, Path(tmp) / f"b{r}"))
                rates["current"].append(_train_rate(sys.executable, here, new_steps, env_steps, Path(tmp) / f"c{r}"))
        finally:
            subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(old)], capture_output=True)
    b, c = (float(np.median(rates[k])) for k in ("baseline", "current"))
    return {"commit": commit, "baseline_env_steps_per_s": b, "current_env_steps_per_s": c,
            "speedup_vs_baseline": c / b, "repeats": repeats}


def _check_commit(commit: str) -> Path:
    """This checkout's root, once ``commit`` is known to be one of its commits."""
    here = Path(__file__).resolve().parents[3]
    probe = subprocess.run(["git", "-C", str(here), "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        raise InputError("--baseline-commit", commit, "not a commit of this repository")
    return here


def _steps_per_iteration(root: Path) -> int:
    """Env steps one ``dgform train`` iteration takes at B = 8 on quick, with the code in ``root``."""
    code = ("import dataclasses as d; from dgform.learn.config import TrainConfig as T; c = T(envs=8);"
            "t = getattr(c, 'task', c); f = {x.name for x in d.fields(t)};"  # the task's fields, nested or (older) flat
            "h = 25 if t.horizon is None else t.horizon; k = t.horizons if 'horizons' in f else 1;"
            "e = c.ppo.episodes_per_update if hasattr(c.ppo, 'episodes_per_update') else 1; print(h * k * e * 8)")
    p = subprocess.run([sys.executable, "-c", code], cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                       capture_output=True, text=True, check=True)
    return int(p.stdout.strip())


@dataclass
class BenchLearn(Command):
    """Training env steps/s per method, preset and B, the split of wall time, memory per env."""

    methods: tuple[str, ...] = ALL_METHODS
    presets: tuple[Literal["quick", "paper"], ...] = ("quick",)
    envs: tuple[int, ...] = (8, 32)
    iterations: int = 1
    """PPO iterations measured per row, after ``warmup`` more."""
    warmup: int = 1
    episodes: int = 1
    """Episodes (of K short horizons) per PPO update."""
    arch: Literal["cpu", "cuda"] = "cpu"
    device: str = "cpu"
    """torch device of the learner."""
    baseline_commit: str | None = None
    """Also compare dgform-il training at B = 8 on quick against this commit's code."""
    baseline_steps: int = 4800
    """Env steps per baseline / current training run."""
    repeats: int = 1
    """Alternating baseline / current runs; the medians are compared."""

    def run(self) -> CommandResult:
        from dgform.learn.registry import POLICIES

        if self.iterations < 1 or self.warmup < 0 or self.episodes < 1 or self.repeats < 1:
            raise InputError("dgform bench learn", "--iterations/--warmup/--episodes/--repeats",
                             "need iterations, episodes, repeats >= 1 and warmup >= 0")
        if not self.envs or min(self.envs) < 1:
            raise InputError("dgform bench learn", "--envs", "need batch sizes >= 1")
        for m in self.methods:
            if m not in POLICIES:
                raise InputError("dgform bench learn", "--methods", f"unknown method {m!r}; one of {sorted(POLICIES)}")
        if self.baseline_commit:
            _check_commit(self.baseline_commit)
        from dgform.learn.checkpoint import sim_config
        from dgform.learn.config import TrainConfig
        from dgform.task.config import TaskConfig
        from dgform.core.runtime import pinned_workers
        from dgform.sim.env import DoughEnv

        rows = []
        for preset in self.presets:
            for b in self.envs:
                # the training below takes this env's solver from the pool
                sim = sim_config(TrainConfig(envs=b, arch=self.arch, task=TaskConfig(preset=preset)))
                per_env = solver_mb_per_env(DoughEnv(sim, b))
                for m in self.methods:
                    row = measure(m, preset, b, self.iterations, self.warmup, self.episodes, self.arch, self.device)
                    rows.append({**row, "mb_per_env": per_env})
        data = {"rows": rows, "arch": self.arch, "device": self.device, "load_avg": os.getloadavg()[0],
                "usable_cores": usable_cores(), "pinned_workers": len(pinned_workers()),
                "baseline": (baseline_speedup(self.baseline_commit, self.baseline_steps, self.repeats)
                             if self.baseline_commit else None)}
        lines = ["dgform bench learn (env steps/s; shares of wall time)"]
        for r in rows:
            split = " ".join(f"{k} {v:.2f}" for k, v in r["split"].items())
            lines.append(f"  {r['method']:<10} {r['preset']:<5} B={r['envs']:<3} {r['env_steps_per_s']:7.1f}/s  "
                         f"{split}  ({r['mb_per_env']:.1f} MB/env)")
            cores = " ".join(f"{k} {v:.1f}" for k, v in r["cores"].items())
            lines.append(f"  {'':<10} {r['cpu_cores']:.2f} of {data['usable_cores']} cores busy (per section: {cores});"
                         f" all cores busy: at most {r['cpu_bound_env_steps_per_s']:.1f}/s")
        if data["baseline"]:
            bl = data["baseline"]
            lines.append(f"  vs {bl['commit']}: {bl['current_env_steps_per_s']:.1f} vs {bl['baseline_env_steps_per_s']:.1f}"
                         f" env steps/s = {bl['speedup_vs_baseline']:.2f}x")
        lines.append(f"  load average {data['load_avg']:.2f}; Taichi CPU workers pinned to a core each: "
                     f"{data['pinned_workers']}")
        return CommandResult(data, "\n".join(lines))

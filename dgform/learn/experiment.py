"""Experiments: every (method, seed) trained as a resumable run, evaluated on the held-out splits, and
summarised as the paper's Table 2 and Fig. 4 (learning curves).

Runs are Ray tasks (a local Ray on this machine's cores by default; ``address`` joins a cluster),
one CPU each. Each task is a ``dgform train`` run directory ``OUT/runs/METHOD-sSEED`` followed by its
evaluation ``OUT/runs/METHOD-sSEED/eval.json``; both are skipped when already complete, so an
interrupted experiment continues where it stopped when the same command runs again.
Beside the trained methods the table holds each method's untrained policy (seed 0, iteration 0)
and the hand-written controllers (the scripted stroke, the graph-reading expert): the bars a learned
policy must clear.

``OUT/table.json``: method -> split -> metric -> {mean, std} over seeds (each seed's value is its
mean over the evaluation scenes). ``OUT/table.md`` the same as Markdown; ``OUT/curves.png`` the
training metrics against env steps, mean and std band over seeds per method.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from dgform.core import atomic
from dgform.core.errors import Cancelled, InputError, require
from dgform.learn.config import DaggerConfig, TrainConfig
from dgform.learn.evaluate import HAND_WRITTEN, REPORT_KEYS
from dgform.task.planners.registry import METHODS as PLANNERS
from dgform.task.planners.registry import make_planner
from dgform.task.splits import SPLITS, Split
from dgform.learn.registry import POLICIES
from dgform.core.progress import Progress, silent

EVAL_FILE = "eval.json"
PLANNER_KIND = "planner:"
UNTRAINED = "untrained"
CURVE_KEYS = ("reward", "shape_iou", "normalized_iou", "binary_iou", "loss_imi", "alpha")
TEACHER = "+planner"
"""Suffix of a method taught by the privileged planner (``dgform-il+planner``): its imitation term reads
the planner's demonstrations (``teacher_demos``) and DAgger labels (``teacher.labels_per_update``);
the method without the suffix reads ``train.demos`` and is never labelled by the planner."""
COST_KEYS = ("env_steps", "planner_sim_steps")
"""A run's two costs, reported apart: the learner's env steps and the planner's simulator steps."""


def base_method(method: str) -> str:
    """The policy a method name trains (``dgform-il+planner`` -> ``dgform-il``)."""
    return method.removesuffix(TEACHER)


@dataclass(frozen=True)
class ExperimentConfig:
    methods: tuple[str, ...] = ("dgform-il+planner", "dgform-il", "dgform-i", "dgform", "ppo-he", "ppo-ho", "ppo-f",
                                "diffskill")
    seeds: int = 3
    steps: int = 30_000
    """Env steps per run (rounded up to whole PPO updates)."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """The template every run starts from (algo and seed are set per run)."""
    splits: tuple[Split, ...] = SPLITS
    scenes: int = 8
    """Held-out scenes per split."""
    address: str | None = None
    """Ray cluster to join; None = a local Ray on this machine's cores."""
    rollouts: tuple[int, ...] = (2, 10)
    """Episode lengths K the table reports side by side, from one episode of the longest: the training
    episode's and the deployment's ("within 10 rollouts")."""
    planners: tuple[str, ...] = ()
    """Planners with the simulator's true state (``dgform.task.planners``: privileged) as rows beside
    the learned methods; their simulator steps are reported apart from the learners' env steps."""
    teacher_demos: str = "demos/planner"
    """The planner's demonstrations (``dgform demos record --demonstrator planner``), read by the
    ``+planner`` methods."""
    teacher: DaggerConfig = field(default_factory=lambda: DaggerConfig(labels_per_update=16))
    """DAgger of the ``+planner`` methods: visited states labelled by the planner per update."""

    def __post_init__(self) -> None:
        o = "ExperimentConfig"
        require(len(self.methods) > 0, o, "methods", "name at least one method")
        for m in self.methods:
            require(base_method(m) in POLICIES, o, "methods",
                    f"unknown method {m!r}; expected some of {sorted(POLICIES)}, or an imitation method + {TEACHER!r}")
            require(not m.endswith(TEACHER) or POLICIES[base_method(m)].imitation != "off", o, "methods",
                    f"{m!r}: only a method with demonstration guidance learns from the planner")
        require(self.seeds >= 1 and self.steps >= 1 and self.scenes >= 1, o, "seeds/steps/scenes", "must be >= 1")
        for s in self.splits:
            require(s in SPLITS, o, "splits", f"unknown split {s!r}; expected some of {SPLITS}")
        require(len(self.rollouts) > 0 and all(isinstance(k, int) and k >= 1 for k in self.rollouts), o, "rollouts",
                f"must be episode lengths >= 1, got {self.rollouts}")
        for p in self.planners:
            require(p in PLANNERS, o, "planners", f"unknown planner {p!r}; expected some of {PLANNERS}")

    def run_config(self, method: str, seed: int) -> TrainConfig:
        t = self.train
        per_update = t.envs * t.task.sim_horizon(_preset_horizon(t.task.preset)) * t.task.horizons * t.ppo.episodes_per_update
        taught = method.endswith(TEACHER)
        return dataclasses.replace(t, algo=base_method(method), seed=seed, policy=None,
                                   demos=self.teacher_demos if taught else t.demos,
                                   dagger=self.teacher if taught else DaggerConfig(),
                                   iterations=max(1, math.ceil(self.steps / per_update)))


def _preset_horizon(preset: str) -> int:
    from dgform.sim.config import SimConfig

    return SimConfig.preset(preset).horizon


@dataclass(frozen=True)
class RunSpec:
    """One unit of work: a trained run, an untrained policy, or a hand-written controller."""

    kind: str  # "train" | UNTRAINED | one of HAND_WRITTEN | PLANNER_KIND + a planner's name
    method: str
    seed: int
    folder: str
    config: dict


def _specs(cfg: ExperimentConfig, out: Path) -> list[RunSpec]:
    specs = []
    for m in cfg.methods:
        for s in range(cfg.seeds):
            rc = cfg.run_config(m, s).to_dict()
            specs.append(RunSpec("train", m, s, str(out / "runs" / f"{m}-s{s}"), rc))
            if s == 0:  # an untrained policy acts by its initial means (about zero): one seed says it
                specs.append(RunSpec(UNTRAINED, m, s, str(out / UNTRAINED / f"{m}-s{s}"), rc))
    for name in HAND_WRITTEN:
        specs.append(RunSpec(name, name, 0, str(out / name), cfg.run_config(cfg.methods[0], 0).to_dict()))
    for name in cfg.planners:
        specs.append(RunSpec(PLANNER_KIND + name, name, 0, str(out / "planners" / name),
                             cfg.run_config(cfg.methods[0], 0).to_dict()))
    return specs


def _shaping(config: dict, iterations: bool = True) -> dict:
    """The settings that shape a run's result (as JSON, which has no tuples): a method without
    demonstration guidance reads neither the imitation settings nor the demonstrations, so changing
    those does not make its finished run stale. Without ``iterations``: what a resumed run must share
    with the run it continues (more steps continue it)."""
    c = json.loads(json.dumps(TrainConfig.from_stored(config).to_dict()))  # a config.json written before TaskConfig too
    if POLICIES[c["algo"]].imitation == "off":
        c.pop("imitation", None), c.pop("demos", None)
    if not c.get("dagger", {}).get("labels_per_update"):  # no teacher: its settings are never read
        c.pop("dagger", None)
    if not iterations:
        c.pop("iterations", None)
    return c


def _refuse_changed_runs(specs: list[RunSpec]) -> None:
    """A run folder trained with other settings is not continued under new ones (that would mix two
    configurations in one run): the experiment stops before any work, naming the folder and the
    settings that differ."""
    for spec in specs:
        cfg_file = Path(spec.folder) / "config.json"
        if spec.kind != "train" or not cfg_file.exists():
            continue
        before, now = _shaping(json.loads(cfg_file.read_text()), False), _shaping(spec.config, False)
        if before != now:
            changed = sorted(k for k in before.keys() | now.keys() if before.get(k) != now.get(k))
            raise InputError(cfg_file, ", ".join(changed), "this run was trained with other settings; use another "
                             "--out, or remove the run folder to retrain it")


def execute(spec: RunSpec, splits: tuple[str, ...], scenes: int, rollouts: tuple[int, ...] = (2, 10),
            threads: int = 1) -> dict:
    """Train (resuming) and evaluate one spec; returns its evaluation (split -> metric -> {mean, std},
    and ``at_k``: K -> metric -> {mean, std} for every K of ``rollouts``).

    Runs in a Ray worker (or in-process): initialises Taichi itself, on ``threads`` CPU threads."""
    from dgform.learn.checkpoint import Policy, build_agent, load_policy
    from dgform.learn.evaluate import evaluate_policy
    from dgform.learn.train import CHECKPOINT, train
    from dgform.core.runtime import init_taichi

    import torch

    cfg = TrainConfig.from_dict(spec.config)
    init_taichi(cfg.arch, threads=threads)
    folder = Path(spec.folder)
    done = folder / EVAL_FILE
    if done.exists():
        cached = json.loads(done.read_text())
        same_config = "config" in cached and _shaping(cached["config"]) == _shaping(spec.config)
        if (same_config and cached.get("splits") == list(splits) and cached.get("scenes") == scenes
                and cached.get("rollouts") == list(rollouts)):
            return cached["results"]
    if spec.kind == "train":
        have = (folder / CHECKPOINT).exists()
        train(cfg, out=folder, resume=have)
        policy: Any = load_policy(folder / CHECKPOINT)
    elif spec.kind == UNTRAINED:
        torch.manual_seed(cfg.seed)
        agent = build_agent(cfg)
        agent.eval()
        policy = Policy(agent, cfg, {"iteration": 0}, folder)
    elif spec.kind.startswith(PLANNER_KIND):
        policy = make_planner(spec.method)
    else:
        policy = spec.kind
    results = evaluate_policy(policy, tuple(splits), scenes, rollouts=max(rollouts), seed=0, cfg=cfg,
                              report_at=tuple(rollouts))
    if spec.kind.startswith(PLANNER_KIND):
        for split in splits:  # the planner's own cost: simulator steps of the candidates it tried
            results[split]["planner_sim_steps"] = {"mean": float(policy.cost.sim_steps), "std": 0.0}
    elif spec.kind == "train":  # the learner's env steps and its teacher's simulator steps, apart
        last = json.loads((folder / "metrics.jsonl").read_text().splitlines()[-1])
        for split in splits:
            for key in COST_KEYS:
                results[split][key] = {"mean": float(last.get(key) or 0), "std": 0.0}
    folder.mkdir(parents=True, exist_ok=True)
    atomic.write_json(done, {"config": spec.config, "splits": list(splits), "scenes": scenes,
                             "rollouts": list(rollouts), "results": results})
    return results


def _label(spec: RunSpec) -> str:
    if spec.kind.startswith(PLANNER_KIND):
        return f"{spec.method} planner (privileged)"
    return f"{spec.method} ({UNTRAINED})" if spec.kind == UNTRAINED else spec.method


def _over_seeds(runs: list[dict], keys) -> dict:
    """metric -> {mean, std, n} over runs (each a metric -> {mean, std} over its scenes)."""
    return {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)}
            for k in keys if (v := [r[k]["mean"] for r in runs if k in r])}


def table_from(results: list[tuple[RunSpec, dict]], splits: tuple[str, ...]) -> dict:
    """method -> split -> metric -> {mean, std, n} over seeds of each seed's scene mean, at the longest
    episode, and ``at_k`` -> K -> the same after K rollouts."""
    by_label: dict[str, list[dict]] = {}
    for spec, res in results:
        by_label.setdefault(_label(spec), []).append(res)
    table: dict = {}
    for label, runs in by_label.items():
        table[label] = {}
        for split in splits:
            table[label][split] = _over_seeds([r[split] for r in runs], REPORT_KEYS + COST_KEYS)
            ks = runs[0][split].get("at_k", {})
            table[label][split]["at_k"] = {k: _over_seeds([r[split]["at_k"][k] for r in runs], REPORT_KEYS)
                                           for k in ks}
    return table


MARKDOWN_COLUMNS = ("shape_iou", "normalized_iou", "footprint_iou", "binary_iou_grid", "reward")
"""The table's metrics, each at every K (mean ± std over seeds)."""


def table_markdown(table: dict, splits: tuple[str, ...], title: str) -> str:
    lines = [f"# {title}", "", "shape_iou: volumetric IoU with the goal solid (1 = the goal's shape); normalized_iou: "
             "(IoU_K - IoU_0) / (IoU* - IoU_0); binary_iou_grid: the solver-grid occupancy IoU reported before. "
             "Planners see the simulator's true state (privileged).", ""]
    for split in splits:
        ks = sorted({k for per_split in table.values() for k in per_split[split].get("at_k", {})}, key=int)
        cols = [(c, k) for c in MARKDOWN_COLUMNS for k in ks]
        lines += [f"## split: {split}", "", "| method | " + " | ".join(f"{c} K={k}" for c, k in cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for label, per_split in table.items():
            at = per_split[split].get("at_k", {})
            cells = [f"{at[k][c]['mean']:.3f} ± {at[k][c]['std']:.2g}" if k in at and c in at[k] else "-"
                     for c, k in cols]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_curves(run_folders: dict[str, list[Path]], path: Path) -> Path:
    """Fig. 4-style curves: each metric against env steps, mean and std band over seeds per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    for method, folders in run_folders.items():
        rows = [[json.loads(line) for line in (f / "metrics.jsonl").read_text().splitlines() if line.strip()]
                for f in folders if (f / "metrics.jsonl").exists()]
        rows = [r for r in rows if r]
        if not rows:
            continue
        n = min(len(r) for r in rows)
        steps = np.array([r["env_steps"] for r in rows[0][:n]])
        for ax, key in zip(axes.flat, CURVE_KEYS):
            vals = np.array([[np.nan if row.get(key) is None else row[key] for row in r[:n]] for r in rows], float)
            if np.isnan(vals).all():
                continue
            mean, std = np.nanmean(vals, axis=0), np.nanstd(vals, axis=0)
            ax.plot(steps, mean, label=method)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    for ax, key in zip(axes.flat, CURVE_KEYS):
        ax.set_title(key)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return path


def run_experiment(cfg: ExperimentConfig, out: str | Path, progress: Progress | None = None,
                   use_ray: bool = True) -> dict:
    """Run (or continue) an experiment in ``out``; returns the ``dgform experiment --json`` object."""
    progress = progress or silent()
    out = Path(out)
    t0 = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(out, "", f"cannot create the experiment folder ({e.strerror})") from None
    atomic.write_json(out / "experiment.json", {"methods": list(cfg.methods), "seeds": cfg.seeds, "steps": cfg.steps,
                                                "splits": list(cfg.splits), "scenes": cfg.scenes,
                                                "rollouts": list(cfg.rollouts), "planners": list(cfg.planners),
                                                "teacher_demos": cfg.teacher_demos,
                                                "teacher": dataclasses.asdict(cfg.teacher),
                                                "train": cfg.train.to_dict()})
    specs = _specs(cfg, out)
    _refuse_changed_runs(specs)
    results = _run_all(specs, cfg, progress) if use_ray else [
        (s, execute(s, cfg.splits, cfg.scenes, cfg.rollouts)) for s in _progressing(specs, progress)]
    table = table_from(results, cfg.splits)
    atomic.write_json(out / "table.json", table)
    title = (f"{', '.join(cfg.methods)}: {cfg.seeds} seeds x {cfg.steps} env steps, preset {cfg.train.task.preset}, "
             f"{cfg.scenes} held-out scenes per split")
    atomic.write_text(out / "table.md", table_markdown(table, cfg.splits, title))
    folders: dict[str, list[Path]] = {}
    for s in specs:
        if s.kind == "train":
            folders.setdefault(_label(s), []).append(Path(s.folder))
    plot = plot_curves(folders, out / "curves.png")
    steps = [json.loads((Path(s.folder) / "metrics.jsonl").read_text().splitlines()[-1])["env_steps"]
             for s in specs if s.kind == "train"]
    return {"table": table, "runs": [s.folder for s in specs if s.kind == "train"], "plot": str(plot),
            "wall_s": time.perf_counter() - t0, "env_steps_per_run": int(max(steps))}


def experiment_progress(stream: TextIO | None = None) -> Progress:
    """The CLI's progress for an experiment (stream: stderr, so stdout stays JSON): on a terminal a
    tqdm bar redrawn in place; otherwise (a log file, CI) one line per change of state, never the
    same line again while runs are in flight."""
    stream = stream if stream is not None else sys.stderr
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm import tqdm

        bar = tqdm(total=100, file=stream, dynamic_ncols=True, leave=True,
                   bar_format="{percentage:5.1f}%|{bar}| {desc} [{elapsed}<{remaining}]")

        def draw(fraction: float, message: str) -> None:
            bar.n = round(100 * fraction, 1)
            bar.set_description_str(message, refresh=False)
            bar.refresh()
            if fraction >= 1.0:
                bar.close()

        return Progress(draw)
    last: list[tuple[float, str] | None] = [None]

    def line(fraction: float, message: str) -> None:
        if (fraction, message) != last[0]:
            last[0] = (fraction, message)
            print(f"[{fraction * 100:5.1f}%] {message}", file=stream, flush=True)

    return Progress(line)


def _progressing(specs, progress: Progress):
    for i, s in enumerate(specs):
        progress.update(i, len(specs), f"{_label(s)} seed {s.seed}")
        yield s
    progress.update(len(specs), len(specs), f"{len(specs)}/{len(specs)} runs done")


def _run_all(specs: list[RunSpec], cfg: ExperimentConfig, progress: Progress) -> list[tuple[RunSpec, dict]]:
    """Every spec as a Ray task of one CPU; results in spec order. Cancelling cancels what is in flight."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=cfg.address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(execute)
        refs = {task.remote(s, cfg.splits, cfg.scenes, cfg.rollouts): s for s in specs}
        pending, done, shown = list(refs), {}, None
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for r in ready:
                try:
                    done[r] = ray.get(r)
                except ray.exceptions.RayTaskError as e:  # a user error inside a run stays one
                    if isinstance(e.cause, InputError):
                        raise e.cause from None
                    raise
            try:  # report a change once; in between only check for a cancel (every second)
                if shown != len(done):
                    shown = len(done)
                    progress.update(len(done), len(refs), f"{len(done)}/{len(refs)} runs done")
                elif progress.cancelled:
                    raise Cancelled("experiment cancelled")
            except BaseException:
                for r in pending:
                    ray.cancel(r, force=True)
                raise
        return [(refs[r], done[r]) for r in refs]
    finally:
        if started_here:
            ray.shutdown()

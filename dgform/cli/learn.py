"""CLI: ``dgform train``, ``dgform eval`` and ``dgform infer`` (thin wrappers over train/evaluate)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.learn.config import ImitationConfig, PPOConfig, TrainConfig
from dgform.task.config import TaskConfig
from dgform.task.splits import Split
from dgform.core.npio import read_json
from dgform.core.progress import stderr_progress


DEFAULT_DEMOS = "demos/expert"
"""The demonstrations imitation uses unless told: the graph-reading expert's, with which DGform-il
learns fastest (docs/results/); the sample captures (``demos``) put it behind PPO-He."""


def read_train_config(path: Path) -> TrainConfig:
    data = read_json(path, "a JSON training config")
    if not isinstance(data, dict):
        raise InputError(path, "", "expected a JSON object")
    return TrainConfig.from_dict(data, str(path))


@dataclass
class Train(Command):
    """Train DGform (or a baseline) in the simulator; writes config.json, metrics.jsonl, checkpoint.pt.

    Every field of the training config is an option (``--ppo.learning-rate``, ``--goals.disc-radius-m``,
    ...); ``--algo`` takes any registered policy (``dgform.learn.registry.POLICIES``)."""

    config: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=TrainConfig)
    config_file: Path | None = None
    """A training config as JSON (what a run folder's config.json holds; the app hands its child
    process one): used instead of the options above."""
    out: Path = Path("runs/dgform")
    resume: bool = False
    """Continue the run in --out from its checkpoint."""

    def run(self) -> CommandResult:
        from dgform.learn.checkpoint import check_resume, read_checkpoint
        from dgform.learn.train import CHECKPOINT, train

        cfg = self.config if self.config_file is None else read_train_config(self.config_file)
        if cfg.policy.imitation != "off" and cfg.demos is None:
            cfg = dataclasses.replace(cfg, demos=DEFAULT_DEMOS)
        ckpt = self.out / CHECKPOINT
        if self.resume and ckpt.is_file():  # all of it checked before train rewrites config.json
            check_resume(read_checkpoint(ckpt), ckpt, cfg)
        r = train(cfg, stderr_progress(), out=self.out, resume=self.resume)
        data = {"algo": r.algo, "iterations": r.iterations, "env_steps": r.env_steps, "wall_s": r.wall_s,
                "final_reward": r.final_reward, "final_iou": r.final_iou, "final_binary_iou": r.final_binary_iou,
                "alpha": r.alpha, "checkpoint": r.checkpoint}
        return CommandResult(data, summary_lines(f"dgform train ({r.algo}, {cfg.task.preset})", data))


@dataclass
class Eval(Command):
    """Table 2 metrics of a checkpoint on held-out scenes (mean and std over scenes).

    Splits change one thing from a reference setup: ``initial`` random initial shapes, ``camera``
    random camera poses, ``goal`` held-out goals, ``all`` everything at once."""

    checkpoint: Path = Path("demos/checkpoints/dgform-il-quick.pt")
    split: Split = "all"
    scenes: int = 8
    rollouts: int | None = None
    """Short horizons per scene (the pin is reset after each); default: the K the policy trained with."""
    seed: int = 0
    goal: str | None = None
    """One goal for every scene: ``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]`` (m, degrees)."""
    report_at: tuple[int, ...] = ()
    """Also report the metrics after these numbers of rollouts (``at_k``), from the same episodes,
    e.g. ``--rollouts 10 --report-at 2 10``: the training episode's length beside the deployment's."""
    closed_loop: bool = False
    """A model-based policy (DGform) observes and acts at every step instead of executing the horizon
    its dynamics imagined from the first observation."""

    def run(self) -> CommandResult:
        from dgform.learn.checkpoint import load_policy
        from dgform.learn.evaluate import evaluate_split

        policy = load_policy(self.checkpoint)
        data = evaluate_split(policy, self.split, self.scenes, self.rollouts, self.seed, self.goal,
                              progress=stderr_progress(), report_at=self.report_at, closed_loop=self.closed_loop)
        lines = [f"dgform eval ({data['algo']}, split {self.split}, {self.scenes} scenes x {data['rollouts']} rollouts)"]
        lines += [f"  {k}: {v['mean']:.4g} +- {v['std']:.3g}" for k, v in data.items() if isinstance(v, dict)
                  and "mean" in v]
        for k, at in data.get("at_k", {}).items():
            lines.append(f"  after {k} rollouts: shape IoU {at['shape_iou']['mean']:.3f}, normalised "
                         f"{at['normalized_iou']['mean']:.3f}, footprint {at['footprint_iou']['mean']:.3f}")
        return CommandResult(data, "\n".join(lines))


@dataclass
class Infer(Command):
    """The deployment loop in the simulator: observe -> H waypoints -> execute -> reset pin, K times."""

    checkpoint: Path = Path("demos/checkpoints/dgform-il-quick.pt")
    goal: str = "disc:0.23"
    """``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]`` (m, degrees)."""
    rollouts: int = 5
    """The paper's real-robot experiment uses 5 rollouts."""
    seed: int = 0
    split: Literal["train", "test"] = "test"
    """Scene seed set of the initial dough (``--scene random``)."""
    scene: Literal["random", "reference"] = "random"
    """``random``: the split's scene ``--seed`` (a random shape, size and pose); ``reference``: the
    preset's reference box, the scene the app opens on (with ``--goal disc:0.23`` and ``--rollouts 10``:
    the app's default inference)."""
    out: Path | None = None
    """Write the waypoints [K,H,2,7] here (.npy) for ``dgform plan``."""
    record: Path | None = None
    """Write a rerun recording (.rrd) of the rollouts here: simulated vs predicted graphs, pin, metrics."""

    def run(self) -> CommandResult:
        import numpy as np

        from dgform.core import atomic
        from dgform.learn.checkpoint import load_policy, sim_config
        from dgform.learn.evaluate import run_inference
        from dgform.sim.env import DoughEnv
        from dgform.sim.initial_dough import scene_seeds
        from dgform.task.goal_distribution import parse_goal

        if self.out is not None and self.out.suffix != ".npy":
            raise InputError(self.out, "", "waypoints are written as .npy; give a path ending in .npy")
        if self.record is not None and self.record.suffix != ".rrd":
            raise InputError(self.record, "", "recordings are rerun .rrd files; give a path ending in .rrd")
        policy = load_policy(self.checkpoint)
        sim = sim_config(policy.cfg, random_scenes=self.scene == "random")
        goal = parse_goal(self.goal)
        env = DoughEnv(sim, 1, seed=self.seed)
        if self.scene == "random":
            env.reset(seeds=scene_seeds(self.split, 1, start=self.seed))
        res = run_inference(policy, env, goal, self.rollouts, stderr_progress())
        wp = res.waypoints
        if self.out is not None:
            with atomic.atomic_path(self.out) as tmp, open(tmp, "wb") as f:
                np.save(f, wp)
        if self.record is not None:
            from dgform.graph.rerun_log import record_inference

            record_inference(res, self.record)
        last = res.rollouts[-1].metrics
        data = {"algo": policy.algo, "scene": self.scene, "rollouts": len(res.rollouts), "waypoints_shape": list(wp.shape),
                "reward": last["reward"], "binary_iou": last["binary_iou"], "shape_iou": last["shape_iou"],
                "normalized_iou": last["normalized_iou"], "footprint_iou": last["footprint_iou"],
                "prediction_error_m": res.prediction_error_m,
                "per_rollout": [r.metrics for r in res.rollouts],
                "waypoints": str(self.out) if self.out is not None else None,
                "recording": str(self.record) if self.record is not None else None}
        keys = ["algo", "rollouts", "waypoints_shape", "reward", "shape_iou", "normalized_iou", "footprint_iou",
                "binary_iou", "prediction_error_m", "waypoints",
                "recording"]
        return CommandResult(data, summary_lines(f"dgform infer ({policy.algo})", data, keys))


@dataclass
class Experiment(Command):
    """Every method x seed as a resumable training run (Ray tasks), evaluated on the held-out splits;
    writes table.json, table.md (the paper's Table 2) and curves.png (Fig. 4). Re-running the same
    command continues an interrupted experiment."""

    methods: tuple[str, ...] = ("dgform-il+planner", "dgform-il", "dgform-i", "dgform", "ppo-he", "ppo-ho", "ppo-f",
                                "diffskill")
    """Methods of ``dgform.learn.registry``; ``METHOD+planner``: taught by the privileged planner."""
    seeds: int = 3
    steps: int = 30_000
    """Env steps per run."""
    preset: Literal["quick", "paper"] = "quick"
    envs: int = 16
    scenes: int = 8
    """Held-out scenes per split."""
    splits: tuple[Split, ...] = ("initial", "camera", "goal", "all")
    demos: Path = Path(DEFAULT_DEMOS)
    address: str | None = None
    """Ray cluster address; default: a local Ray on this machine's cores."""
    rollouts: tuple[int, ...] = (2, 10)
    """Episode lengths K reported side by side (one episode of the longest)."""
    train_horizons: int = 2
    """Short horizons per training episode (the pin reset after each): longer episodes let a policy
    meet the nearly rolled doughs of the deployment's later rollouts."""
    episodes_per_update: int = 3
    """Training episodes per PPO update in every env (keep ``train_horizons`` x this fixed to keep
    the update's size)."""
    planners: tuple[str, ...] = ()
    """Planners with the simulator's true state as rows (privileged): ``cem``, ``adam``."""
    teacher_demos: Path = Path("demos/planner")
    """The planner's demonstrations, read by the methods named ``METHOD+planner`` (``dgform-il+planner``)."""
    labels_per_update: int = 16
    """DAgger of the ``+planner`` methods: visited states labelled by the privileged planner per update
    (0: the planner's demonstrations only)."""
    tau_fraction: float = ImitationConfig.tau_fraction
    """The imitation methods' threshold: the demonstrations' NLL once the policy's error on them is
    this fraction of the untrained policy's (lower: alpha keeps the demonstrator's pull longer)."""
    out: Path = Path("exp/quick")

    def config(self) -> "ExperimentConfig":
        """The experiment these options describe (every run's config is derived from it)."""
        from dgform.learn.config import DaggerConfig
        from dgform.learn.experiment import ExperimentConfig

        for name in ("train_horizons", "episodes_per_update"):
            if getattr(self, name) < 1:
                raise InputError("dgform experiment", f"--{name.replace('_', '-')}", f"must be >= 1, got {getattr(self, name)}")
        if not 0 < self.tau_fraction < 1:
            raise InputError("dgform experiment", "--tau-fraction", f"must lie in (0, 1), got {self.tau_fraction}")
        train = TrainConfig(envs=self.envs, demos=str(self.demos),
                            task=TaskConfig(preset=self.preset, horizons=self.train_horizons),
                            ppo=PPOConfig(episodes_per_update=self.episodes_per_update),
                            imitation=ImitationConfig(tau_fraction=self.tau_fraction))
        return ExperimentConfig(methods=self.methods, seeds=self.seeds, steps=self.steps, train=train,
                                splits=self.splits, scenes=self.scenes, address=self.address,
                                rollouts=self.rollouts, planners=self.planners, teacher_demos=str(self.teacher_demos),
                                teacher=DaggerConfig(labels_per_update=self.labels_per_update))

    def run(self) -> CommandResult:
        from dgform.learn.experiment import experiment_progress, run_experiment

        data = run_experiment(self.config(), self.out, experiment_progress())
        lines = [f"dgform experiment -> {self.out} ({data['wall_s']:.0f} s, {data['env_steps_per_run']} env steps per run)"]
        for method, per_split in data["table"].items():
            row = per_split[self.splits[-1]]
            lines.append(f"  {method:28s} shape IoU {row['shape_iou']['mean']:.3f} +- {row['shape_iou']['std']:.3f}"
                         f"  reward {row['reward']['mean']:.3g}  ({self.splits[-1]})")
        lines.append(f"  table: {self.out / 'table.md'}  plot: {data['plot']}")
        return CommandResult(data, "\n".join(lines))

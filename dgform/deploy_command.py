"""CLI: ``dgform deploy`` (the robot experiment's closed loop, ``dgform.deploy``) and ``dgform demos record``
(a teleoperated demonstration, ``dgform.teleop``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dgform.command import Command, CommandResult, summary_lines
from dgform.deploy_config import DeployConfig
from dgform.errors import InputError

DEPLOY_KEYS = ["rollouts", "iou_per_rollout", "binary_iou_per_rollout", "plan_ms_per_rollout",
               "tracking_rms_mm_per_rollout", "relative_model", "out"]


@dataclass
class Deploy(Command):
    """Frame -> graph -> policy (H waypoints) -> Bi-RP + LQT -> CURI in MuJoCo -> next frame, K times."""

    checkpoint: Path = Path("demos/checkpoints/dgform-il-quick.pt")
    goal: str = "disc:0.23"
    """``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]`` (m, degrees)."""
    source: str = "sim"
    """``sim`` (CURI's head camera on the simulated dough, which CURI's motion rolls), or a ZED recording:
    a capture folder (with zed/ and camera_calib.json), a rosbag2 folder, an .mcap file or a frame folder."""
    camera_calib: Path | None = None
    """Calibration of a recording (JSON with T_board_camera); default: camera_calib.json beside it."""
    rollouts: int = DeployConfig.rollouts
    points: int = DeployConfig.points
    """1 kHz plan points per rollout (the paper: 50 waypoints -> 10,000)."""
    frame_stride: int = DeployConfig.frame_stride
    """Recordings: rollout k observes frame k * frame_stride."""
    demos: Path | None = Path("demos")
    """Fit Bi-RP's relative motion on the demonstration datasets in this folder (as ``dgform plan
    --demos`` and the app do; a folder without any is an error); ``None``: the rigid pin."""
    seed: int = 0
    """Sim: test-scene seed of the initial dough."""
    out: Path = Path("runs/deploy")

    def run(self) -> CommandResult:
        from dgform.demo_planning import relative_model_from_demos
        from dgform.deploy import RecordedFrames, run_deployment
        from dgform.learn.checkpoint import load_policy, sim_config
        from dgform.progress import stderr_progress
        from dgform.task.goal_distribution import parse_goal
        from dgform.task.world import goal_graph

        cfg = DeployConfig(rollouts=self.rollouts, points=self.points, frame_stride=self.frame_stride)
        policy = load_policy(self.checkpoint)
        goal = parse_goal(self.goal)
        sim = sim_config(policy.cfg, random_scenes=True)
        if self.source == "sim":
            frames = sim_frames(sim, goal, self.seed, cfg)
        else:
            frames = RecordedFrames(self.source, self.camera_calib, sim.pin, goal_graph(goal, sim)[1],
                                    cfg.frame_stride)
        demonstrated = relative_model_from_demos(self.demos) if self.demos is not None else None
        model, name = (demonstrated.model, demonstrated.name) if demonstrated else (None, "rigid pin")
        res = run_deployment(policy, frames, cfg, self.out, model, name, None if self.json else stderr_progress())
        rs = res.rollouts
        data = {"rollouts": len(rs),
                "iou_per_rollout": [r.metrics["iou"] for r in rs],
                "binary_iou_per_rollout": [r.metrics["binary_iou"] for r in rs],
                "plan_ms_per_rollout": [r.plan.stats["solve_ms"] for r in rs],
                "tracking_rms_mm_per_rollout": [r.tracking.stats["tracking_rms_mm"] for r in rs],
                "relative_model": res.relative_model, "out": str(self.out), "files": res.files}
        return CommandResult(data, summary_lines(f"dgform deploy ({policy.algo}, source {self.source})", data,
                                                 DEPLOY_KEYS))


def sim_frames(sim, goal, seed: int, cfg):
    """A single-env simulator on test scene ``seed``, seen by CURI's head camera at its home posture."""
    from dgform.deploy import SimFrames
    from dgform.robot.curi import CuriScene
    from dgform.sim.env import DoughEnv
    from dgform.sim.initial_dough import scene_seeds

    env = DoughEnv(sim, 1)
    env.reset(seeds=scene_seeds("test", 1, start=seed))
    return SimFrames(env, goal, CuriScene().head_camera(cfg.camera_width, cfg.camera_height))


@dataclass
class DemosRecord(Command):
    """Record a teleoperated demonstration headless: a script of handle targets drives the simulated pin
    (as the app's Record toggle does), written as ``OUT.mcap`` in the imported captures' format."""

    out: Path = field(kw_only=True)
    """Dataset path without suffix: writes OUT.mcap and OUT.curation.json."""
    script: Path | None = None
    """Handle targets per step: .npy [T, 2, 3], or JSON {"steps": [[[x, y, z], [x, y, z]] | "reset", ...]}."""
    scripted_goal: str | None = None
    """Instead of a script: the task's scripted stroke toward this goal (``disc:R[:X:Y]`` or
    ``ellipse:A:B:YAW_DEG[:X:Y]``) for ``--horizons`` short horizons, a pin reset after each."""
    demonstrator: str = "stroke"
    """Who rolls toward ``--scripted-goal``: ``stroke`` (the task's scripted stroke, clocked by its step
    index), ``expert`` (decides from the observed graphs alone, so imitation can learn it) or
    ``planner`` (the sampling planner with the simulator's true state: privileged, simulation only)."""
    horizons: int = 2
    preset: str = "paper"
    seed: int = 0
    """Scene seed of the initial dough (training scenes)."""
    batch: int = 0
    """With ``--demonstrator planner`` and no ``--scripted-goal``: record this many training scenes
    (random initial shapes, seeds ``seed`` on) toward training goals, planned in one batch, as the
    datasets ``OUT/planner_SEED`` (a folder ``dgform train --demos`` reads)."""
    candidates: int = 16
    """planner: candidates per scene and round."""
    overwrite: bool = False

    def _check(self) -> None:
        from dgform.task.baselines import DEMONSTRATORS

        name = "dgform demos record"
        names = (*DEMONSTRATORS, "planner")
        if self.demonstrator not in names:
            raise InputError(name, "--demonstrator", f"must be one of {names}, got {self.demonstrator!r}")
        if self.batch:
            if self.demonstrator != "planner" or self.script is not None or self.scripted_goal is not None:
                raise InputError(name, "--batch", "records the planner toward training goals: use it with "
                                 "--demonstrator planner and neither --script nor --scripted-goal")
            if self.batch < 1:
                raise InputError(name, "--batch", f"must be >= 1, got {self.batch}")
        elif (self.script is None) == (self.scripted_goal is None):
            raise InputError(name, "--script/--scripted-goal", "give exactly one of them")
        if self.script is not None and self.demonstrator != "stroke":
            raise InputError(name, "--demonstrator", "applies to --scripted-goal, not to --script")
        if self.horizons < 1 or self.candidates < 1:
            raise InputError(name, "--horizons/--candidates", f"must be >= 1, got {self.horizons}/{self.candidates}")

    def run(self) -> CommandResult:
        from dgform.sim.config import SimConfig
        from dgform.task.goal_distribution import GoalDistribution, parse_goal
        from dgform.task.planners.sampling import CEMConfig
        from dgform.teleop import load_script, planner_demonstrations, scripted_demonstration

        self._check()
        sim = SimConfig.preset(self.preset)
        if self.batch:
            return self._record_batch(sim)
        info = {"script": str(self.script or f"{self.demonstrator}:{self.scripted_goal}")}
        if self.script is not None:
            steps = load_script(self.script)
        elif self.demonstrator == "planner":
            goal = parse_goal(self.scripted_goal)
            GoalDistribution().check(goal)
            (steps,), cost = planner_demonstrations(sim, [self.seed], [goal], self.horizons,
                                                    CEMConfig(candidates=self.candidates))
            info.update(source="planner", planner=cost)
        else:
            steps = scripted_demonstration(sim, self.seed, parse_goal(self.scripted_goal), self.horizons,
                                           self.demonstrator)
        rec = self._record(sim, self.seed, steps, self.out, info)
        data = {"path": str(self.out.with_name(self.out.name + ".mcap")), "frames": rec.frames,
                "rollouts": len(rec.rollouts()), "graph_ok_fraction": float(sum(rec.proc.ok)) / rec.frames,
                "source": info.get("source", "teleop")}
        return CommandResult(data, summary_lines(f"recorded demonstration {data['path']}", data))

    def _record(self, sim, seed: int, steps, out: Path, info: dict):
        from dgform.progress import stderr_progress
        from dgform.robot.curi import CuriScene
        from dgform.sim.env import DoughEnv
        from dgform.teleop import TeleopConfig, record_script

        cfg = TeleopConfig()
        env = DoughEnv(sim, 1, seed=seed)
        camera = CuriScene().head_camera(cfg.camera_width, cfg.camera_height)
        return record_script(env, camera, steps, out, cfg, self.overwrite, info, None if self.json else stderr_progress())

    def _record_batch(self, sim) -> CommandResult:
        from dgform.dataset import demo_paths
        from dgform.sim.config import SceneConfig
        from dgform.task.goal_distribution import GoalDistribution
        from dgform.task.planners.sampling import CEMConfig
        from dgform.teleop import planner_demonstrations

        sim = sim.replace(scene=SceneConfig.random())
        seeds = list(range(self.seed, self.seed + self.batch))
        outs = [self.out / f"planner_s{s}" for s in seeds]
        for out in outs:  # refuse before planning, not after
            if demo_paths(out)[0].exists() and not self.overwrite:
                raise InputError(demo_paths(out)[0], "", "a dataset exists here; pass --overwrite to replace it")
        goals = GoalDistribution().sample_split("train", self.batch, start=self.seed)
        scripts, cost = planner_demonstrations(sim, seeds, goals, self.horizons, CEMConfig(candidates=self.candidates))
        frames = 0
        for seed, goal, steps, out in zip(seeds, goals, scripts, outs):
            info = {"script": f"planner:train seed {seed}", "source": "planner", "goal": goal.kind,
                    "goal_radii": list(goal.radii), "goal_centre": list(goal.centre), "goal_yaw": goal.yaw,
                    "planner": cost}
            frames += self._record(sim, seed, steps, out, info).frames
        data = {"path": str(self.out), "datasets": [str(demo_paths(o)[0]) for o in outs], "frames": frames,
                "source": "planner", "sim_steps": cost["sim_steps"], "planner_wall_s": cost["wall_s"]}
        return CommandResult(data, summary_lines(f"recorded {self.batch} planner demonstrations in {self.out}", data))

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
    index) or ``expert`` (decides from the observed graphs alone, so imitation can learn it)."""
    horizons: int = 2
    preset: str = "paper"
    seed: int = 0
    """Scene seed of the initial dough (training scenes)."""
    overwrite: bool = False

    def run(self) -> CommandResult:
        from dgform.progress import stderr_progress
        from dgform.robot.curi import CuriScene
        from dgform.sim.config import SimConfig
        from dgform.sim.env import DoughEnv
        from dgform.task.goal_distribution import parse_goal
        from dgform.task.baselines import DEMONSTRATORS
        from dgform.teleop import TeleopConfig, load_script, record_script, scripted_demonstration

        if (self.script is None) == (self.scripted_goal is None):
            raise InputError("dgform demos record", "--script/--scripted-goal", "give exactly one of them")
        if self.script is not None and self.demonstrator != "stroke":
            raise InputError("dgform demos record", "--demonstrator", "applies to --scripted-goal, not to --script")
        if self.demonstrator not in DEMONSTRATORS:
            raise InputError("dgform demos record", "--demonstrator", f"must be one of {tuple(DEMONSTRATORS)}, got {self.demonstrator!r}")
        if self.horizons < 1:
            raise InputError("dgform demos record", "--horizons", f"must be >= 1, got {self.horizons}")
        sim = SimConfig.preset(self.preset)
        steps = (load_script(self.script) if self.script is not None else
                 scripted_demonstration(sim, self.seed, parse_goal(self.scripted_goal), self.horizons,
                                        self.demonstrator))
        cfg = TeleopConfig()
        env = DoughEnv(sim, 1, seed=self.seed)
        camera = CuriScene().head_camera(cfg.camera_width, cfg.camera_height)
        rec = record_script(env, camera, steps, self.out, cfg, self.overwrite, {"script": str(self.script or f"{self.demonstrator}:{self.scripted_goal}")},
                            None if self.json else stderr_progress())
        data = {"path": str(self.out.with_name(self.out.name + ".mcap")), "frames": rec.frames,
                "rollouts": len(rec.rollouts()), "graph_ok_fraction": float(sum(rec.proc.ok)) / rec.frames,
                "source": "teleop"}
        return CommandResult(data, summary_lines(f"recorded teleoperated demonstration {data['path']}", data))

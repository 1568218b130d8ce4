"""CLI: ``dgform deploy``: the robot experiment's closed loop (``dgform.deploy.loop``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.deploy.config import DeployConfig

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
        from dgform.demos.robot_plans import relative_model_from_demos
        from dgform.deploy.loop import RecordedFrames, run_deployment
        from dgform.learn.checkpoint import load_policy, sim_config
        from dgform.core.progress import stderr_progress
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
    from dgform.deploy.loop import SimFrames
    from dgform.robot.curi import CuriScene
    from dgform.sim.env import DoughEnv
    from dgform.sim.initial_dough import scene_seeds

    env = DoughEnv(sim, 1)
    env.reset(seeds=scene_seeds("test", 1, start=seed))
    return SimFrames(env, goal, CuriScene().head_camera(cfg.camera_width, cfg.camera_height))

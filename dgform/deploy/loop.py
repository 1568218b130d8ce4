"""The paper's closed loop of the real-robot experiment (Section V-D), on CURI in MuJoCo.

Each rollout: observe (a head-camera RGB-D frame) -> the object graph (the importer's own per-frame
code, pin pixels excluded) -> the policy's model-based rollout (H executed-pose waypoints from that
one observation) -> Bi-RP + LQT to a 1 kHz dual-arm plan -> IK + CURI's Cartesian impedance
controller in MuJoCo. The hands start every rollout at the simulator's initial pin pose over the
dough as it is now (as the paper does, so the policy sees the poses it was trained from).

Frames come from one of two sources:

* ``SimFrames``: the simulated dough seen by CURI's head camera (its pose from the head joints). The
  handle poses CURI actually reached, taken at the plan's via-points (one per simulator action
  step), drive the simulated pin, so the next frame shows the robot's result, tracking errors
  included.
* ``RecordedFrames``: the frames of a ZED recording (rosbag2 MCAP or frame folder) with its
  calibration, in order; nothing there reacts to the robot, so no shape metrics.

A frame without a graph, or a plan CURI cannot reach, stops the loop with an InputError naming the
frame, before anything of that rollout is executed or written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import torch

from dgform.core import atomic
from dgform.core.camera import Camera
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.frame_processor import FrameProcessor
from dgform.demos.capture.zed import RGBDFrame
from dgform.deploy.config import DeployConfig
from dgform.core.errors import InputError
from dgform.graph.batch import Obs
from dgform.learn.checkpoint import Policy, sim_config
from dgform.learn.rollout import imagine
from dgform.robot.planning.bimanual import BimanualTrajectory, PlanConfig, plan_bimanual, via_steps, warm_up
from dgform.robot.planning.relative import RelativeModel
from dgform.core.progress import Progress, silent
from dgform.robot.controller import TrackingResult, track
from dgform.robot.curi import CuriScene
from dgform.robot.joint_log import write_joint_trajectory
from dgform.sim.config import PinConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import GoalShape
from dgform.sim.pin import handle_poses_of, start_centre
from dgform.task.world import World

ROLLING_AXIS = np.array([0.0, 1.0])
"""Only the importer's clock sync reads the rolling axis; deployment needs none (any unit vector)."""


@dataclass
class Frame:
    """One observation: the image at graph resolution, its camera and graph, and where it came from."""

    source: str
    index: int
    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    graph: object  # dgform.graph.abstraction.ObjectGraph


@dataclass
class RolloutResult:
    index: int
    frame: Frame
    waypoints: np.ndarray          # [H+1,2,7] the plan's via-points: the start pose, then the policy's H
    predicted_obj: np.ndarray      # [H,9,4] the model's predicted graph after each waypoint
    plan: BimanualTrajectory
    tracking: TrackingResult
    reached_steps: np.ndarray      # [H,2,7] CURI's handle poses at the via-points after the start
    metrics: dict[str, float | None]
    sim_handles: np.ndarray | None = None   # [H+1,2,7] the simulated pin before and after each step
    sim_obj: np.ndarray | None = None       # [H,9,4] the simulated dough's graph after each step
    sim_ok: np.ndarray | None = None        # [H]


@dataclass
class DeployResult:
    goal_obj: np.ndarray
    relative_model: str
    rollouts: list[RolloutResult] = field(default_factory=list)
    files: list[str] = field(default_factory=list)


def _stop(frame: Frame, problem: str) -> InputError:
    return InputError(frame.source, f"frame {frame.index}", problem)


class SimFrames:
    """The simulated dough, seen by CURI's head camera; CURI's reached handle poses drive its pin."""

    def __init__(self, env: DoughEnv, goal: GoalShape, camera: Camera):
        if env.n_envs != 1:
            raise InputError("SimFrames", "env", f"needs a single-env DoughEnv, got {env.n_envs} envs")
        self.env = env
        self.world = World(env, goal, "hetero")  # its top-down camera: the simulator's own graph per step
        self.proc = FrameProcessor(camera.K, camera.width, camera.height, camera.T_board_camera, ROLLING_AXIS,
                                   ImportConfig())
        self.goal_obj = self.world.goal_obj[0].numpy()

    def frame(self, k: int) -> Frame:
        """Rollout k's observation: the pin back at its initial pose, the head camera's render."""
        from dgform.sim.render.rgbd import render_rgbd

        self.world.reset_pin()
        cam = self.proc.camera
        pin = (self.env.handle_poses()[0, :, :3], self.env.pin_radius)
        r = render_rgbd(self.env.particles()[0], cam, pin_ends=pin[0], pin_radius=pin[1])
        graph = self.proc.analyse(RGBDFrame(k, 0.0, r.rgb, r.depth), pin).graph
        return Frame("sim head camera", k, r.rgb, r.depth, cam, graph)

    def start_handles(self, frame: Frame) -> np.ndarray:
        return self.env.handle_poses()[0]

    def execute(self, reached_steps: np.ndarray) -> dict:
        """Step the simulated pin toward CURI's reached handle positions, one per action step."""
        handles, objs, oks, reward = [self.env.handle_poses()[0]], [], [], 0.0
        m = {}
        for target in reached_steps:
            r, m = self.world.step(target[None, :, :3])
            reward += float(r[0])
            handles.append(self.env.handle_poses()[0])
            obj, ok = self.world.observe_graph()
            objs.append(obj[0]), oks.append(bool(ok[0]))
        metrics = {"iou": float(m["iou"][0]), "binary_iou": float(m["binary_iou"][0]), "reward": reward}
        return dict(metrics=metrics, sim_handles=np.stack(handles), sim_obj=np.stack(objs), sim_ok=np.array(oks))


class RecordedFrames:
    """The frames of a ZED recording in order, with its calibration (``T_board_camera``)."""

    def __init__(self, path: str | Path, camera_calib: str | Path | None, pin: PinConfig, goal_obj: np.ndarray,
                 stride: int = 1):
        from dgform.demos.capture.importer import calibrated_pose
        from dgform.demos.capture.zed import open_rgbd

        path = Path(path)
        rgbd = path / "zed" if (path / "zed").is_dir() else path   # a capture folder, or its recording
        if camera_calib is None:
            camera_calib = next((c for c in (path / "camera_calib.json", rgbd.parent / "camera_calib.json")
                                 if c.is_file()), None)
        self.source = open_rgbd(rgbd)
        T = calibrated_pose(self.source, camera_calib)
        if T is None:
            raise InputError(rgbd, "camera pose", "no calibration: pass --camera-calib FILE (JSON with "
                             "T_board_camera) or a frame folder whose camera.json has T_board_camera")
        self.name, self.pin, self.goal_obj, self.stride = str(rgbd), pin, goal_obj, stride
        s = self.source
        self.proc = FrameProcessor(s.K, s.width, s.height, T, ROLLING_AXIS, ImportConfig())
        self._frames: Iterator[RGBDFrame] = s.frames(self.proc.stride)

    def frame(self, k: int) -> Frame:
        want = k * self.stride
        for f in self._frames:
            if f.index == want:
                graph = self.proc.analyse(f).graph
                return Frame(self.name, f.index, f.rgb, f.depth, self.proc.camera, graph)
        raise InputError(self.name, f"frame {want}", f"the recording ends before rollout {k + 1}'s frame")

    def start_handles(self, frame: Frame) -> np.ndarray:
        """The simulator's initial pin pose over the dough the frame shows (its graph nodes)."""
        centre = start_centre(np.asarray(frame.graph.nodes)[None], self.pin)
        return handle_poses_of(centre, np.zeros(1), self.pin)[0]

    def execute(self, reached_steps: np.ndarray) -> dict:
        return dict(metrics={"iou": None, "binary_iou": None, "reward": None})


def check_policy(policy: Policy) -> None:
    """The loop observes once per rollout, so it needs a policy that plans H steps from its own predictions."""
    if not policy.model_based or policy.cfg.policy.obs not in ("hetero", "homo"):
        raise InputError(policy.path, "algo", f"{policy.algo} acts step by step from fresh observations; "
                         "deployment needs a model-based graph policy (dgform, dgform-i, dgform-il)")


class Deployment:
    """The loop, one rollout per call (the app shows each as it finishes; ``run_deployment`` writes them)."""

    def __init__(self, policy: Policy, frames: SimFrames | RecordedFrames, cfg: DeployConfig,
                 relative_model: RelativeModel | None = None, scene: CuriScene | None = None):
        check_policy(policy)
        self.policy, self.frames, self.cfg, self.relative_model = policy, frames, cfg, relative_model
        self.scene = scene or CuriScene()
        self.pin = sim_config(policy.cfg).pin
        self.horizon = policy.cfg.task.sim_horizon(sim_config(policy.cfg).horizon)
        self.plan_cfg = PlanConfig(points=cfg.points, rate_hz=cfg.rate_hz, pin_length_m=2 * self.pin.half_length_m)
        if cfg.points < self.horizon + 1:
            raise InputError("dgform deploy", "--points", f"{self.horizon + 1} waypoints need at least as many points")
        torch.set_num_threads(policy.cfg.threads)
        warm_up(self.plan_cfg)

    def rollout(self, k: int, progress: Progress | None = None) -> RolloutResult:
        progress = progress or silent()
        K = self.cfg.rollouts
        progress.update(k, K, f"rollout {k + 1}: observing")
        frame = self.frames.frame(k)
        if not frame.graph.ok:
            raise _stop(frame, f"no object graph ({frame.graph.reason}); stopping before rollout {k + 1}")
        start = self.frames.start_handles(frame)
        obs = Obs(obj=torch.as_tensor(frame.graph.features, dtype=torch.float32)[None],
                  manip=torch.as_tensor(start, dtype=torch.float32)[None],
                  goal=torch.as_tensor(self.frames.goal_obj, dtype=torch.float32)[None])
        imagined = imagine(self.policy.agent, obs, self.horizon, self.pin, deterministic=True)
        waypoints = np.concatenate([start[None], imagined.waypoints[:, 0].double().numpy()])
        progress.update(k + 0.2, K, f"rollout {k + 1}: planning (Bi-RP + LQT)")
        try:
            plan = plan_bimanual(waypoints, self.plan_cfg, self.relative_model)
            progress.update(k + 0.3, K, f"rollout {k + 1}: CURI tracking the plan")
            tracking = track(plan, self.scene, source="plan", strict=True)
        except InputError as e:
            raise _stop(frame, f"the plan is out of reach ({e.where}: {e.problem}); stopping before rollout "
                        f"{k + 1}") from None
        reached = tracking.handle_poses[via_steps(len(waypoints), len(plan.times))[1:]]
        executed = self.frames.execute(reached)
        return RolloutResult(k, frame, waypoints, imagined.pred_obj[:, 0].numpy(), plan, tracking, reached,
                             **executed)


def write_rollout(folder: Path, r: RolloutResult, scene: CuriScene) -> list[Path]:
    """Frame, graph, waypoints, the 1 kHz Cartesian plan, what CURI did, and its joint trajectory."""
    g = r.frame.graph
    cam = r.frame.camera
    q = r.tracking.qpos[:, scene.qpos_idx]
    dt = float(scene.model.opt.timestep)
    files = [
        atomic.save_npz(folder / "frame.npz", rgb=r.frame.rgb, depth=r.frame.depth, K=cam.K,
                        T_board_camera=cam.T_board_camera),
        atomic.write_json(folder / "graph.json", {"source": r.frame.source, "frame": r.frame.index, "ok": g.ok,
                                                  "reason": g.reason, "area_m2": g.area_m2,
                                                  "nodes": np.asarray(g.nodes).tolist(),
                                                  "features": np.asarray(g.features).tolist()}),
        _save_npy(folder / "waypoints.npy", r.waypoints),
        atomic.save_npz(folder / "trajectory.npz", times=r.plan.times, poses=r.plan.poses,
                        velocities=r.plan.velocities),
        atomic.save_npz(folder / "execution.npz", handle_poses=r.tracking.handle_poses, errors_mm=r.tracking.errors_mm,
                        reached_steps=r.reached_steps, predicted_obj=r.predicted_obj,
                        **({} if r.sim_handles is None else {"sim_handles": r.sim_handles})),
        write_joint_trajectory(folder / "joints.mcap", r.plan.times, scene.joint_names, q,
                               np.gradient(q, dt, axis=0)),
    ]
    return [Path(f) for f in files]


def _save_npy(path: Path, a: np.ndarray) -> Path:
    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, a)
    return path


def run_deployment(policy: Policy, frames: SimFrames | RecordedFrames, cfg: DeployConfig, out: str | Path,
                   relative_model: RelativeModel | None = None, relative_name: str = "rigid pin",
                   progress: Progress | None = None) -> DeployResult:
    """K rollouts, each written under ``out/rollout_K`` as it finishes; ``out/deploy.rrd`` of the
    rollouts done, also when the loop stops early (the InputError is raised after it is written)."""
    from dgform.graph.rerun_log import record_deployment

    out = Path(out)
    dep = Deployment(policy, frames, cfg, relative_model)
    result = DeployResult(frames.goal_obj, relative_name)
    try:
        for k in range(cfg.rollouts):
            r = dep.rollout(k, progress)
            result.rollouts.append(r)
            result.files += [str(p) for p in write_rollout(out / f"rollout_{k}", r, dep.scene)]
    finally:
        if result.rollouts:
            result.files.append(str(record_deployment(result, out / "deploy.rrd")))
    return result

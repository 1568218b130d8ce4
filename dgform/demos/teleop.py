"""Teleoperated demonstrations: a session on the simulated pin, recorded as a demonstration dataset.

The recording is what an imported capture holds, made the same way: after every action step CURI's
head camera renders the scene (pin in view), the importer's per-frame code (``FrameProcessor``)
turns it into the object graph and a thumbnail, and the handle poses are the pin's. Rollouts end
where the pin is reset (explicitly) or lifted (the importer's ``split_rollouts``). The dataset is
marked ``source: teleop``; it is listed, curated and trained on like any other.

The app's Record toggle and ``dgform demos record --script FILE`` both drive a ``TeleopRecorder``;
``dgform demos record --scripted-goal G [--demonstrator scripted|expert]`` records a stand-in
demonstrator instead of a file: the task's scripted stroke, or the graph-reading expert.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgform.core import atomic
from dgform.core.camera import Camera
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.frame_processor import FrameProcessor
from dgform.demos.capture.rollouts import split_rollouts
from dgform.demos.capture.zed import RGBDFrame
from dgform.demos.dataset import Curation, DemoRecord, demo_paths, write_demo
from dgform.core.errors import InputError
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import GoalShape
from dgform.task.controllers import DEMONSTRATORS, controller_policy
from dgform.sim.initial_dough import TEST_SEED_OFFSET
from dgform.task.episode import run_episode
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.world import World

RESET = "reset"
"""A script step that puts the pin back at its initial pose (a rollout boundary)."""


@dataclass(frozen=True)
class TeleopConfig:
    step_s: float = 1.0 / 30.0
    """Demonstrator time per action step when the caller gives no clock (scripts), as the samples use."""
    camera_width: int = 320            # the sample captures' head-camera resolution
    camera_height: int = 180


class TeleopRecorder:
    """Records a single-env ``DoughEnv`` session: one frame now, one after every step or reset."""

    def __init__(self, env: DoughEnv, camera: Camera, cfg: TeleopConfig = TeleopConfig(),
                 import_cfg: ImportConfig = ImportConfig()):
        if env.n_envs != 1:
            raise InputError("TeleopRecorder", "env", f"needs a single-env DoughEnv, got {env.n_envs} envs")
        self.env, self.camera, self.cfg, self.import_cfg = env, camera, cfg, import_cfg
        self.proc = FrameProcessor(camera.K, camera.width, camera.height, camera.T_board_camera,
                                   np.array([0.0, 1.0]), import_cfg)
        self.times: list[float] = []
        self.handles: list[np.ndarray] = []
        self.resets: list[int] = []
        self.add_frame(0.0)

    @property
    def frames(self) -> int:
        return len(self.times)

    def add_frame(self, t: float | None = None) -> None:
        """Record the scene as it is now, at time ``t`` (s; default: one step after the last frame)."""
        from dgform.sim.render.rgbd import render_rgbd

        t = self.times[-1] + self.cfg.step_s if t is None else float(t)
        handles = self.env.handle_poses()[0]
        cam = self.proc.camera
        r = render_rgbd(self.env.particles()[0], cam, pin_ends=handles[:, :3], pin_radius=self.env.pin_radius)
        pin = (handles[:, :3], self.env.pin_radius)
        self.proc.collect(self.proc.analyse(RGBDFrame(self.frames, t, r.rgb, r.depth), pin))
        self.times.append(t)
        self.handles.append(handles)

    def step(self, targets: np.ndarray, t: float | None = None) -> None:
        """Move the pin toward handle targets [2, 3] (one action step) and record the result."""
        self.env.step(np.asarray(targets, np.float64)[None])
        self.add_frame(t)

    def reset_pin(self, t: float | None = None) -> None:
        """The pin back at its initial pose: the next frame starts a new rollout."""
        self.env.reset_pin()
        self.resets.append(self.frames)
        self.add_frame(t)

    def rollouts(self) -> list[tuple[int, int]]:
        """Frame ranges [start, end): split at resets, and inside each part where the pin was lifted."""
        times, handles = np.asarray(self.times), np.stack(self.handles)
        edges = [0, *self.resets, self.frames]
        out = []
        for a, b in zip(edges[:-1], edges[1:]):
            out += [(a + s, a + e) for s, e in split_rollouts(times[a:b], handles[a:b], self.import_cfg.rollouts)]
        return out

    def save(self, out: str | Path, overwrite: bool = False, info: dict | None = None) -> Path:
        """Write ``out.mcap`` + ``out.curation.json`` (pending), as the importer does."""
        mcap_path, cur_path = _target(out, overwrite)
        p = self.proc
        times = np.asarray(self.times) - self.times[0]
        rec = DemoRecord(times, np.asarray(p.obj, float), np.asarray(p.nodes, float), np.asarray(p.ok, bool),
                         list(p.reasons), np.asarray(p.area, float), np.stack(self.handles), self.rollouts(),
                         dict(p.thumbnails),
                         {"name": mcap_path.stem, "source": "teleop", "duration_s": float(times[-1]),
                          "camera": Camera(p.K_full, self.camera.T_board_camera, self.camera.width,
                                           self.camera.height).to_json(), **(info or {})})
        write_demo(mcap_path, rec)
        atomic.write_json(cur_path, Curation().to_json())
        return mcap_path


def _target(out: str | Path, overwrite: bool) -> tuple[Path, Path]:
    mcap_path, cur_path = demo_paths(out)
    if mcap_path.exists() and not overwrite:
        raise InputError(mcap_path, "", "a dataset exists here; pass --overwrite to replace it")
    return mcap_path, cur_path


def load_script(path: str | Path) -> list[np.ndarray | str]:
    """Handle targets per step: .npy [T, 2, 3] (or [T, 2, 7] poses), or JSON ``{"steps": [...]}`` (or a
    bare list) whose items are ``[[x, y, z], [x, y, z]]`` (left, right handle, board frame, m) or "reset"."""
    from dgform.core.npio import read_numpy

    path = Path(path)
    if path.suffix == ".json":
        try:
            obj = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(path, "", f"not readable JSON ({e})") from None
        items = obj.get("steps") if isinstance(obj, dict) else obj
        if not isinstance(items, list):
            raise InputError(path, "steps", "expected a list of steps")
    else:
        a = read_numpy(path)
        if isinstance(a, dict):
            raise InputError(path, "", "expected one [T, 2, 3] array (.npy), not an archive")
        items = list(a)
    steps: list[np.ndarray | str] = []
    for k, item in enumerate(items):
        if isinstance(item, str) and item == RESET:
            steps.append(RESET)
            continue
        try:
            t = np.asarray(item, float)
        except (TypeError, ValueError):
            t = np.zeros(0)
        if t.ndim != 2 or t.shape[0] != 2 or t.shape[1] not in (3, 7) or not np.isfinite(t).all():
            raise InputError(path, f"step {k}", f'expected finite [[x, y, z], [x, y, z]] handle targets or "{RESET}"')
        steps.append(t[:, :3])
    if not any(isinstance(s, np.ndarray) for s in steps):
        raise InputError(path, "", "no handle targets in the script")
    return steps


def scripted_demonstration(sim: SimConfig, seed: int, goal: GoalShape, horizons: int,
                           demonstrator: str = "scripted") -> list[np.ndarray | str]:
    """The script of a stand-in demonstrator toward ``goal`` from scene ``seed``: ``horizons`` short
    horizons of the preset's length with a pin reset after each, at the task's own pin limits. Stepped
    on a twin env (``DEMONSTRATORS`` act on a ``World`` of it): the simulator is deterministic, so
    replaying the targets on a fresh env of the same seed passes through the same states."""
    policy = controller_policy(demonstrator, seed, DEMONSTRATORS, horizon_clock=sim.horizon)
    world = World(DoughEnv(sim, 1, seed=seed), goal, "hetero")  # the expert looks through the task's camera
    result = run_episode(world, policy, horizons, sim.horizon)
    steps: list[np.ndarray | str] = []
    for h in result.horizons:
        steps += [c[0] for c in h.commands] + [RESET]
    return steps


def planner_demonstrations(sim: SimConfig, seeds, goals: list[GoalShape], horizons: int,
                           planner_cfg: CEMConfig = CEMConfig()) -> tuple[list[list[np.ndarray | str]], dict]:
    """Scripts of the sampling planner (privileged: it sees the simulator's true state) toward each
    scene's goal: ``horizons`` short horizons of the preset's length with a pin reset after each, all
    scenes planned in one batch. Each script holds the handle poses the pin reached, so replaying it
    on a fresh env of the same seed passes through the planner's states (to float rounding). Only
    training scenes: a held-out seed is refused. Returns (scripts, the planner's cost)."""
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    if seeds.min() < 0 or seeds.max() >= TEST_SEED_OFFSET:
        raise InputError("planner demonstrations", "seed", f"demonstrations come from training scenes only "
                         f"(seeds below {TEST_SEED_OFFSET}), got {seeds.tolist()}")
    env = DoughEnv(sim, len(seeds))
    env.reset(seeds=seeds)
    world = World(env, goals, "hetero")
    planner = SamplingPlanner(planner_cfg)
    result = run_episode(world, planner, horizons, sim.horizon)
    scripts: list[list[np.ndarray | str]] = [[] for _ in seeds]
    for h in result.horizons:
        for e, script in enumerate(scripts):
            script += [pose[e, :, :3] for pose in h.executed] + [RESET]
    cost = {"planner": "cem", "privileged": True, "sim_steps": int(planner.cost.sim_steps),
            "wall_s": float(planner.cost.wall_s), "scenes": len(seeds), "horizons": horizons,
            "shape_iou_start": result.start["shape_iou"].tolist(),
            "shape_iou_end": result.per_horizon[-1]["shape_iou"].tolist()}
    return scripts, cost


def record_script(env: DoughEnv, camera: Camera, steps: list[np.ndarray | str], out: str | Path,
                  cfg: TeleopConfig = TeleopConfig(), overwrite: bool = False, info: dict | None = None,
                  progress=None) -> TeleopRecorder:
    """Play a script on ``env`` through a recorder and save it as the dataset ``out``."""
    _target(out, overwrite)  # refuse before simulating, not after
    rec = TeleopRecorder(env, camera, cfg)
    for k, s in enumerate(steps):
        if progress is not None:
            progress.update(k, len(steps), f"step {k + 1}/{len(steps)}")
        if isinstance(s, str):
            rec.reset_pin()
        else:
            rec.step(s)
    rec.save(out, overwrite, info)
    return rec

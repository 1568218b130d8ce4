"""The task as a gymnasium vector env, so CleanRL or Stable-Baselines3 users can train on it without
this project's learner: ``import dgform.task.gym_env`` (it registers the id), then
``gymnasium.make_vec("DGform/DoughRolling-v0", num_envs=B)`` or ``gymnasium.make(...)`` for one env.

Batched NumPy in and out. Observation per env: the object graph, the two handle poses and the goal
graph, flattened (9 x 4 + 2 x 7 + 9 x 4 = 86 floats, board frame, metres; the graph comes from the
top-down camera with the pin in view, as ``World`` observes it). Action per env: the 6-D handle
displacement in units of the pin's per-step reach (``ActionConfig``), in [-1, 1]; the simulator
projects it onto the rigid pin. Reward: ``World``'s per-step share of the initial loss removed (%).
An episode is ``horizons`` short horizons of ``horizon`` steps (the pin reset over the dough between
them) and then truncates; envs reset on the next step (gymnasium's next-step autoreset), with a
fresh train-seed scene, camera and goal each.

Rendering: ``gymnasium.make(ENV_ID, render_mode="rgb_array")`` makes ``render()`` return the colour
image uint8 [H, W, 3] of the current state, pin drawn, so ``gymnasium.wrappers.RecordVideo`` (and
Stable-Baselines3's video recorder) can film episodes. ``render_camera="topdown"`` (default) is the
observing camera's 128 x 128 view (jittered per episode as the agent sees it); ``"head"`` is CURI's
head camera, 640 x 360, from behind the near board edge. The vector env's ``render()`` returns one
frame per env, as gymnasium's own vector envs do. Rendering is on demand: an env that is never
rendered renders nothing extra.
"""

from __future__ import annotations

from typing import Literal, get_args

import gymnasium as gym
import numpy as np

from dgform.core.errors import InputError
from dgform.sim.env import DoughEnv
from dgform.sim.render.rgbd import head_camera, render_env
from dgform.task.config import TaskConfig
from dgform.task.splits import SplitDraw, draw_train
from dgform.task.world import World

ENV_ID = "DGform/DoughRolling-v0"
OBS_DIM = 9 * 4 + 2 * 7 + 9 * 4
OBS_BOUND = 5.0
"""Every feature is a board coordinate or height (|x| < 0.5 m), a camera depth (< 2 m) or a quaternion entry."""
RENDER_MODES = ["rgb_array"]
RenderCamera = Literal["topdown", "head"]
RENDER_CAMERAS = get_args(RenderCamera)
RENDER_FPS = 10
"""Playback rate of recorded videos: one frame per action step."""


def _render_args(render_mode: str | None, render_camera: str) -> None:
    """Refuse a render mode or camera this env cannot give, at construction (not at the first frame)."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise InputError(ENV_ID, "render_mode", f"{render_mode!r} is not supported; expected one of {RENDER_MODES} or None")
    if render_camera not in RENDER_CAMERAS:
        raise InputError(ENV_ID, "render_camera", f"{render_camera!r}; expected one of {list(RENDER_CAMERAS)}")


def flat_observation(world: World) -> np.ndarray:
    obs, _ = world.observe()
    B = world.n_envs
    return np.concatenate([obs.obj.reshape(B, -1), obs.manip.reshape(B, -1), obs.goal.reshape(B, -1)],
                          axis=1).astype(np.float32)


def episode_draw(rng: np.random.Generator, n: int, task: TaskConfig) -> SplitDraw:
    """The train scenes, cameras and goals of one episode for n envs, all from ``rng``."""
    return draw_train(task, n, int(rng.integers(0, 1 << 29)), rng)


class DoughRollingVectorEnv(gym.vector.VectorEnv):
    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES,
                "render_fps": RENDER_FPS}

    def __init__(self, num_envs: int = 4, config: TaskConfig = TaskConfig(), arch: str = "cpu",
                 render_mode: str | None = None, render_camera: RenderCamera = "topdown"):
        _render_args(render_mode, render_camera)
        self.render_mode, self.render_camera = render_mode, render_camera
        sim = config.sim_config(arch)
        self.cfg, self.num_envs = config, int(num_envs)
        self.horizon = config.sim_horizon(sim.horizon)
        self.world = World(DoughEnv(sim, self.num_envs), episode_draw(np.random.default_rng(0), self.num_envs,
                                                                       config).goals, "hetero", occlusion=config.occlusion)
        self.single_observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (OBS_DIM,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._t = 0
        self._needs_reset = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_draw(self.np_random, self.num_envs, self.cfg).reset(self.world)
        self._t, self._needs_reset = 0, False
        return flat_observation(self.world), {}

    def step(self, actions):
        if self._needs_reset:  # next-step autoreset: this step's action is ignored
            obs, info = self.reset()
            zeros = np.zeros(self.num_envs, bool)
            return obs, np.zeros(self.num_envs), zeros, zeros, info
        a = np.clip(np.asarray(actions, np.float64).reshape(self.num_envs, 2, 3), -1.0, 1.0)
        scale = np.array([self.cfg.action.step_xy_m, self.cfg.action.step_xy_m, self.cfg.action.step_z_m])
        reward, metrics = self.world.step(self.world.env.handle_poses()[..., :3] + a * scale)
        self._t += 1
        if self._t % self.horizon == 0:
            self.world.reset_pin()
        truncated = np.full(self.num_envs, self._t >= self.horizon * self.cfg.horizons)
        self._needs_reset = bool(truncated[0])
        info = {"binary_iou": metrics["binary_iou"], "iou": metrics["iou"]}
        return flat_observation(self.world), reward, np.zeros(self.num_envs, bool), truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One colour frame uint8 [H, W, 3] per env of the current state (None without a render mode)."""
        if self.render_mode is None:
            return None
        cams = self.world.cameras if self.render_camera == "topdown" else head_camera()
        return tuple(render_env(self.world.env, cams, pin=True).rgb)


class DoughRollingEnv(gym.Env):
    """One env of the vector env (for ``gymnasium.utils.env_checker.check_env`` and single-env users)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(self, config: TaskConfig = TaskConfig(), arch: str = "cpu", render_mode: str | None = None,
                 render_camera: RenderCamera = "topdown"):
        self.vec = DoughRollingVectorEnv(1, config, arch, render_mode, render_camera)
        self.render_mode = render_mode
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=None if seed is None else int(self.np_random.integers(1 << 31)))
        return obs[0], info

    def step(self, action):
        obs, r, term, trunc, info = self.vec.step(np.asarray(action)[None])
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), {k: v[0] for k, v in info.items()}

    def render(self) -> np.ndarray | None:
        """The colour frame uint8 [H, W, 3] of the current state (see the module docstring)."""
        frames = self.vec.render()
        return None if frames is None else frames[0]


def register() -> None:
    """Make ``DGform/DoughRolling-v0`` known to gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point=DoughRollingEnv, vector_entry_point=DoughRollingVectorEnv)


register()

"""The task as the learner sees it: a batched ``DoughEnv``, a goal, cameras, observations and rewards.

Observations go through the paper's pipeline: the top-down 128 x 128 RGB-D render -> the 9-node
object graph (DiffSkill reads the image itself, pin included). By default the graph is taken of the
dough alone, as in the paper's simulated experiments. With ``occlusion`` the pin is rendered too,
as a real camera sees it: where it hides too much of the outline the abstraction fails and the
env's last good graph is held (``ok`` False); an env with no good graph yet (just after a reset)
is looked at once more without the pin.

``observe_graph`` is the dough's graph without the pin in view (what the simulator, unlike a
camera, can always see): the training target of the transition model and the app's "simulated" graph.

Rewards follow PlasticineLab: ``r_t = L_0 - L_t`` with the simulator's loss (``metrics.evaluate``),
``L_0`` taken when the scene was reset (or when the world was attached to an env mid-task).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from dgform.camera import Camera
from dgform.graph.abstraction import N_FEATURES, N_OBJECT_NODES, extract_object_graphs
from dgform.learn.obs import Obs
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal
from dgform.sim.metrics import evaluate
from dgform.sim.render import CameraConfig, render_rgbd, topdown_camera


def cameras_for(n: int, jitter: bool, rng: np.random.Generator | None) -> list[Camera]:
    """One top-down camera per env, jittered (the paper's random camera positions) when asked."""
    return [topdown_camera(CameraConfig(), rng if jitter else None) for _ in range(n)]


def goal_views(goal: Goal) -> tuple[np.ndarray, np.ndarray]:
    """The goal's object graph [9,4] and RGB-D image [4,H,W], seen by the unjittered camera."""
    cam = topdown_camera()
    r = render_rgbd(goal.particles[None], cam)
    feats, ok, graphs = extract_object_graphs(r.rgb, r.depth, cam)
    if not ok[0]:
        raise ValueError(f"the goal shape's graph could not be extracted: {graphs[0].reason}")
    return feats[0], _rgbd_array(r.rgb, r.depth)[0]


def _rgbd_array(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    return np.concatenate([np.moveaxis(rgb, -1, 1).astype(np.float32), depth[:, None].astype(np.float32)], axis=1)


class World:
    def __init__(self, env: DoughEnv, goal: Goal, obs_kind: str, cameras: Sequence[Camera] | None = None,
                 occlusion: bool = False):
        self.env, self.goal, self.obs_kind, self.occlusion = env, goal, obs_kind, occlusion
        self.cameras = list(cameras) if cameras is not None else cameras_for(env.n_envs, False, None)
        goal_obj, goal_rgbd = goal_views(goal)
        B = env.n_envs
        self.goal_obj = torch.as_tensor(goal_obj).expand(B, -1, -1)
        self.goal_rgbd = torch.as_tensor(goal_rgbd).expand(B, -1, -1, -1) if obs_kind == "rgbd" else None
        self.last_obj = np.zeros((B, N_OBJECT_NODES, N_FEATURES), np.float32)
        self.have_obj = np.zeros(B, bool)
        self.l0 = self.metrics()["loss"]

    @property
    def n_envs(self) -> int:
        return self.env.n_envs

    def reset(self, seeds: np.ndarray, cameras: Sequence[Camera] | None = None) -> None:
        """Fresh scenes (and cameras) for every env; L_0 is measured here."""
        self.env.reset(seeds=np.asarray(seeds, np.int64))
        if cameras is not None:
            self.cameras = list(cameras)
        self.have_obj[:] = False
        self.l0 = self.metrics()["loss"]

    def reset_pin(self) -> None:
        self.env.reset_pin()

    def metrics(self) -> dict[str, np.ndarray]:
        return evaluate(self.env, self.goal)

    def step(self, handle_targets: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Move the pins toward handle targets [B,2,3]; returns (raw rewards L_0 - L_t [B], metrics)."""
        faulted = self.env.step(np.asarray(handle_targets, np.float64))
        m = self.metrics()
        if faulted.size:  # the env restarted these from fresh scenes: their episode starts over
            self.l0[faulted] = m["loss"][faulted]
            self.have_obj[faulted] = False
        return self.l0 - m["loss"], m

    def _graphs(self, with_pin: bool) -> tuple[np.ndarray, np.ndarray]:
        """Object graphs [B,9,4] and ok [B]; the last good graph is held where extraction fails."""
        particles = self.env.particles()
        pin = dict(pin_ends=self.env.handle_poses()[:, :, :3], pin_radius=self.env.pin_radius) if with_pin else {}
        r = render_rgbd(particles, self.cameras, **pin)
        feats, ok, _ = extract_object_graphs(r.rgb, r.depth, self.cameras)
        retry = np.flatnonzero(~ok & ~self.have_obj) if with_pin else np.zeros(0, np.int64)
        if retry.size:  # no earlier graph to hold: look once more without the pin in the way
            cams = [self.cameras[i] for i in retry]
            r = render_rgbd(particles[retry], cams)
            feats[retry], ok[retry], _ = extract_object_graphs(r.rgb, r.depth, cams)
        self.last_obj[ok] = feats[ok]
        self.have_obj |= ok
        return self.last_obj.copy(), ok

    def observe(self) -> tuple[Obs, np.ndarray]:
        """The current observation of every env and ok [B] (False where the graph was held or failed)."""
        particles = self.env.particles()
        handles = self.env.handle_poses().astype(np.float32)
        B = self.n_envs
        rgbd_t = parts = None
        ok = np.ones(B, bool)
        obj = np.zeros((B, N_OBJECT_NODES, N_FEATURES), np.float32)
        if self.obs_kind == "rgbd":
            r = render_rgbd(particles, self.cameras, pin_ends=handles[:, :, :3], pin_radius=self.env.pin_radius)
            rgbd_t = torch.as_tensor(_rgbd_array(r.rgb, r.depth))
        elif self.obs_kind in ("hetero", "homo"):
            obj, ok = self._graphs(with_pin=self.occlusion)
        if self.obs_kind == "particles":
            parts = torch.as_tensor(particles, dtype=torch.float32)
        obs = Obs(obj=torch.as_tensor(obj), manip=torch.as_tensor(handles), goal=self.goal_obj,
                  particles=parts, rgbd=rgbd_t, goal_rgbd=self.goal_rgbd)
        return obs, ok

    def observe_graph(self) -> tuple[np.ndarray, np.ndarray]:
        """The dough's own object graphs [B,9,4] and ok [B], rendered without the pin (the simulator
        can look past it): the supervision target of L_dyn and the "simulated" graph of the app."""
        return self._graphs(with_pin=False)

"""The task as a learner sees it: a batched ``DoughEnv``, one goal per env, cameras, observations, rewards.

Observations go through the paper's pipeline: the top-down 128 x 128 RGB-D render -> the 9-node
object graph; DiffSkill reads the image itself. By default (``occlusion``) every method sees the pin
in view, as a real camera does: where it hides too much of the outline the abstraction fails and the
env's last good graph is held (``ok`` False); an env with no good graph yet (just after a reset) is
looked at once more without the pin. PPO-f reads the full state instead (particle positions and
velocities; the pin pose is in ``manip`` for everyone).

``observe_graph`` is the dough's graph without the pin in view (what the simulator, unlike a
camera, can always see): the training target of the transition model and the app's "simulated" graph.

Rewards: ``r_t = 100 (L_{t-1} - L_t) / L_0``, the share of the initial loss (PlasticineLab's
``10 density + 10 sdf + contact``) that step t removed, in percent. Summed over an episode it is
``100 (L_0 - L_T) / L_0``: what the policy achieved, on the same scale for every scene and goal.
PlasticineLab's own ``L_0 - L_t`` summed over the steps (the reward of the paper's Table 2) mostly
measures how far a scene starts from its goal (docs/task.md, "Reward", has the measurement); it is still
reported, on the paper's particle-mass scale, as ``paper_reward``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np
import torch

from dgform.core.camera import Camera, capsule_mask
from dgform.core.errors import InputError
from dgform.graph.abstraction import N_FEATURES, N_OBJECT_NODES, extract_object_graphs
from dgform.graph.batch import Obs
from dgform.graph.config import GraphConfig
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate
from dgform.sim.mpm.state_copy import copy_envs
from dgform.sim.render.config import CameraConfig
from dgform.sim.render.rgbd import RGBD, render_env, render_rgbd, topdown_camera
from dgform.core.timing import section

TASK_GRAPH = GraphConfig(mode="height")
"""The task's camera is calibrated and gives metric depth, so the dough is what stands above the board:
the segmentation real head-camera frames use, without the colour fallback's cost."""

UNOCCLUDED_GRAPH = dataclasses.replace(TASK_GRAPH, above_top_m=math.inf)
"""The simulator's pin-free view: nothing there can hide the dough, so no part of it is taken for the
pin or a hand however far it stands above the dough's top (the part the pin has not rolled yet stands
up to 10 cm above the part it has; with ``TASK_GRAPH`` it counted as an occluder and the target failed)."""

PLB_PARTICLE_MASS = (1.0 / 64 / 2) ** 2
"""PlasticineLab's particle mass in sim units ((dx/2)^2 on its 64^3 grid), the scale of Table 2's numbers."""


def cameras_for(n: int, jitter: bool, rng: np.random.Generator | None) -> list[Camera]:
    """One top-down camera per env, jittered (the paper's random camera positions) when asked."""
    return [topdown_camera(CameraConfig(), rng if jitter else None) for _ in range(n)]


def goal_graph(shape: GoalShape, cfg: SimConfig) -> tuple[Goal, np.ndarray]:
    """The simulator target of a goal shape and its object graph [9,4] as the unjittered camera sees it
    (what every policy is conditioned on, also where no simulator runs: a robot on a recording)."""
    return goal_graphs([shape], cfg)[0]


def goal_graphs(shapes: Sequence[GoalShape], cfg: SimConfig) -> list[tuple[Goal, np.ndarray]]:
    """``goal_graph`` of several shapes, rendered and extracted as one batch (an episode's new goals)."""
    goals = [Goal.from_shape(shape, cfg) for shape in shapes]
    cams = [topdown_camera()] * len(goals)
    with section("render"):
        r = render_rgbd(np.stack([g.particles for g in goals]), cams)
    with section("graph"):
        feats, ok, graphs = extract_object_graphs(r.rgb, r.depth, cams, UNOCCLUDED_GRAPH)
    for shape, good, graph in zip(shapes, ok, graphs):
        if not good:
            raise InputError("goal", shape.kind, f"the goal shape's graph could not be extracted: {graph.reason}")
    return list(zip(goals, feats))


def _rgbd_array(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    return np.concatenate([np.moveaxis(rgb, -1, 1).astype(np.float32), depth[:, None].astype(np.float32)], axis=1)


class World:
    """B envs, each with its own goal and camera; ``reset`` draws new scenes, cameras and goals."""

    def __init__(self, env: DoughEnv, goals: GoalShape | Sequence[GoalShape], obs_kind: str,
                 cameras: Sequence[Camera] | None = None, occlusion: bool = True):
        self.env, self.obs_kind, self.occlusion = env, obs_kind, occlusion
        self.cameras = self._cameras(cameras) if cameras is not None else cameras_for(env.n_envs, False, None)
        self._goal_cache: dict[GoalShape, tuple[Goal, np.ndarray]] = {}
        B = env.n_envs
        # the last good graph per view (camera with the pin in view, and the simulator's pin-free one)
        self.last_obj = {v: np.zeros((B, N_OBJECT_NODES, N_FEATURES), np.float32) for v in (True, False)}
        self.have_obj = {v: np.zeros(B, bool) for v in (True, False)}
        self.set_goals(goals)

    @property
    def n_envs(self) -> int:
        return self.env.n_envs

    def _cameras(self, cameras: Sequence[Camera]) -> list[Camera]:
        cams = list(cameras)
        if len(cams) != self.n_envs:
            raise InputError("World", "cameras", f"need one camera per env ({self.n_envs}), got {len(cams)}")
        return cams

    # ------------------------------------------------------------------ goals
    def _goals(self, shapes: list[GoalShape]) -> list[tuple[Goal, np.ndarray]]:
        """The simulator targets and object graphs [9,4] of shapes (seen by the unjittered camera);
        the shapes not seen before are made together."""
        if len(self._goal_cache) + len(shapes) > 256:
            self._goal_cache.clear()
        new = [s for s in dict.fromkeys(shapes) if s not in self._goal_cache]
        if new:
            self._goal_cache.update(zip(new, goal_graphs(new, self.env.cfg)))
        return [self._goal_cache[s] for s in shapes]

    def set_goals(self, goals: GoalShape | Sequence[GoalShape]) -> None:
        """One goal for every env, or one per env; the episode's reference loss L_0 is measured here."""
        shapes = [goals] * self.n_envs if isinstance(goals, GoalShape) else list(goals)
        if len(shapes) != self.n_envs:
            raise InputError("World", "goals", f"need one goal per env ({self.n_envs}), got {len(shapes)}")
        made = self._goals(shapes)
        self.goal_shapes = shapes
        self.goals = [g for g, _ in made]
        self.goal_obj = torch.as_tensor(np.stack([f for _, f in made]))
        self.goal_rgbd = None
        if self.obs_kind == "rgbd":  # the goal as the observing camera sees it
            r = render_rgbd(np.stack([g.particles for g in self.goals]), self.cameras)
            self.goal_rgbd = torch.as_tensor(_rgbd_array(r.rgb, r.depth))
        self._start_episode()

    def _start_episode(self, ids: np.ndarray | None = None) -> None:
        loss = self.metrics()["loss"]
        if ids is None:
            self.l0, self.l_prev = loss.copy(), loss.copy()
            self.paper_return = np.zeros(self.n_envs)
        else:
            self.l0[ids], self.l_prev[ids], self.paper_return[ids] = loss[ids], loss[ids], 0.0

    # ------------------------------------------------------------------ episode
    def reset(self, seeds: np.ndarray, cameras: Sequence[Camera] | None = None,
              goals: GoalShape | Sequence[GoalShape] | None = None) -> None:
        """Fresh scenes (and cameras, goals) for every env; L_0 is measured here."""
        with section("sim"):
            self.env.reset(seeds=np.asarray(seeds, np.int64))
        if cameras is not None:
            self.cameras = self._cameras(cameras)
        for have in self.have_obj.values():
            have[:] = False
        self.set_goals(self.goal_shapes if goals is None else goals)

    def reset_pin(self) -> None:
        """The paper's pin reset between short horizons; the loss it changes (contact) is no one's reward."""
        with section("sim"):
            self.env.reset_pin()
        self.l_prev = self.metrics()["loss"]

    def copy_envs(self, src: np.ndarray, dst: np.ndarray) -> None:
        """Env ``src[i]``'s whole state onto env ``dst[i]``: the simulator's (on the device) and the
        episode's bookkeeping (losses, return, last graphs), as if ``dst[i]`` had rolled ``src[i]``'s
        episode. Both must hold the same scene, camera and goal, and no env may be both a source and a
        destination (the device copy runs in parallel)."""
        src, dst = np.asarray(src, np.int64), np.asarray(dst, np.int64)
        with section("copy"):
            copy_envs(self.env, src, self.env, dst)
        for a in (self.l0, self.l_prev, self.paper_return, *self.last_obj.values(), *self.have_obj.values()):
            a[dst] = a[src]

    def metrics(self) -> dict[str, np.ndarray]:
        with section("metrics"):
            return evaluate(self.env, self.goals)

    @property
    def paper_scale(self) -> float:
        """Factor from this simulator's particle mass to PlasticineLab's (Table 2's loss scale)."""
        return PLB_PARTICLE_MASS / self.env.particle_mass

    def step(self, handle_targets: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Move the pins toward handle targets [B,2,3]; returns (rewards [B], metrics after the step)."""
        with section("sim"):
            faulted = self.env.step(np.asarray(handle_targets, np.float64))
        return self._score_step(faulted)

    def step_pin(self, actions: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Move the pins by low-level (roll, yaw, height) actions [B,3] in [-1, 1] (the planners'
        commands, under the same per-step limits); returns what ``step`` returns."""
        with section("sim"):
            faulted = self.env.step_lowlevel(np.asarray(actions, np.float64))
        return self._score_step(faulted)

    def _score_step(self, faulted: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        m = self.metrics()
        if faulted.size:  # the env restarted these from fresh scenes: their episode starts over
            self.l0[faulted] = self.l_prev[faulted] = m["loss"][faulted]
            for have in self.have_obj.values():
                have[faulted] = False
        reward = 100.0 * (self.l_prev - m["loss"]) / np.maximum(self.l0, 1e-12)
        self.paper_return += (self.l0 - m["loss"]) * self.paper_scale
        self.l_prev = m["loss"].copy()
        return reward, m

    # ------------------------------------------------------------------ observations
    def _render(self, pin: bool | str):
        with section("render"):
            return render_env(self.env, self.cameras, pin=pin)

    def _extract(self, r: RGBD, pin: bool, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Object graphs [b,9,4] and ok [b] of the frames ``ids`` (all by default) of a view with the
        pin in it or not."""
        rgb, depth = (r.rgb, r.depth) if ids is None else (r.rgb[ids], r.depth[ids])
        ids = np.arange(self.n_envs) if ids is None else ids
        cams = [self.cameras[i] for i in ids]
        from dgform.graph.kernels import extract_for_task  # kernels on the sim's arch (kernels.USE_IN_TASK

        with section("graph"):
            if pin:  # the pin's pose is known: only where it is can something standing high be it
                ends = self.env.handle_poses()[ids, :, :3]
                occluders = np.stack([capsule_mask(c, e, self.env.pin_radius) for c, e in zip(cams, ends)])
                feats, ok, _ = extract_for_task(rgb, depth, cams, TASK_GRAPH, occluders=occluders)
            else:
                feats, ok, _ = extract_for_task(rgb, depth, cams, UNOCCLUDED_GRAPH)
        return feats, ok

    def _graphs(self, views: dict[bool, RGBD]) -> dict[bool, tuple[np.ndarray, np.ndarray]]:
        """Per view (with the pin True / without False): object graphs [B,9,4] and ok [B], the last
        good graph held where extraction fails. An env whose pin view has no earlier graph to hold
        (just after a reset) is looked at once more without the pin in the way."""
        out = {view: self._extract(r, view) for view, r in views.items()}
        if True in out:
            feats, ok = out[True]
            retry = np.flatnonzero(~ok & ~self.have_obj[True])
            if retry.size:
                if False in out:
                    feats[retry], ok[retry] = out[False][0][retry], out[False][1][retry]
                else:
                    feats[retry], ok[retry] = self._extract(self._render(False), False, retry)
        held = {}
        for view, (feats, ok) in out.items():
            last, have = self.last_obj[view], self.have_obj[view]
            last[ok] = feats[ok]
            have |= ok
            held[view] = (last.copy(), ok)
        return held

    def _layers(self, views: set[bool]) -> dict[bool, RGBD]:
        """The frames of the asked views (pin drawn True / hidden False); both views from one pass."""
        if views == {True, False}:
            both = self._render("both")
            return {True: both.with_pin, False: both.no_pin}
        return {v: self._render(v) for v in views}

    def _observation(self, target: bool) -> tuple[Obs, np.ndarray, dict[bool, tuple[np.ndarray, np.ndarray]]]:
        """The observation, its ok, and the held graphs per view (the pin-free one too with ``target``)."""
        seen = set() if self.obs_kind == "particles" else {self.occlusion}
        graph_views = (seen if self.obs_kind in ("hetero", "homo") else set()) | ({False} if target else set())
        layers = self._layers(seen | graph_views)
        graphs = self._graphs({v: layers[v] for v in graph_views})
        B = self.n_envs
        obj, ok = np.zeros((B, N_OBJECT_NODES, N_FEATURES), np.float32), np.ones(B, bool)
        rgbd_t = parts = None
        if self.obs_kind == "rgbd":
            r = layers[self.occlusion]
            rgbd_t = torch.as_tensor(_rgbd_array(r.rgb, r.depth))
        elif self.obs_kind == "particles":
            parts = torch.as_tensor(np.concatenate([self.env.particles(), self.env.velocities()], axis=-1))
        else:
            obj, ok = graphs[self.occlusion]
        obs = Obs(obj=torch.as_tensor(obj), manip=torch.as_tensor(self.env.handle_poses().astype(np.float32)),
                  goal=self.goal_obj, particles=parts, rgbd=rgbd_t, goal_rgbd=self.goal_rgbd)
        return obs, ok, graphs

    def observe(self) -> tuple[Obs, np.ndarray]:
        """The current observation of every env and ok [B] (False where the graph was held or failed)."""
        obs, ok, _ = self._observation(target=False)
        return obs, ok

    def observe_with_target(self) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray]:
        """``observe()`` and ``observe_graph()`` from one render: (obs, ok, graphs [B,9,4], graphs' ok)."""
        obs, ok, graphs = self._observation(target=True)
        return (obs, ok, *graphs[False])

    def observe_graph(self) -> tuple[np.ndarray, np.ndarray]:
        """The dough's own object graphs [B,9,4] and ok [B], rendered without the pin (the simulator
        can look past it): the supervision target of L_dyn and the "simulated" graph of the app."""
        return self._graphs({False: self._render(False)})[False]

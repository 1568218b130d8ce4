"""The graph-reading expert: a demonstrator whose decisions follow from what a policy observes."""

from __future__ import annotations

import numpy as np
import torch

from dgform.graph.batch import Obs
from dgform.graph.contour import NODE_ANGLES_DEG
from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.initial_dough import scene_seeds
from dgform.sim.pin import handle_poses_of, pin_from_handles
from dgform.task.controllers import controller_policy
from dgform.task.expert import expert_targets
from dgform.task.goal_distribution import GoalDistribution
from dgform.task.world import World, cameras_for

PIN = SimConfig.preset("quick").pin


def _ring(radius: float, heights: np.ndarray, thickness_centre: float) -> np.ndarray:
    """A 9-node graph [9,4]: centre at the origin, boundary nodes on a circle with the given heights."""
    a = np.deg2rad(NODE_ANGLES_DEG)
    g = np.zeros((9, 4), np.float32)
    g[1:, 0], g[1:, 1], g[1:, 2] = radius * np.cos(a), radius * np.sin(a), heights
    g[0, 2] = thickness_centre
    return g


def _obs(dough: np.ndarray, goal: np.ndarray, centre_z: float = 0.12) -> Obs:
    manip = handle_poses_of(np.array([[0.0, 0.0, centre_z]]), np.zeros(1), PIN)
    return Obs(obj=torch.as_tensor(dough[None]), manip=torch.as_tensor(manip.astype(np.float32)),
               goal=torch.as_tensor(goal[None]))


def test_expert_rolls_toward_the_dough_still_standing_high_and_presses_to_the_goal_thickness():
    goal = _ring(0.23, np.full(8, 0.055), 0.055)
    up = np.sin(np.deg2rad(NODE_ANGLES_DEG)) > 0.1
    high_far = _ring(0.15, np.where(up, 0.10, 0.056), 0.08)  # +y half still tall, -y half pressed
    high_near = _ring(0.15, np.where(up, 0.056, 0.10), 0.08)
    for dough, direction in ((high_far, 1.0), (high_near, -1.0)):
        t = expert_targets(_obs(dough, goal), PIN)
        centre, yaw = pin_from_handles(t)
        assert np.sign(centre[0, 1]) == direction and abs(centre[0, 1]) > 0.01
        assert abs(yaw[0]) < 1e-9 and abs(centre[0, 0]) < 1e-9  # rolls across its axis only
        assert np.isclose(centre[0, 2], 0.12 - PIN.max_dz_m)
    low = expert_targets(_obs(high_far, goal, centre_z=0.055 + PIN.radius_m + 0.001), PIN)
    assert np.isclose(pin_from_handles(low)[0][0, 2], 0.055 + PIN.radius_m)  # not below the goal's thickness
    # the outline ahead bounds the stroke: the pin's centre stays margin_m inside it
    narrow = high_far.copy()
    narrow[1:, 1] *= 0.3  # the dough ends 4.5 cm ahead: 1.5 cm to go, less than a step's reach
    assert np.isclose(pin_from_handles(expert_targets(_obs(narrow, goal), PIN))[0][0, 1], 0.015, atol=1e-6)


def test_expert_turns_back_by_itself_and_gains_more_than_a_still_pin(taichi_cpu):
    """On held-out scenes and goals, in one horizon: a back-and-forth stroke with no clock, and a gain."""
    n = 3
    sim = SimConfig.preset("quick").replace(scene=SceneConfig.random())
    goals = GoalDistribution().sample_split("test", n)
    world = World(DoughEnv(sim, n), goals, "hetero")
    gains = {}
    for name in ("expert", "still"):
        world.reset(scene_seeds("test", n), cameras_for(n, True, np.random.default_rng(0)), goals)
        start = world.metrics()["binary_iou"]
        ys = []
        for t in range(sim.horizon):
            ys.append(pin_from_handles(world.env.handle_poses())[0][:, 1])
            _, m = world.step(controller_policy(name).act(world, t))
        gains[name] = float(np.mean(m["binary_iou"] - start))
        if name == "expert":
            moves = np.sign(np.diff(np.stack(ys), axis=0))
            turns = (np.abs(np.diff(moves, axis=0)) == 2).sum(axis=0)
            assert (turns >= 1).all(), f"every pin turns back at least once: {turns}"
    assert gains["expert"] > gains["still"] + 0.05, gains

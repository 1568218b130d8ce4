"""CLI: ``dgform bench observation``: how close the task's observation is to the dough's own graph.

Every method observes the object graph with the pin in view, as a real camera would see it; the
simulator can also look past the pin (the pin-free graph, the dynamics model's target). While the
scripted stroke rolls held-out scenes (its commands do not depend on what is observed, so every
version of the graph code sees the same frames), this counts the frames whose pin view gives no
graph and measures, where both views give one, how far the observed nodes lie from the pin-free
ones: board x-y distance and height, mean and 95th percentile over nodes.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError


def observation_errors(preset: str, scenes: int, horizons: int, seed: int) -> dict[str, float]:
    """Failed pin views and node errors (mm) against the pin-free graphs, every step of ``horizons``
    short horizons of the scripted stroke on ``scenes`` held-out scenes with jittered cameras."""
    from dgform.sim.config import SceneConfig, SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.sim.initial_dough import scene_seeds
    from dgform.task.baselines import scripted
    from dgform.task.goal_distribution import GoalDistribution
    from dgform.task.world import World, cameras_for

    sim = SimConfig.preset(preset).replace(scene=SceneConfig.random())
    goals = GoalDistribution().sample_split("test", scenes, start=seed * scenes)
    world = World(DoughEnv(sim, scenes), goals, "hetero", occlusion=True)
    world.reset(scene_seeds("test", scenes, start=seed * scenes), cameras_for(scenes, True, np.random.default_rng(seed)),
                goals)
    rng = np.random.default_rng(seed)
    xy, dz, failed = [], [], 0
    for k in range(horizons):
        for t in range(sim.horizon):
            obs, ok, dough, dough_ok = world.observe_with_target()
            failed += int(np.count_nonzero(~ok))
            both = ok & dough_ok
            seen = obs.obj.numpy()[both]
            xy.append(np.linalg.norm(seen[..., :2] - dough[both, :, :2], axis=-1).ravel())
            dz.append(np.abs(seen[..., 2] - dough[both, :, 2]).ravel())
            world.step(scripted(world, k * sim.horizon + t, rng))
        world.reset_pin()
    xy, dz = np.concatenate(xy) * 1e3, np.concatenate(dz) * 1e3
    frames = scenes * horizons * sim.horizon
    return {"frames": frames, "failed_fraction": failed / frames,
            "node_xy_mean_mm": float(xy.mean()), "node_xy_p95_mm": float(np.percentile(xy, 95)),
            "node_height_mean_mm": float(dz.mean()), "node_height_p95_mm": float(np.percentile(dz, 95))}


@dataclass
class BenchObservation(Command):
    """The task's observation (the pin in view) against the pin-free graph while the scripted stroke rolls."""

    preset: Literal["quick", "paper"] = "quick"
    scenes: int = 32
    horizons: int = 2
    seed: int = 0

    def run(self) -> CommandResult:
        if self.scenes < 1 or self.horizons < 1:
            raise InputError("dgform bench observation", "--scenes/--horizons", "must be >= 1")
        t0 = time.perf_counter()
        data = observation_errors(self.preset, self.scenes, self.horizons, self.seed)
        data.update(preset=self.preset, scenes=self.scenes, horizons=self.horizons,
                    wall_s=time.perf_counter() - t0, load_avg=os.getloadavg()[0])
        return CommandResult(data, summary_lines("dgform bench observation (pin in view vs pin-free)", data))

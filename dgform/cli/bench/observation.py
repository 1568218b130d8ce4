"""CLI: ``dgform bench observation``: how close the task's observation is to the dough's own graph.

Every method observes the object graph with the pin in view, as a real camera would see it; the
simulator can also look past the pin (the pin-free graph, the dynamics model's target). While the
scripted stroke rolls held-out scenes (its commands do not depend on what is observed, so every
version of the graph code sees the same frames), this counts the frames whose pin view gives no
graph and measures, where both views give one, how far the observed nodes lie from the pin-free
ones: board x-y distance and height, mean and 95th percentile over nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.cli.bench.task import HeldOutEpisodes
from dgform.cli.command import CommandResult
from dgform.task.config import TaskConfig


class ComparedViews:
    """The scripted stroke as a task policy that, before every step, compares the task's observation
    (the pin in view) with the pin-free graph of the same state."""

    name = "scripted"

    def __init__(self, seed: int):
        from dgform.task.controllers import controller_policy

        self.stroke = controller_policy("scripted", seed)
        self.xy, self.dz, self.failed = [], [], 0

    def act(self, world, step: int) -> np.ndarray:
        obs, ok, dough, dough_ok = world.observe_with_target()
        self.failed += int(np.count_nonzero(~ok))
        both = ok & dough_ok
        seen = obs.obj.numpy()[both]
        self.xy.append(np.linalg.norm(seen[..., :2] - dough[both, :, :2], axis=-1).ravel())
        self.dz.append(np.abs(seen[..., 2] - dough[both, :, 2]).ravel())
        return self.stroke.act(world, step)


def observation_errors(task: TaskConfig, scenes: int, seed: int) -> dict[str, float]:
    """Failed pin views and node errors (mm) against the pin-free graphs, every step of the task's
    short horizons of the scripted stroke on ``scenes`` held-out scenes with jittered cameras (those of
    ``dgform bench task``)."""
    from dgform.cli.bench.task import held_out_world
    from dgform.task.episode import run_episode

    world, _ = held_out_world(task, scenes, seed)
    horizon = task.sim_horizon(world.env.cfg.horizon)
    views = ComparedViews(seed)
    run_episode(world, views, task.horizons, horizon)
    xy, dz, failed = np.concatenate(views.xy) * 1e3, np.concatenate(views.dz) * 1e3, views.failed
    frames = scenes * task.horizons * horizon
    return {"frames": frames, "failed_fraction": failed / frames,
            "node_xy_mean_mm": float(xy.mean()), "node_xy_p95_mm": float(np.percentile(xy, 95)),
            "node_height_mean_mm": float(dz.mean()), "node_height_p95_mm": float(np.percentile(dz, 95))}


@dataclass
class BenchObservation(HeldOutEpisodes):
    """The task's observation (the pin in view) against the pin-free graph while the scripted stroke rolls."""

    scenes: int = 32

    def run(self) -> CommandResult:
        return self.timed("observation", "pin in view vs pin-free",
                          lambda: observation_errors(self.task, self.scenes, self.seed))

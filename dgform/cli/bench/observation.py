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


def observation_errors(preset: str, scenes: int, horizons: int, seed: int) -> dict[str, float]:
    """Failed pin views and node errors (mm) against the pin-free graphs, every step of ``horizons``
    short horizons of the scripted stroke on ``scenes`` held-out scenes with jittered cameras (those of
    ``dgform bench task``)."""
    from dgform.cli.bench.task import held_out_world
    from dgform.task.controllers import scripted

    world, _ = held_out_world(preset, scenes, seed)
    rng = np.random.default_rng(seed)
    horizon = world.env.cfg.horizon
    xy, dz, failed = [], [], 0
    for k in range(horizons):
        for t in range(horizon):
            obs, ok, dough, dough_ok = world.observe_with_target()
            failed += int(np.count_nonzero(~ok))
            both = ok & dough_ok
            seen = obs.obj.numpy()[both]
            xy.append(np.linalg.norm(seen[..., :2] - dough[both, :, :2], axis=-1).ravel())
            dz.append(np.abs(seen[..., 2] - dough[both, :, 2]).ravel())
            world.step(scripted(world, k * horizon + t, rng))
        world.reset_pin()
    xy, dz = np.concatenate(xy) * 1e3, np.concatenate(dz) * 1e3
    frames = scenes * horizons * horizon
    return {"frames": frames, "failed_fraction": failed / frames,
            "node_xy_mean_mm": float(xy.mean()), "node_xy_p95_mm": float(np.percentile(xy, 95)),
            "node_height_mean_mm": float(dz.mean()), "node_height_p95_mm": float(np.percentile(dz, 95))}


@dataclass
class BenchObservation(HeldOutEpisodes):
    """The task's observation (the pin in view) against the pin-free graph while the scripted stroke rolls."""

    scenes: int = 32

    def run(self) -> CommandResult:
        return self.timed("observation", "pin in view vs pin-free",
                          lambda: observation_errors(self.preset, self.scenes, self.horizons, self.seed))

"""Relax one limit of the task for the sampling planner: it picks the pin's yaw at the start of every
rollout (the task resets it to 0) among ``--yaws`` evenly spaced angles in [0, 180) degrees. Does a
free start orientation let the planner reach the goal's shape?

    python docs/results/start_yaw.py --yaws 4 --horizons 10 --out docs/results/planners/cem_start_yaw4_k10.json

Per rollout, the first decision is searched once per start yaw (the default planner's search, from
the same warm start), and the yaw whose best candidate scores highest is kept; the rest of the
rollout is the default planner's. The 8 held-out ``all`` scenes and goals, quick, as ``dgform solve``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dgform.sim.config import SimConfig
from dgform.task.episode import RELEASE_STEPS, HorizonOutcome, run_episode
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.splits import draw_split


class StartYawPlanner(SamplingPlanner):
    """The sampling planner, choosing each rollout's start yaw among ``yaws`` (radians)."""

    def __init__(self, yaws: np.ndarray, cfg: CEMConfig = CEMConfig()):
        super().__init__(cfg)
        self.yaws, self.picks = yaws, []

    def run_horizon(self, world, horizon, step0, on_step=None) -> HorizonOutcome:
        pin, ids = world.env.pin, np.arange(world.n_envs)
        centre, warm = pin.centre.copy(), self._mean
        tries = []
        for yaw in self.yaws:
            self._mean = None if warm is None else warm.copy()
            pin.set(ids, centre, np.full(len(ids), yaw))
            first = self.decide(world, self.cfg.hold)
            tries.append((self.cost.predicted[-1].copy(), first, self._mean.copy()))
        pick = np.argmax([t[0] for t in tries], axis=0)
        pin.set(ids, centre, self.yaws[pick])
        self._mean = np.stack([tries[p][2][b] for b, p in enumerate(pick)])
        self.picks.append(pick)
        first = np.stack([tries[p][1][:, b] for b, p in enumerate(pick)], axis=1)
        rewards, executed, commands, m = [], [], [], {}
        steps = list(first)
        while len(rewards) < horizon:
            if not steps:
                steps = list(self.decide(world, min(self.cfg.hold, horizon - len(rewards))))
            a = steps.pop(0)
            r, m = world.step_pin(a)
            rewards.append(r), executed.append(world.env.handle_poses()), commands.append(a)
            if on_step is not None:
                on_step(len(rewards), horizon)
        return HorizonOutcome(np.stack(rewards), np.stack(executed), m, detail=self.cost, commands=np.stack(commands))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--yaws", type=int, default=4)
    ap.add_argument("--horizons", type=int, default=10)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    sim = SimConfig.preset("quick")
    draw = draw_split("all", args.scenes, 0, None)
    world = draw.world(sim)
    draw.reset(world)
    planner = StartYawPlanner(np.pi * np.arange(args.yaws) / args.yaws)
    t0 = time.perf_counter()
    result = run_episode(world, planner, args.horizons, sim.horizon, release_steps=RELEASE_STEPS)
    wall = time.perf_counter() - t0
    out = {"start_yaws_deg": np.degrees(planner.yaws).tolist(), "wall_s": wall,
           "wall_s_per_horizon": wall / (args.scenes * args.horizons), "sim_steps": int(planner.cost.sim_steps),
           **{f"{key}_per_horizon": [float(h[key].mean()) for h in result.per_horizon]
              for key in ("shape_iou", "normalized_iou", "footprint_iou")},
           "per_scene_iou_per_horizon": np.stack([h["shape_iou"] for h in result.per_horizon], 1).tolist(),
           "released": {key: float(v.mean()) for key, v in result.released.items()},
           "picked_yaw_index": np.stack(planner.picks).tolist()}
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps({k: out[k] for k in ("wall_s", "shape_iou_per_horizon", "normalized_iou_per_horizon", "released")}))


if __name__ == "__main__":
    main()

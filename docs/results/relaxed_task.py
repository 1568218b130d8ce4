"""The sampling planner with one of the task's limits relaxed, to find which limit (if any) keeps it
from the goal's shape. The 8 held-out ``all`` scenes and goals, quick, the default planner
(``dgform solve --method cem``'s search; ``--beam W``: ``dgform solve --beam``'s). Relaxations:

- ``--start-yaws N --choose decision``: the planner picks the pin's yaw at the start of every rollout
  (the task resets it to 0) among N evenly spaced angles in [0, 180) degrees, the one whose first
  5-step decision scores best;
- ``--start-yaws N --choose rollout --beam W``: copy w of each scene's beam starts every rollout at
  angle w mod N, and the beam keeps the copy closest to the goal after the whole rollout (a person
  turns the dough or the pin between strokes): ``dgform solve --beam W --start-yaws N``'s search;
- ``--goal-on-dough``: every goal moved onto its dough's start centre (its shape, size and yaw kept):
  a pin cannot carry dough across the board, and goals are drawn up to 15 cm off the dough.

    python docs/results/relaxed_task.py --start-yaws 4 --choose decision --out docs/results/planners/cem_start_yaw4_k10.json
    python docs/results/relaxed_task.py --start-yaws 4 --choose rollout --beam 4 --goal-on-dough --out docs/results/planners/cem_beam4_start_yaw4_goal_on_dough_k10.json
    python docs/results/relaxed_task.py --goal-on-dough --out docs/results/planners/cem_goal_on_dough_k10.json
    python docs/results/relaxed_task.py --start-yaws 4 --choose rollout --beam 8 --keep 2 --goal-on-dough --out docs/results/planners/cem_beam8_keep2_start_yaw4_goal_on_dough_k10.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dgform.sim.config import SimConfig
from dgform.task.episode import RELEASE_STEPS, HorizonOutcome, run_episode
from dgform.task.planners.beam import run_beam_episode, widen
from dgform.task.planners.sampling import SamplingPlanner
from dgform.task.splits import draw_split


class DecisionYawPlanner(SamplingPlanner):
    """The sampling planner, choosing each rollout's start yaw among ``yaws`` (radians) by the best
    first decision it finds from each; the rest of the rollout is the default planner's."""

    def __init__(self, yaws: np.ndarray):
        super().__init__()
        self.yaws, self.picks, self._rollout_start = yaws, [], False

    def run_horizon(self, world, horizon, step0, on_step=None) -> HorizonOutcome:
        self._rollout_start = True
        return super().run_horizon(world, horizon, step0, on_step)

    def decide(self, world, steps, env_ids=None) -> np.ndarray:
        if not self._rollout_start:
            return super().decide(world, steps, env_ids)
        self._rollout_start = False
        pin, ids = world.env.pin, np.arange(world.n_envs)
        centre, warm = pin.centre.copy(), self._mean
        tries = []
        for yaw in self.yaws:
            self._mean = None if warm is None else warm.copy()
            pin.set(ids, centre, np.full(len(ids), yaw))
            first = super().decide(world, steps, env_ids)
            tries.append((self.cost.predicted[-1].copy(), first, self._mean.copy()))
        pick = np.argmax([t[0] for t in tries], axis=0)
        pin.set(ids, centre, self.yaws[pick])
        self._mean = np.stack([tries[p][2][b] for b, p in enumerate(pick)])
        self.picks.append(pick.tolist())
        return np.stack([tries[p][1][:, b] for b, p in enumerate(pick)], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start-yaws", type=int, default=1, help="start yaws to choose among (1: the task's 0)")
    ap.add_argument("--choose", choices=("decision", "rollout"), default="decision")
    ap.add_argument("--goal-on-dough", action="store_true")
    ap.add_argument("--beam", type=int, default=1, help="copies per scene, the best kept after each rollout")
    ap.add_argument("--keep", type=int, default=1, help="lineages kept per scene after each rollout (dgform solve --keep)")
    ap.add_argument("--horizons", type=int, default=10)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.choose == "rollout" and args.beam < args.start_yaws:
        ap.error("--choose rollout starts one copy per yaw: --beam must be at least --start-yaws")
    if args.choose == "decision" and args.start_yaws > 1 and args.beam > 1:
        ap.error("--choose decision runs without a beam")
    sim = SimConfig.preset("quick")
    draw, out = draw_split("all", args.scenes, 0, None), {}
    if args.goal_on_dough:
        draw, moved = draw.goals_on_dough(sim)
        out["goal_moved_m"] = moved.tolist()
    yaws = np.pi * np.arange(args.start_yaws) / args.start_yaws
    by_decision = args.start_yaws > 1 and args.choose == "decision"
    planner = DecisionYawPlanner(yaws) if by_decision else SamplingPlanner()
    world = (widen(draw, args.beam) if args.beam > 1 else draw).world(sim)
    t0 = time.perf_counter()
    if args.beam > 1:
        result, kept = run_beam_episode(world, planner, args.beam, args.horizons, sim.horizon,
                                        release_steps=RELEASE_STEPS, start_yaws=None if by_decision else yaws, keep=args.keep)
        out["kept_copy"] = kept.tolist()
    else:
        result = run_episode(world, planner, args.horizons, sim.horizon, release_steps=RELEASE_STEPS)
    wall = time.perf_counter() - t0
    out.update({
        "start_yaws_deg": np.degrees(yaws).tolist(), "choose": args.choose, "goal_on_dough": args.goal_on_dough,
        "beam": args.beam, "keep": args.keep, "wall_s": wall, "wall_s_per_horizon": wall / (args.scenes * args.horizons),
        "sim_steps": int(planner.cost.sim_steps), "start_shape_iou": float(result.start["shape_iou"].mean()),
        **{f"{key}_per_horizon": [float(h[key].mean()) for h in result.per_horizon]
           for key in ("shape_iou", "normalized_iou", "footprint_iou")},
        "per_scene_iou_per_horizon": np.stack([h["shape_iou"] for h in result.per_horizon], 1).tolist(),
        "start_outside_outline": result.start["outside_outline"].tolist(),
        "final_outside_outline": result.end["outside_outline"].tolist(),
        "released": {key: float(v.mean()) for key, v in result.released.items()},
        **({"picked_yaw_index": planner.picks} if by_decision else {}),
    })
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps({k: out[k] for k in ("wall_s", "shape_iou_per_horizon", "normalized_iou_per_horizon", "released")}))


if __name__ == "__main__":
    main()

"""How much of a teacher's action the student's observation can predict: behaviour cloning of each
demonstration set with the student's network, scored on demonstrations it was not fitted on.

A student that observes the dough's 9-node graph can copy a teacher only as far as the teacher's
action is a function of that graph. The graph-reading expert decides from the graph alone; the
sampling planner decides from the simulator's true state (privileged). For each set (``demos/expert``,
``demos/planner``: 16 demonstrations each, the same recording path through CURI's head camera) the
policy network of DGform-il (the heterogeneous GCN and its head, as ``dgform bench imitation`` fits
it) is fitted by behaviour cloning to the actions of 12 demonstrations and scored on the other 4, in
4 folds, with 4, 8 and all 12 of them fitted. ``unexplained_var`` is the squared error of the policy's mean over the actions' variance (0:
the teacher reproduced, 1: no better than the actions' mean); ``held_out`` is on the unseen
demonstrations, the share of the teacher a student could at best learn from such data.

Then the planner against itself: on 16 train scenes over 2 rollouts, every state where the default
planner decides is searched twice more by each labeller (the default planner's search, and the DAgger
teacher's), from the true state; the share of the actions' variance between two such searches is
what no student can learn, whatever it observes.

    python docs/results/teacher_predictability.py --out docs/results/teacher_predictability.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from dgform.learn.checkpoint import build_agent
from dgform.learn.cloning import CloningStudy, _fit, _squared_error, _train_config
from dgform.learn.config import DaggerConfig
from dgform.learn.imitation import DemoSampler, load_demos
from dgform.sim.config import SimConfig
from dgform.task.config import TaskConfig
from dgform.task.episode import run_episode
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.splits import draw_train


def folds(n: int, k: int, seed: int) -> list[np.ndarray]:
    """k disjoint held-out sets of demonstration indices covering all n."""
    return np.array_split(np.random.default_rng(seed).permutation(n), k)


def predictability(root: str, k: int, fit_demos: list[int], steps: int, seed: int) -> dict:
    """Per fold and number of fitted demonstrations: pairs, the unexplained variance on the fitted
    demonstrations and on the fold's held-out ones."""
    study = CloningStudy(seed=seed)
    cfg = _train_config(study)
    demos = load_demos(root)
    rows = []
    for f, held in enumerate(folds(len(demos), k, seed)):
        test_set = DemoSampler.from_demos([demos[i] for i in held], 1, seed, cfg.task.action)
        rest = [d for i, d in enumerate(demos) if i not in held]
        for n in fit_demos:
            fit_set = DemoSampler.from_demos(rest[:n], 1, seed, cfg.task.action)
            torch.manual_seed(seed + f)
            agent = build_agent(cfg)
            opt = torch.optim.Adam(agent.parameters(), lr=study.learning_rate)
            fitted = _fit(agent, opt, fit_set.obs, fit_set.actions, steps, study.batch, seed + f)
            with torch.no_grad():
                held_out = float(_squared_error(agent, test_set.obs, test_set.actions) / test_set.actions.var(0).sum())
            rows.append({"fold": f, "fit_demos": n, "fit_pairs": fit_set.n_pairs, "held_out_pairs": test_set.n_pairs,
                         "fitted": fitted, "held_out": held_out})
            print(f"{root} {rows[-1]}", flush=True)
    summary = {}
    for n in fit_demos:
        sel = [r for r in rows if r["fit_demos"] == n]
        summary[str(n)] = {key: {"mean": float(np.mean([r[key] for r in sel])), "std": float(np.std([r[key] for r in sel]))}
                           for key in ("fitted", "held_out")}
    return {"demos": root, "n_demos": len(demos), "folds": rows, "by_fit_demos": summary}


class LabelledSearch(SamplingPlanner):
    """The default planner rolling train scenes, each of its decisions' states searched again twice
    by every labeller (without warm start, as the DAgger teacher labels a visited state)."""

    def __init__(self, labellers: dict[str, SamplingPlanner]):
        super().__init__()
        self.labellers, self.labels = labellers, {name: [] for name in labellers}

    def decide(self, world, steps, env_ids=None):
        ids = np.arange(world.n_envs)
        for name, labeller in self.labellers.items():
            self.labels[name].append([labeller.decide(world, steps, env_ids=ids)[0] for _ in range(2)])
        return super().decide(world, steps, env_ids)


def planner_self_consistency(scenes: int, horizons: int, seed: int, labellers: dict[str, CEMConfig] | None = None) -> dict:
    """How much of the planner's action its own search repeats from the same true state: the variance
    between two independent searches (half their squared difference) over the actions' variance, per
    labeller. No student can predict the part of a label that another search of the same state
    would not repeat, whatever it observes."""
    dagger = DaggerConfig()
    labellers = labellers or {
        "default planner (16 candidates, 2 rounds)": CEMConfig(seed=seed + 1),
        f"DAgger teacher ({dagger.planner_candidates} candidates, {dagger.planner_rounds} round)":
            CEMConfig(candidates=dagger.planner_candidates, rounds=dagger.planner_rounds,
                      release_steps=dagger.planner_release_steps, outside_weight=dagger.planner_outside_weight,
                      seed=seed + 2)}
    sim = SimConfig.preset("quick")
    world = draw_train(TaskConfig(), scenes, 0, np.random.default_rng(seed)).world(sim)
    actor = LabelledSearch({name: SamplingPlanner(c) for name, c in labellers.items()})
    run_episode(world, actor, horizons, sim.horizon)
    out = {"scenes": scenes, "horizons": horizons, "states": scenes * len(next(iter(actor.labels.values())))}
    for name, pairs in actor.labels.items():
        a = np.asarray(pairs)  # [decisions, 2, B, 3] pin actions (roll, yaw, height) in [-1, 1]
        first, second = a[:, 0].reshape(-1, 3), a[:, 1].reshape(-1, 3)
        between = 0.5 * ((first - second) ** 2).sum(-1).mean()
        total = np.concatenate([first, second]).var(0).sum()
        out[name] = {"unrepeated_var": float(between / total), "per_axis": (0.5 * ((first - second) ** 2).mean(0)
                                                                           / np.concatenate([first, second]).var(0)).tolist()}
        print(f"{name}: share of the action variance another search of the same state does not repeat "
              f"{out[name]['unrepeated_var']:.3f}", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="*", default=["demos/expert", "demos/planner"])
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--fit-demos", type=int, nargs="+", default=[4, 8, 12],
                    help="demonstrations fitted per fold (at most n_demos - n_demos / folds)")
    ap.add_argument("--steps", type=int, default=3000, help="gradient steps of behaviour cloning per fold")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--consistency-scenes", type=int, default=16, help="train scenes the planner's self-consistency is measured on (0: skip)")
    ap.add_argument("--consistency-horizons", type=int, default=2)
    ap.add_argument("--labeller", type=int, nargs=2, action="append", metavar=("CANDIDATES", "ROUNDS"),
                    help="measure this search's self-consistency instead of the default and DAgger labellers (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    t0 = time.perf_counter()
    out = {"steps": args.steps, "sets": [predictability(s, args.folds, args.fit_demos, args.steps, args.seed) for s in args.sets]}
    if args.consistency_scenes:
        labellers = None if args.labeller is None else {
            f"{c} candidates, {r} rounds": CEMConfig(candidates=c, rounds=r, seed=args.seed + 3 + i)
            for i, (c, r) in enumerate(args.labeller)}
        out["self_consistency"] = planner_self_consistency(args.consistency_scenes, args.consistency_horizons,
                                                           args.seed, labellers)
    out["wall_s"] = time.perf_counter() - t0
    args.out.write_text(json.dumps(out, indent=1))
    for s in out["sets"]:
        for n, row in s["by_fit_demos"].items():
            print(f"{s['demos']}, {n} demonstrations fitted: unexplained variance fitted {row['fitted']['mean']:.3f}, "
                  f"held out {row['held_out']['mean']:.3f} +- {row['held_out']['std']:.3f}")


if __name__ == "__main__":
    main()

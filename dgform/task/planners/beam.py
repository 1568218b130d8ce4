"""A search over whole episodes, rollout by rollout (privileged): each scene is rolled in ``width``
copies at once by the sampling planner (one batched world; every copy draws its own candidates), and
after every rollout the copy that ends closest to the goal is copied onto the others on the device,
warm start included, so the next rollout searches onward from the best dough so far; with
``keep`` > 1 the best few go on, each in some of the copies (a beam over whole rollouts).

Why: per decision, more search does not help (32 candidates or lookahead 2 are no better than 16 and
1), but the same planner's whole episodes on one scene differ by up to 0.5 shape IoU; ``--restarts``
keeps the best of independent episodes at the end, the beam keeps the best after every rollout.
"Closest" is the planner's objective at the rollout's end without its tie-breaking loss term: shape
IoU minus ``outside_weight`` times the share of dough past the goal's outline.

``start_yaws`` relaxes one limit of the task: the copies of a scene start every rollout at different
pin yaws (the task resets the pin to yaw 0), as a person turns the pin or the dough between strokes.
A pin at yaw 0 rolls along one board axis and spreads the dough along it; with 4 start yaws the
beam of 4 reached 0.673 normalised IoU at K = 10 against the beam of 3's 0.606
(docs/results/planners.md). What it reaches is not reachable by a policy of the task.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dgform.task.episode import EpisodeResult, HorizonOutcome, run_episode
from dgform.task.planners.sampling import SamplingPlanner
from dgform.task.splits import SplitDraw
from dgform.task.world import World


def widen(draw: SplitDraw, width: int) -> SplitDraw:
    """``draw`` with every scene (its seed, camera and goal) repeated ``width`` times in a row."""
    return dataclasses.replace(draw, scene_seeds=np.repeat(draw.scene_seeds, width),
                               cameras=[c for c in draw.cameras for _ in range(width)],
                               goals=[g for g in draw.goals for _ in range(width)])


class TurnedCopies:
    """``planner`` with copy w of every scene starting each rollout at ``yaws[w % len(yaws)]`` (rad)."""

    def __init__(self, planner: SamplingPlanner, yaws: np.ndarray, width: int):
        self.planner, self.name = planner, planner.name
        self.copy_yaws = np.asarray(yaws, dtype=np.float64)[np.arange(width) % len(yaws)]

    def act(self, world: World, step: int) -> np.ndarray:
        return self.planner.act(world, step)

    def run_horizon(self, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
        turn_pins(world, np.tile(self.copy_yaws, world.n_envs // len(self.copy_yaws)))
        return self.planner.run_horizon(world, horizon, step0, on_step)


def turn_pins(world: World, yaws: np.ndarray) -> None:
    """Every env's pin turned in place to ``yaws`` [B] (rad), e.g. where the task's reset left it."""
    pin = world.env.pin
    pin.set(np.arange(world.n_envs), pin.centre.copy(), np.asarray(yaws, dtype=np.float64))


def run_beam_episode(world: World, planner: SamplingPlanner, width: int, horizons: int, horizon: int,
                     on_step=None, release_steps: int = 0,
                     start_yaws: np.ndarray | None = None, keep: int = 1) -> tuple[EpisodeResult, np.ndarray]:
    """K = ``horizons`` rollouts of ``world``'s scenes, each held ``width`` times in a row (``widen``).
    After every rollout the ``keep`` copies of a scene closest to the goal go on, each continued by
    some of the others (``lineage_parents``: with start yaws and width = keep x yaws every lineage
    tries every yaw), so a lineage that looked worse after a rollout can still end best.
    Returns the kept path's episode over the scenes alone (the lineage of the copy that ends best,
    traced back: what executing its rollouts in the task gives, each starting from the state the
    last one left) and which copy ran each of its rollouts, [K, scenes]. ``start_yaws`` (rad): copy
    w starts each rollout at ``start_yaws[w % n]`` instead of the task's yaw 0 (a relaxed task)."""
    W = width
    if world.n_envs % W:
        raise ValueError(f"{world.n_envs} envs do not hold scenes {W} times each")
    if not 1 <= keep <= W:
        raise ValueError(f"keep must lie in [1, {W}], got {keep}")
    B = world.n_envs // W
    weight = planner.cfg.outside_weight
    parents: list[np.ndarray] = []  # per rollout [B, W]: the copy whose state copy w went on from
    final_best = np.zeros(B, dtype=np.int64)

    def keep_best(k: int, out: HorizonOutcome) -> None:
        objective = (out.metrics["shape_iou"] - weight * out.metrics["outside_outline"]).reshape(B, W)
        best_first = np.argsort(-objective, axis=1, kind="stable")[:, :keep]
        final_best[:] = best_first[:, 0]
        if k == horizons - 1:  # the last rollout's copies keep their own states (their released scores)
            return
        parent = lineage_parents(best_first, W, 1 if start_yaws is None else len(start_yaws))
        parents.append(parent)
        src = (np.arange(B)[:, None] * W + parent).ravel()
        dst = np.arange(B * W)
        moved = src != dst
        world.copy_envs(src[moved], dst[moved])
        planner.copy_warm_start(src[moved], dst[moved])

    policy = planner if start_yaws is None else TurnedCopies(planner, start_yaws, W)
    wide = run_episode(world, policy, horizons, horizon, on_step=on_step, on_horizon=keep_best,
                       release_steps=release_steps)
    kept = np.empty((horizons, B), dtype=np.int64)
    kept[-1] = final_best
    for k in range(horizons - 2, -1, -1):  # copy kept[k + 1] ran rollout k + 1 from its parent's state
        kept[k] = parents[k][np.arange(B), kept[k + 1]]
    return kept_path(wide, kept, W), kept


def lineage_parents(best_first: np.ndarray, width: int, classes: int = 1) -> np.ndarray:
    """Which copy each of a scene's ``width`` copies continues, [B, width], given the copies that go
    on, best first [B, keep]: those stay where they are (so no copy is both read and written), and
    the others take them up class by class (copy w's class is w mod ``classes``, its start yaw), the
    lineages missing from a class first, best first; with width = keep x classes every lineage then
    has one copy of every class."""
    B, keep = best_first.shape
    parent = np.full((B, width), -1, dtype=np.int64)
    for b in range(B):
        parent[b, best_first[b]] = best_first[b]
        for c in range(classes):
            slots = np.arange(c, width, classes)
            taken = parent[b, slots] >= 0
            free, present = slots[~taken], set(parent[b, slots[taken]].tolist())
            order = [copy for copy in best_first[b] if copy not in present] + list(best_first[b])
            parent[b, free] = [order[i % len(order)] for i in range(len(free))]
    return parent


def kept_path(wide: EpisodeResult, kept: np.ndarray, width: int) -> EpisodeResult:
    """The episode of ``wide`` (scenes held ``width`` times) along the copies ``kept`` [K, scenes]
    after each rollout: rollout k of scene b is copy ``kept[k, b]``'s."""
    B = kept.shape[1]
    rows = np.arange(B) * width
    at = [rows + kept[k] for k in range(len(kept))]

    def env(d: dict[str, np.ndarray], ids: np.ndarray) -> dict[str, np.ndarray]:
        return {key: value[ids] for key, value in d.items()}

    horizons = [HorizonOutcome(o.rewards[:, ids], o.executed[:, ids], env(o.metrics, ids), o.detail,
                               None if o.commands is None else o.commands[:, ids])
                for o, ids in zip(wide.horizons, at)]
    returns = np.sum([o.rewards.sum(axis=0) for o in horizons], axis=0)
    return EpisodeResult(returns, env(wide.start, rows), env(wide.end, at[-1]),
                         [env(s, ids) for s, ids in zip(wide.per_horizon, at)], horizons,
                         [r[ids] for r, ids in zip(wide.paper_returns, at)],
                         None if wide.released is None else env(wide.released, at[-1]))

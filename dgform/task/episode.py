"""The episode, owned by the task: K short horizons of H steps, the pin reset after each, the return
summed, and the shape scores taken at the end of every horizon. Evaluation, the benchmarks, the
planners, recording and the app all run their policies through ``run_episode``.

A policy is anything with ``act(world, step) -> command`` (observation -> command, one step), where a
command is handle targets [B, 2, 3] (the action semantics of every learned policy) or low-level pin
actions [B, 3] (roll, yaw, height in [-1, 1]: the planners'); ``step`` counts from the episode's
start. A policy that acts on a whole horizon at once (DGform's model-based rollout: H waypoints from
one observation) also has the batched form ``run_horizon(world, horizon, step0) -> HorizonOutcome``,
which ``run_episode`` prefers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from dgform.sim.metrics.shape_score import footprint_iou, ideal_shape_iou, normalized_iou
from dgform.task.world import World

SCORE_KEYS = ("shape_iou", "normalized_iou", "footprint_iou", "binary_iou_grid")
"""The shape scores of every horizon's end, headline first (``dgform.sim.metrics.shape_score``)."""
RELEASE_STEPS = 10
"""Steps the pin lifts after an evaluated episode before its ``released`` scores are taken (10 x 5 mm:
clear of the dough)."""


@runtime_checkable
class Policy(Protocol):
    name: str

    def act(self, world: World, step: int) -> np.ndarray:
        """Handle targets [B, 2, 3] or pin actions [B, 3] for the current state of ``world``."""


@dataclass
class HorizonOutcome:
    """One short horizon of B envs: per-step rewards [H, B], the handle poses after each step
    [H, B, 2, 7] (the executed waypoints ``dgform plan`` reads), the metrics at its end, and
    whatever the policy kept of it (``detail``: the learner's segment, a planner's cost)."""

    rewards: np.ndarray
    executed: np.ndarray
    metrics: dict[str, np.ndarray]
    detail: Any = None
    commands: np.ndarray | None = None
    """What the policy commanded per step, [H, B, 2, 3] handle targets or [H, B, 3] pin actions."""


def step_world(world: World, command: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Execute one command: handle targets [B, 2, 3] or pin actions [B, 3]."""
    command = np.asarray(command, dtype=np.float64)
    return world.step_pin(command) if command.ndim == 2 else world.step(command)


def run_steps(policy: Policy, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
    """One short horizon of a step-by-step policy."""
    rewards, executed, commands, m = [], [], [], {}
    for t in range(horizon):
        command = np.asarray(policy.act(world, step0 + t), dtype=np.float64)
        r, m = step_world(world, command)
        rewards.append(r), executed.append(world.env.handle_poses()), commands.append(command)
        if on_step is not None:
            on_step(t + 1, horizon)
    return HorizonOutcome(np.stack(rewards), np.stack(executed), m, commands=np.stack(commands))


def run_horizon(policy: Policy, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
    """One short horizon of ``policy``, in its batched form where it has one (the pin is not reset)."""
    batched = getattr(policy, "run_horizon", None)
    if batched is not None:
        return batched(world, horizon, step0, on_step)
    return run_steps(policy, world, horizon, step0, on_step)


def shape_scores(world: World, start_shape_iou: np.ndarray, metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The scores of ``SCORE_KEYS`` per env, from a horizon's end ``metrics`` and the episode's start."""
    cfg = world.env.cfg
    ideal = ideal_shape_iou(world.goals)
    return {
        "shape_iou": metrics["shape_iou"],
        "normalized_iou": normalized_iou(start_shape_iou, metrics["shape_iou"], ideal),
        "footprint_iou": footprint_iou(world.env.particles(), world.goals, cfg.domain_half_m, cfg.scene.volume_m3),
        "binary_iou_grid": metrics["binary_iou_grid"],
    }


@dataclass
class EpisodeResult:
    """What an episode did, per env: the return, the metrics at its start and end, the shape scores
    after every horizon, the horizons' outcomes (``executed``: the handle poses [K, H, B, 2, 7])."""

    returns: np.ndarray
    start: dict[str, np.ndarray]
    end: dict[str, np.ndarray]
    per_horizon: list[dict[str, np.ndarray]] = field(default_factory=list)
    horizons: list[HorizonOutcome] = field(default_factory=list)
    paper_returns: list[np.ndarray] = field(default_factory=list)
    """PlasticineLab's return (``World.paper_return``) after each horizon."""
    released: dict[str, np.ndarray] | None = None
    """The shape scores once the pin has lifted off after the last horizon (``release_steps``): the
    dough a person sees when the robot lets go; a dough held pressed springs back."""

    @property
    def executed(self) -> np.ndarray:
        return np.stack([h.executed for h in self.horizons])

    def scores_after(self, k: int) -> dict[str, np.ndarray]:
        """The shape scores after ``k`` horizons (1-based)."""
        return self.per_horizon[k - 1]


def run_episode(world: World, policy: Policy, horizons: int, horizon: int,
                on_step: Callable[[int, int], None] | None = None,
                on_horizon: Callable[[int, HorizonOutcome], None] | None = None,
                release_steps: int = 0) -> EpisodeResult:
    """K = ``horizons`` short horizons of ``horizon`` steps of ``policy`` in ``world``'s current
    scenes, the pin reset over the dough after each (as in the paper and on the robot).

    ``on_step(done, total)`` reports progress in steps; ``on_horizon(k, outcome)`` sees each horizon
    before the pin is reset. ``release_steps`` > 0: after the last horizon the pin lifts for that many
    steps and ``released`` holds the shape scores then (the pin is not reset after it)."""
    start = world.metrics()
    returns = np.zeros(world.n_envs)
    result = EpisodeResult(returns, start, start)
    total = horizons * horizon
    for k in range(horizons):
        step_cb = None if on_step is None else (lambda s, n, k=k: on_step(k * horizon + s, total))
        out = run_horizon(policy, world, horizon, k * horizon, step_cb)
        returns += out.rewards.sum(axis=0)
        result.horizons.append(out)
        result.per_horizon.append(shape_scores(world, start["shape_iou"], out.metrics))
        result.end = out.metrics
        result.paper_returns.append(world.paper_return.copy())
        if on_horizon is not None:
            on_horizon(k, out)
        if k == horizons - 1 and release_steps > 0:
            world.env.lift_pin(release_steps)
            result.released = shape_scores(world, start["shape_iou"], world.metrics())
            return result
        world.reset_pin()
    return result


def _pick(arrays: list[np.ndarray], pick: np.ndarray, axis: int) -> np.ndarray:
    """Per env ``b`` (along ``axis``), the entry of ``arrays[pick[b]]``."""
    stacked = np.moveaxis(np.stack(arrays), axis + 1, 1)  # [R, B, ...]
    return np.moveaxis(stacked[pick, np.arange(len(pick))], 0, axis)


def best_per_env(results: list[EpisodeResult], key: str = "shape_iou") -> tuple[EpisodeResult, np.ndarray]:
    """Per env, the episode of ``results`` (the same scenes searched independently) that ends with the
    best ``key`` once the pin has lifted off (else after its last horizon), and which one each env
    took: what a privileged planner that searches whole episodes several times would execute."""
    final = np.stack([(r.released if r.released is not None else r.per_horizon[-1])[key] for r in results])
    pick = final.argmax(axis=0)

    def scores(dicts: list[dict]) -> dict[str, np.ndarray]:
        return {k: _pick([d[k] for d in dicts], pick, 0) for k in dicts[0]}

    horizons = []
    for k in range(len(results[0].horizons)):
        outs = [r.horizons[k] for r in results]
        commands = None if outs[0].commands is None else _pick([o.commands for o in outs], pick, 1)
        horizons.append(HorizonOutcome(_pick([o.rewards for o in outs], pick, 1), _pick([o.executed for o in outs], pick, 1),
                                       scores([o.metrics for o in outs]), commands=commands))
    released = None if any(r.released is None for r in results) else scores([r.released for r in results])
    best = EpisodeResult(_pick([r.returns for r in results], pick, 0), scores([r.start for r in results]),
                         scores([r.end for r in results]),
                         [scores([r.per_horizon[k] for r in results]) for k in range(len(results[0].per_horizon))],
                         horizons, [_pick([r.paper_returns[k] for r in results], pick, 0)
                                    for k in range(len(results[0].paper_returns))], released)
    return best, pick

"""The sampling planner: cross-entropy search over the batched simulator with the true state.

Every decision, each scene's whole state is copied on the device to ``candidates`` envs of one
``DoughEnv``; each candidate holds one low-level pin action (roll, yaw, height) for ``hold`` steps
(``lookahead`` such decisions in a row), and is scored by the shape it leaves. ``rounds`` rounds
refit a Gaussian to the ``elites`` best; the best candidate seen wins, its first decision is executed
in the task, and the next decision starts from the winner's remaining actions (warm start). The
first candidate of every round is the current mean, so more candidates never score worse; the second
lifts the pin straight up (``lift_candidate``), so that when every rolling candidate would leave a
worse shape the planner leaves the dough as it is instead of rolling on.

Score, after each candidate has lifted the pin for ``release_steps`` (the shape the dough keeps, not the
one it holds while pressed): the headline ``shape_iou`` plus ``loss_weight`` times the share of the episode's initial task
loss removed (it orders candidates that leave the shape score where it was, e.g. while pressing a
dough still taller than the goal), minus ``outside_weight`` times the share of dough outside the
goal's outline (a pin cannot gather it back, so a greedy search must not trade it for a flatter dough now).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dgform.core.errors import require
from dgform.sim.env import DoughEnv
from dgform.sim.metrics.scores import evaluate
from dgform.sim.mpm.state_copy import copy_envs
from dgform.sim.pin import LIFT
from dgform.task.episode import HorizonOutcome
from dgform.task.world import World
from dgform.core.timing import section


@dataclass(frozen=True)
class CEMConfig:
    candidates: int = 16
    """Candidate action sequences per scene and round."""
    rounds: int = 2
    """Sampling rounds per decision (1: no refinement)."""
    elites: int | None = None
    """Best candidates the next round's Gaussian is fitted to; None: a quarter of them (at least 1)."""
    hold: int = 5
    """Steps each decision's action is held (and executed)."""
    lookahead: int = 1
    """Decisions each candidate simulates; only the first is executed."""
    init_mean: tuple[float, float, float] = (0.0, 0.0, -0.5)
    """Where the search starts in a fresh episode (roll, yaw, height): pressing down."""
    init_std: float = 0.7
    min_std: float = 0.05
    loss_weight: float = 0.05
    outside_weight: float = 1.0
    """Subtracted from a candidate's score per unit share of dough pushed outside the goal's outline
    (``outside_outline``): a pin only spreads dough, so what goes past the outline stays there. With
    lookahead 1 on the 8 held-out ``all`` scenes, 1.0 against 0: shape IoU 0.698 vs 0.621 at K = 10
    (docs/results/planners.md)."""
    release_steps: int = 5
    """Steps each candidate then lifts the pin before it is scored: the shape the dough keeps once the
    pin has left it, not the one it holds while pressed (a pressed dough springs back: on the app's
    reference box the planner's 0.524 fell to 0.468 after lifting, a policy's 0.570 to 0.561)."""
    lift_candidate: bool = True
    """Candidate 2 of every round (with at least 2) lifts the pin at full speed, rolling and turning
    nothing, so a dough every rolling candidate would make worse is left as it is (a dough already in
    its goal's shape: tests/test_planner_sampling.py). What stopped the planner over-rolling on the
    app's reference box (0.720 after 3 rollouts, 0.619 after 10) was ``release_steps``."""
    seed: int = 0

    def __post_init__(self) -> None:
        o = "CEMConfig"
        for name in ("candidates", "rounds", "hold", "lookahead"):
            require(isinstance(getattr(self, name), int) and getattr(self, name) >= 1, o, name, "must be an int >= 1")
        require(isinstance(self.release_steps, int) and self.release_steps >= 0, o, "release_steps",
                "must be an int >= 0")
        require(self.elites is None or 1 <= self.elites <= self.candidates, o, "elites",
                "must lie in [1, candidates]")
        require(self.outside_weight >= 0, o, "outside_weight", "must be >= 0")
        require(self.init_std > 0 and self.min_std > 0, o, "init_std/min_std", "must be > 0")
        require(all(-1 <= m <= 1 for m in self.init_mean), o, "init_mean", "must lie in [-1, 1]")


@dataclass
class PlanCost:
    """What planning cost: simulator steps of single envs (a batched step of n envs counts n), wall time."""

    sim_steps: int = 0
    wall_s: float = 0.0
    decisions: int = 0
    predicted: list[np.ndarray] = field(default_factory=list)
    """The winning candidates' scores per decision (what executing them in the task then gives)."""


class SamplingPlanner:
    """CEM with the simulator's true state (privileged). ``run_horizon`` is its episode form."""

    name = "cem"

    def __init__(self, cfg: CEMConfig = CEMConfig()):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.cost = PlanCost()
        self._mean: np.ndarray | None = None
        self._scratch: DoughEnv | None = None

    def reset(self) -> None:
        """Forget the warm start: the next decision searches from ``init_mean`` (a new episode)."""
        self._mean = None

    def copy_warm_start(self, src: np.ndarray, dst: np.ndarray) -> None:
        """Env ``src[i]``'s warm start onto env ``dst[i]`` (their states were copied: ``World.copy_envs``)."""
        if self._mean is not None:
            self._mean[dst] = self._mean[src]

    def prepare(self, env: DoughEnv, scenes: int = 1) -> None:
        """Allocate the candidates' simulator for ``scenes`` scenes of ``env`` now: Taichi allocates
        fields on the main thread only, so an app whose jobs run on threads prepares it at start-up."""
        self._candidates_env(env, scenes)

    def _candidates_env(self, env: DoughEnv, scenes: int) -> DoughEnv:
        n = scenes * self.cfg.candidates
        if self._scratch is None or self._scratch.n_envs != n or self._scratch.cfg != env.cfg:
            self._scratch = DoughEnv(env.cfg, n)
        return self._scratch

    def act(self, world: World, step: int) -> np.ndarray:
        """One decision's first action [B, 3] (the step-by-step form; ``run_horizon`` holds it)."""
        return self.decide(world, self.cfg.hold)[0]

    def run_horizon(self, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
        rewards, executed, commands, m = [], [], [], {}
        while len(rewards) < horizon:
            for a in self.decide(world, min(self.cfg.hold, horizon - len(rewards))):
                r, m = world.step_pin(a)
                rewards.append(r), executed.append(world.env.handle_poses()), commands.append(a)
                if on_step is not None:
                    on_step(len(rewards), horizon)
        return HorizonOutcome(np.stack(rewards), np.stack(executed), m, detail=self.cost, commands=np.stack(commands))

    def _score(self, env: DoughEnv, goals: list, l0: np.ndarray) -> np.ndarray:
        with section("metrics"):
            m = evaluate(env, goals)
        return (m["shape_iou"] + self.cfg.loss_weight * (1.0 - m["loss"] / np.maximum(l0, 1e-12))
                - self.cfg.outside_weight * m["outside_outline"])

    def decide(self, world: World, steps: int, env_ids: np.ndarray | None = None) -> np.ndarray:
        """Search from the world's current state; the chosen actions [steps, B, 3] of the first decision.
        ``env_ids``: decide for these envs only (no warm start: a teacher labelling visited states)."""
        cfg, t0 = self.cfg, time.perf_counter()
        ids = np.arange(world.n_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        B, N, L = len(ids), cfg.candidates, cfg.lookahead
        scratch = self._candidates_env(world.env, B)
        goals = [world.goals[i] for i in ids for _ in range(N)]
        l0 = np.repeat(world.l0[ids], N)
        start = np.tile(np.asarray(cfg.init_mean, float), (B, L, 1))
        warm = env_ids is None and self._mean is not None and self._mean.shape[0] == B
        mean, std = (self._mean.copy() if warm else start), np.full((B, L, 3), cfg.init_std)
        best_score, best_seq = np.full(B, -np.inf), mean.copy()
        for _ in range(cfg.rounds):
            with section("optimiser"):
                seqs = np.clip(mean[:, None] + std[:, None] * self.rng.standard_normal((B, N, L, 3)), -1.0, 1.0)
                seqs[:, 0] = mean  # the mean itself is always a candidate
                if cfg.lift_candidate and N >= 2:
                    seqs[:, 1] = LIFT
            with section("copy"):
                copy_envs(world.env, np.repeat(ids, N), scratch, np.arange(B * N))
            with section("sim"):
                for l in range(L):
                    for _ in range(steps if l == 0 else cfg.hold):
                        scratch.step_lowlevel(seqs[:, :, l].reshape(B * N, 3))
                        self.cost.sim_steps += B * N
                scratch.lift_pin(cfg.release_steps)
                self.cost.sim_steps += B * N * cfg.release_steps
            score = self._score(scratch, goals, l0).reshape(B, N)
            with section("optimiser"):
                order = np.argsort(-score, axis=1, kind="stable")
                top = order[:, 0]
                better = score[np.arange(B), top] > best_score
                best_score[better] = score[np.arange(B), top][better]
                best_seq[better] = seqs[np.arange(B), top][better]
                n_elites = cfg.elites or max(1, N // 4)
                elites = np.take_along_axis(seqs, order[:, :n_elites, None, None], axis=1)
                mean, std = elites.mean(axis=1), np.maximum(elites.std(axis=1), cfg.min_std)
        if env_ids is None:
            self._mean = np.concatenate([best_seq[:, 1:], best_seq[:, -1:]], axis=1)  # warm start
        self.cost.decisions += 1
        self.cost.predicted.append(best_score.copy())
        self.cost.wall_s += time.perf_counter() - t0
        return np.repeat(best_seq[None, :, 0], steps, axis=0)

"""Gradient planner (privileged, simulation only: it reads the simulator's true state).

PlasticineLab's recipe for its rolling tasks: Adam on the open-loop low-level action sequence of a
horizon, the gradient of the task loss at the horizon's end coming from the differentiable MLS-MPM
(``dgform.sim.mpm.differentiable``). ``AdamPlanner.plan`` copies one env's state on the device, optimises
``horizon_steps`` actions at a time (a longer request is split into horizons, each starting from the
state the previous one's best actions reach in the differentiable solver), and returns the best
sequence found; the env itself is not stepped.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.core.errors import InputError
from dgform.sim.goals import Goal
from dgform.task.planners.sampling import PlanCost

InitKind = Literal["zero", "random"]


@dataclass(frozen=True)
class AdamPlannerConfig:
    iterations: int = 20
    """Gradient evaluations (forward + backward) per horizon."""
    learning_rate: float = 0.1
    """Adam's step, in action units (actions lie in [-1, 1])."""
    init: InitKind = "zero"
    """Initial actions: all zero, or uniform in +-init_scale."""
    init_scale: float = 0.3
    horizon_steps: int = 5
    """Steps optimised together; ``plan`` splits longer requests into horizons of this length."""
    precision: Literal["f64", "f32"] = "f64"
    seed: int = 0

    def __post_init__(self) -> None:
        o = "AdamPlannerConfig"
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise InputError(o, "iterations", f"must be an int >= 1, got {self.iterations!r}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise InputError(o, "learning_rate", f"must be finite and > 0, got {self.learning_rate!r}")
        if self.init not in ("zero", "random"):
            raise InputError(o, "init", f"must be 'zero' or 'random', got {self.init!r}")
        if not (math.isfinite(self.init_scale) and 0 <= self.init_scale <= 1):
            raise InputError(o, "init_scale", f"must be in [0, 1], got {self.init_scale!r}")
        if not (isinstance(self.horizon_steps, int) and self.horizon_steps >= 1):
            raise InputError(o, "horizon_steps", f"must be an int >= 1, got {self.horizon_steps!r}")
        if self.precision not in ("f64", "f32"):
            raise InputError(o, "precision", f"must be 'f64' or 'f32', got {self.precision!r}")


class AdamPlanner:
    """Open-loop actions [steps, 3] in [-1, 1] for one env from its current state.

    ``sim_steps`` counts env steps simulated, a backward step counted as one forward step (an
    iteration over h steps costs h forward, h - 1 recomputed, h backward); ``cost`` holds the same
    with wall time, decisions (one per plan) and the best loss of each (``PlanCost.predicted``);
    ``losses`` holds the last plan's task loss per iteration, horizon by horizon (the differentiable
    solver's figures)."""

    def __init__(self, cfg: AdamPlannerConfig = AdamPlannerConfig()):
        self.cfg = cfg
        self.cost = PlanCost()
        self.losses: list[list[float]] = []
        self._rng = np.random.default_rng(cfg.seed)

    @property
    def sim_steps(self) -> int:
        return self.cost.sim_steps

    def _initial(self, h: int) -> np.ndarray:
        if self.cfg.init == "zero":
            return np.zeros((h, 3))
        return self._rng.uniform(-self.cfg.init_scale, self.cfg.init_scale, (h, 3))

    def plan(self, env, env_id: int, goal: Goal, steps: int) -> np.ndarray:
        import torch

        from dgform.sim.mpm import differentiable as mpm_diff

        if not isinstance(steps, (int, np.integer)) or steps < 1:
            raise InputError("AdamPlanner.plan", "steps", f"must be an int >= 1, got {steps!r}")
        if not isinstance(env_id, (int, np.integer)) or not 0 <= env_id < env.n_envs:
            raise InputError("AdamPlanner.plan", "env_id", f"must lie in [0, {env.n_envs}), got {env_id!r}")
        if goal.cfg.n_grid != env.cfg.n_grid or goal.cfg.bound != env.cfg.bound:
            raise InputError("AdamPlanner.plan", "goal", "was made for another simulator grid than the env's")
        t0 = time.perf_counter()
        H = min(self.cfg.horizon_steps, int(steps))
        d = mpm_diff.acquire(env.cfg, H, self.cfg.precision)
        d.set_start(env, int(env_id))
        d.set_goal(goal)
        self.losses = []
        out = []
        left = int(steps)
        while left > 0:
            h = min(H, left)
            best, best_loss, best_is_last = self._initial(h), math.inf, False
            a = torch.tensor(best, dtype=torch.float64, requires_grad=True)
            opt = torch.optim.Adam([a], lr=self.cfg.learning_rate)
            trace = []
            for it in range(self.cfg.iterations + 1):
                x = a.detach().numpy().copy()
                if it < self.cfg.iterations:
                    loss, grad = d.loss_and_grad(x)
                    self.cost.sim_steps += 3 * h - 1
                else:  # the last update's result
                    loss, grad = d.loss_of(x), None
                    self.cost.sim_steps += h
                ok = math.isfinite(loss) and not d.faulted
                trace.append(loss)
                best_is_last = ok and loss < best_loss
                if best_is_last:
                    best, best_loss = x, loss
                if grad is None or not ok or not np.isfinite(grad).all():
                    break
                opt.zero_grad()
                a.grad = torch.from_numpy(grad)
                opt.step()
                with torch.no_grad():
                    a.clamp_(-1.0, 1.0)
            self.losses.append(trace)
            out.append(best)
            left -= h
            if left > 0:  # the next horizon starts where the best actions lead
                if not best_is_last:
                    d.loss_of(best)
                    self.cost.sim_steps += h
                d.advance_start(h, d.end_centre, d.end_yaw)
        self.cost.wall_s += time.perf_counter() - t0
        self.cost.decisions += 1
        self.cost.predicted.append(np.array([min(t) for t in self.losses]))
        return np.clip(np.concatenate(out, axis=0), -1.0, 1.0)


def compare_with_zero(scenes: int = 3, steps: int = 5, preset: str = "quick", **options) -> dict:
    """Task loss and binary IoU in the env after the planner's actions vs after zero actions, per scene
    (default box scenes, seeds 0.., goal: a 0.2 m disc), with the planner's cost."""
    from dgform.core.runtime import init_taichi
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.sim.goals import GoalShape
    from dgform.sim.metrics.scores import evaluate

    cfg = SimConfig.preset(preset)
    init_taichi(cfg.arch)
    goal = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), cfg)
    env = DoughEnv(cfg, n_envs=2)
    planner = AdamPlanner(AdamPlannerConfig(**options))
    rows = []
    for seed in range(scenes):
        env.reset(seeds=[seed, seed])
        start = evaluate(env, goal)
        plan = planner.plan(env, 0, goal, steps)
        for t in range(steps):
            env.step_lowlevel(np.stack([plan[t], np.zeros(3)]))
        m = evaluate(env, goal)
        rows.append({"seed": seed, "start_loss": float(start["loss"][0]), "adam_loss": float(m["loss"][0]),
                     "zero_loss": float(m["loss"][1]), "adam_binary_iou": float(m["binary_iou"][0]),
                     "zero_binary_iou": float(m["binary_iou"][1])})
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "seed"}
    return {"preset": preset, "steps": steps, "config": dataclasses.asdict(planner.cfg), "rows": rows, "mean": mean,
            "sim_steps": planner.sim_steps, "wall_s": planner.cost.wall_s}


if __name__ == "__main__":  # python -m dgform.task.planners.gradient [scenes] [steps] [iterations]
    import json
    import sys

    a = [int(v) for v in sys.argv[1:]]
    print(json.dumps(compare_with_zero(*a[:2], **({"iterations": a[2]} if len(a) > 2 else {})), indent=1))

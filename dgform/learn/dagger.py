"""DAgger with the privileged planner as teacher: the states the policy itself visits, labelled with
the action the sampling planner (which sees the simulator's true state) would take there.

The student observes graphs; the teacher sees the particles (the privileged-teacher /
graph-observing-student recipe). At the start of each short horizon of a training episode, up to
``labels_per_update`` states of the update (envs drawn at random) are handed to the planner before
the policy acts; each label is the handle displacement of the planner's first step, as a
demonstrated action is, paired with the observation the policy sees there (its own goal). The pairs
join the imitation term's demonstrations, so the multiplier logic stays the paper's.

Only training scenes reach the planner: a held-out scene seed is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dgform.core.errors import InputError
from dgform.learn.config import DaggerConfig
from dgform.sim.initial_dough import TEST_SEED_OFFSET
from dgform.sim.pin import handle_poses_of, move_pin, pin_from_handles
from dgform.task.actions import ActionConfig, action_from_handles
from dgform.task.episode import HorizonOutcome
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.world import World


class PlannerLabels:
    """The teacher: labels states of a world with the planner's action, within a budget per update."""

    def __init__(self, cfg: DaggerConfig, action: ActionConfig, seed: int):
        self.cfg, self.action = cfg, action
        self.planner = SamplingPlanner(CEMConfig(candidates=cfg.planner_candidates, rounds=cfg.planner_rounds,
                                                 release_steps=cfg.planner_release_steps,
                                                 outside_weight=cfg.planner_outside_weight, seed=seed))
        self.rng = np.random.default_rng([seed, 0xDA66])
        self.budget = 0
        self.labelled = 0
        self.obs, self.actions, self.ids = [], [], []

    def resume(self, last_row: dict) -> None:
        """Continue the counts of a resumed run from its last metrics row (a run's cost is its whole cost)."""
        self.labelled = int(last_row.get("dagger_labels") or 0)
        self.planner.cost.sim_steps = int(last_row.get("planner_sim_steps") or 0)

    def start_update(self) -> None:
        """A new update's budget; the labels of the last one are dropped (the trainer took them)."""
        self.budget = self.cfg.labels_per_update
        self.obs, self.actions, self.ids = [], [], []

    def label(self, world: World, obs) -> None:
        """Label up to the remaining budget of ``world``'s envs in their current state, which the
        policy observes as ``obs`` (on the learner's device)."""
        n = min(self.budget, world.n_envs)
        if n <= 0:
            return
        ids = np.sort(self.rng.choice(world.n_envs, n, replace=False))
        seeds = world.env.scene_seeds[ids]
        if (seeds >= TEST_SEED_OFFSET).any():
            raise InputError("DAgger", "scene", f"held-out scenes never reach the planner (seeds {seeds.tolist()})")
        pin_action = self.planner.decide(world, self.planner.cfg.hold, env_ids=ids)[0]
        centre, yaw = pin_from_handles(world.env.handle_poses()[ids])
        m = move_pin(centre, yaw, pin_action, world.env.cfg.pin)
        nxt = torch.as_tensor(handle_poses_of(centre + m.d_centre, yaw + m.d_yaw, world.env.cfg.pin),
                              dtype=torch.float32, device=obs.manip.device)
        index = torch.as_tensor(ids, device=obs.manip.device)
        self.ids.append(ids)
        self.obs.append(obs[index])
        self.actions.append(action_from_handles(obs.manip[index], nxt, self.action))
        self.budget -= n
        self.labelled += n


@dataclass
class LabelledPolicy:
    """A learner's policy whose horizons start with the teacher labelling the state it is about to act on."""

    inner: object
    teacher: PlannerLabels
    name: str = "dagger"

    def act(self, world: World, step: int) -> np.ndarray:
        return self.inner.act(world, step)

    def run_horizon(self, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
        if self.teacher.budget > 0:
            self.teacher.label(world, world.observe()[0].to(self.inner.agent.log_std.device))
        return self.inner.run_horizon(world, horizon, step0, on_step)

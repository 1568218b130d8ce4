"""DAgger with the privileged planner: labels only states the policy visited, within the budget,
never held-out scenes; the labels reach the imitation term."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.learn.checkpoint import build_agent
from dgform.learn.config import DaggerConfig, PPOConfig, TrainConfig
from dgform.task.config import TaskConfig
from dgform.learn.dagger import LabelledPolicy, PlannerLabels
from dgform.learn.rollout import AgentPolicy
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.initial_dough import scene_seeds
from dgform.task.episode import run_episode
from dgform.task.goal_distribution import GoalDistribution
from dgform.task.world import World

CFG = TrainConfig(algo="dgform-il", envs=3, dagger=DaggerConfig(labels_per_update=4,
                  planner_candidates=2), task=TaskConfig(horizon=3, horizons=2))


def _world(split: str) -> World:
    world = World(DoughEnv(SimConfig.preset("quick"), 3), GoalDistribution().sample_split(split, 3), "hetero")
    world.reset(scene_seeds(split, 3))
    return world


def test_the_teacher_labels_the_states_the_policy_acts_on_within_its_budget(taichi_cpu):
    agent = build_agent(CFG)
    teacher = PlannerLabels(CFG.dagger, CFG.task.action, seed=0)
    teacher.start_update()
    policy = LabelledPolicy(AgentPolicy(agent, True, "dgform-il", deterministic=False), teacher)
    result = run_episode(_world("train"), policy, 2, 3)
    assert teacher.labelled == 4 and teacher.budget == 0  # 3 at the first horizon, 1 at the second
    assert [len(a) for a in teacher.actions] == [3, 1]
    for ids, labelled, horizon in zip(teacher.ids, teacher.obs, result.horizons):
        acted_on = horizon.detail.obs.obj[:3]  # the observation each env's horizon started from
        assert np.array_equal(labelled.obj.numpy(), acted_on[ids].numpy())
    assert teacher.planner.cost.sim_steps == 4 * 2 * 1 * (5 + 5)
    assert all(np.isfinite(a.numpy()).all() and np.abs(a.numpy()).max() <= CFG.task.action.demo_clip + 1e-6
               for a in teacher.actions)


def test_a_held_out_scene_never_reaches_the_planner(taichi_cpu):
    teacher = PlannerLabels(CFG.dagger, CFG.task.action, seed=0)
    teacher.start_update()
    world = _world("test")
    with pytest.raises(InputError, match="held-out scenes never reach the planner"):
        teacher.label(world, world.observe()[0])
    assert teacher.planner.cost.sim_steps == 0


@pytest.mark.slow
def test_dagger_training_reports_its_labels_and_the_planners_cost(taichi_cpu):
    from dgform.learn.train import train

    cfg = TrainConfig(algo="dgform-il", iterations=2, envs=2, demos="demos", ppo=PPOConfig(episodes_per_update=1, epochs=1), dagger=DaggerConfig(labels_per_update=2,
                                                                                        planner_candidates=2), task=TaskConfig(horizon=3, horizons=1))
    rows = train(cfg).metrics
    assert [r["dagger_labels"] for r in rows] == [2, 4]
    assert rows[-1]["planner_sim_steps"] == 4 * 2 * 1 * (5 + 5)  # labels x candidates x rounds x (steps held + released)
    assert all(np.isfinite(r["loss_imi"]) and r["alpha"] is not None for r in rows)


@pytest.mark.slow
def test_a_resumed_dagger_run_reports_its_whole_labelling_cost(taichi_cpu, tmp_path):
    import dataclasses

    from dgform.learn.train import train

    cfg = TrainConfig(algo="dgform-il", iterations=1, envs=2, demos="demos", ppo=PPOConfig(episodes_per_update=1, epochs=1),
                      dagger=DaggerConfig(labels_per_update=2, planner_candidates=2), task=TaskConfig(horizon=3, horizons=1))
    train(cfg, out=tmp_path / "run")
    rows = train(dataclasses.replace(cfg, iterations=2), out=tmp_path / "run", resume=True).metrics
    assert [r["dagger_labels"] for r in rows] == [2, 4]
    assert rows[-1]["planner_sim_steps"] == 4 * 2 * 1 * (5 + 5)


def test_dagger_needs_an_imitation_term():
    with pytest.raises(InputError, match="imitation term"):
        TrainConfig(algo="ppo-he", dagger=DaggerConfig(labels_per_update=1))


def test_an_experiments_planner_teaches_only_the_methods_named_for_it():
    from dgform.learn.experiment import ExperimentConfig

    exp = ExperimentConfig(methods=("dgform-il+planner", "dgform-il", "ppo-he"), teacher_demos="demos/planner",
                           teacher=DaggerConfig(labels_per_update=2), train=TrainConfig(demos="demos/expert"))
    taught, plain, ppo = (exp.run_config(m, 0) for m in exp.methods)
    assert (taught.algo, taught.demos, taught.dagger.labels_per_update) == ("dgform-il", "demos/planner", 2)
    assert (plain.algo, plain.demos, plain.dagger.labels_per_update) == ("dgform-il", "demos/expert", 0)
    assert ppo.dagger.labels_per_update == 0
    with pytest.raises(InputError, match="demonstration guidance"):
        ExperimentConfig(methods=("ppo-he+planner",))


def test_a_run_written_before_the_teacher_scored_released_shapes_keeps_its_teacher():
    """Its config has no ``planner_release_steps`` nor ``planner_outside_weight``: they read 0, the
    teacher it was trained with, so an experiment refuses to continue it under today's teacher; a run
    without DAgger is unaffected."""
    from dgform.learn.experiment import _shaping

    added = ("planner_release_steps", "planner_outside_weight")
    taught = CFG.to_dict()
    old = {**taught, "dagger": {k: v for k, v in taught["dagger"].items() if k not in added}}
    stored = TrainConfig.from_stored(old).dagger
    assert (stored.planner_release_steps, stored.planner_outside_weight) == (0, 0.0)
    assert (CFG.dagger.planner_release_steps, CFG.dagger.planner_outside_weight) == (5, 1.0)
    hand_written = TrainConfig.from_dict({"dagger": {"labels_per_update": 4}}).dagger
    assert (hand_written.planner_release_steps, hand_written.planner_outside_weight) == (5, 1.0)
    teacher = PlannerLabels(stored, CFG.task.action, seed=0).planner.cfg
    assert (teacher.release_steps, teacher.outside_weight) == (0, 0.0)
    assert _shaping(old, False) != _shaping(taught, False)
    plain = TrainConfig(algo="dgform-il").to_dict()
    old_plain = {**plain, "dagger": {k: v for k, v in plain["dagger"].items() if k not in added}}
    assert _shaping(old_plain, False) == _shaping(plain, False)

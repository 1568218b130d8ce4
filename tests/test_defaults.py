"""Defaults that give the best-known result: imitation trains on the expert's demonstrations unless told."""

from __future__ import annotations

import json

import pytest

from dgform.cli.learn import DEFAULT_DEMOS, Experiment, Train
from dgform.learn.config import PPOConfig, TrainConfig
from dgform.task.config import TaskConfig


def test_experiment_defaults_to_the_expert_demonstrations():
    assert str(Experiment().demos) == DEFAULT_DEMOS == "demos/expert"


@pytest.mark.slow
def test_train_without_demos_imitates_the_expert(taichi_cpu, tmp_path):
    cfg = TrainConfig(algo="dgform-il", iterations=1, envs=1, ppo=PPOConfig(episodes_per_update=1, epochs=1), task=TaskConfig(horizon=2, horizons=1))
    Train(config=cfg, out=tmp_path / "run").run()
    assert json.loads((tmp_path / "run" / "config.json").read_text())["demos"] == "demos/expert"


def test_experiment_trains_on_longer_episodes_at_the_same_update_size():
    """``--train-horizons 6 --episodes-per-update 1``: every run's episodes are six short horizons
    long, and the same --steps buys the same number of PPO updates as 2 horizons x 3 episodes."""
    default = Experiment(steps=48_000).config().run_config("dgform-il", 0)
    longer = Experiment(steps=48_000, train_horizons=6, episodes_per_update=1).config().run_config("dgform-il", 0)
    assert (default.task.horizons, default.ppo.episodes_per_update) == (2, 3)
    assert (longer.task.horizons, longer.ppo.episodes_per_update) == (6, 1)
    assert longer.iterations == default.iterations == 20


def test_experiment_s_imitation_threshold_reaches_every_imitation_run():
    """``--tau-fraction 0.2``: both teachers' DGform-il runs train with the tighter threshold."""
    cfg = Experiment(steps=48_000, tau_fraction=0.2).config()
    for method in ("dgform-il", "dgform-il+planner"):
        assert cfg.run_config(method, 1).imitation.tau_fraction == 0.2
    assert Experiment(steps=48_000).config().run_config("dgform-il", 0).imitation.tau_fraction == 0.5


@pytest.mark.parametrize("option,value", [("--train-horizons", "0"), ("--episodes-per-update", "0"),
                                          ("--tau-fraction", "0"), ("--tau-fraction", "1.5")])
def test_experiment_refuses_a_bad_option_naming_it(tmp_path, capsys, option, value):
    from dgform.cli.main import main

    assert main(["experiment", option, value, "--out", str(tmp_path / "exp")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0] and not (tmp_path / "exp").exists()

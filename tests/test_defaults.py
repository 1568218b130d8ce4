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

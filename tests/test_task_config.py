"""``TaskConfig``: the task's settings once, for training, the gym env, evaluation and deployment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.learn.config import TrainConfig
from dgform.task.config import TASK_FIELDS, TaskConfig
from dgform.task.goal_distribution import parse_goal
from dgform.task.splits import draw_train


def test_a_run_config_written_before_taskconfig_loads_as_the_same_run():
    cfg = TrainConfig(algo="ppo-he", envs=3, task=TaskConfig(preset="paper", horizon=7, horizons=3, occlusion=False))
    nested = cfg.to_dict()
    flat = {k: v for k, v in nested.items() if k != "task"} | nested["task"]  # the old flat layout
    assert set(TASK_FIELDS) <= set(flat) and "task" not in flat
    assert TrainConfig.from_dict(flat) == cfg == TrainConfig.from_dict(nested)


@pytest.mark.parametrize("change, field", [({"preset": "huge"}, "preset"), ({"horizons": 0}, "horizons"),
                                           ({"horizon": 0}, "horizon"), ({"goal": "square:1"}, "goal"),
                                           ({"camera_jitter": "yes"}, "camera_jitter")])
def test_bad_task_settings_are_refused_naming_the_field(change, field):
    with pytest.raises(InputError) as e:
        TaskConfig(**change)
    assert field in str(e.value)


def test_a_bad_task_field_in_a_config_file_names_the_file():
    d = TrainConfig().to_dict()
    d["task"]["horizons"] = -1
    with pytest.raises(InputError) as e:
        TrainConfig.from_dict(d, source="runs/x/config.json")
    assert "runs/x/config.json" in str(e.value) and "horizons" in str(e.value)


def test_the_training_draw_honours_the_tasks_fixed_goal_and_camera_setting():
    task = TaskConfig(goal="disc:0.21", camera_jitter=False)
    a = draw_train(task, 3, start=5, rng=np.random.default_rng(0))
    assert a.goals == [parse_goal("disc:0.21")] * 3 and a.split == "train"
    assert all(np.array_equal(c.T_board_camera, a.cameras[0].T_board_camera) for c in a.cameras)
    jittered = draw_train(dataclasses.replace(task, goal=None, camera_jitter=True), 3, 5, np.random.default_rng(0))
    assert len(set(jittered.goals)) == 3 and np.array_equal(jittered.scene_seeds, a.scene_seeds)
    assert not np.array_equal(jittered.cameras[0].T_board_camera, jittered.cameras[1].T_board_camera)


def test_the_horizon_defaults_to_the_presets():
    assert TaskConfig().sim_horizon(25) == 25 and TaskConfig(horizon=4).sim_horizon(25) == 4
    assert TaskConfig(preset="paper").sim_config().horizon == 50
    assert TaskConfig(random_scenes=False).sim_config().scene == TaskConfig().sim_config(random_scenes=False).scene

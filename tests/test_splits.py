"""One split draw for every caller: ``dgform bench task`` and ``dgform eval --split all`` see the same task."""

from __future__ import annotations

import numpy as np

from dgform.cli.bench.task import held_out_world
from dgform.learn.checkpoint import sim_config
from dgform.learn.config import TrainConfig
from dgform.task.splits import draw_split


def test_bench_task_and_eval_all_see_identical_scenes_cameras_and_goals(taichi_cpu):
    bench_world, bench_draw = held_out_world(TrainConfig().task, 3, seed=2)
    eval_draw = draw_split("all", 3, seed=2, goals=TrainConfig().task.goals)  # what evaluate_split draws
    eval_world = eval_draw.world(sim_config(TrainConfig(), random_scenes=False))
    assert np.array_equal(bench_draw.scene_seeds, eval_draw.scene_seeds)
    assert bench_world.goal_shapes == eval_world.goal_shapes
    for a, b in zip(bench_world.cameras, eval_world.cameras):
        assert np.array_equal(a.K, b.K) and np.array_equal(a.T_board_camera, b.T_board_camera)
    assert np.array_equal(bench_world.env.particles(), eval_world.env.particles())


def test_splits_change_one_thing_each_and_use_test_seeds_only():
    ref = draw_split("initial", 2)
    assert ref.random_scenes and len(set(ref.goals)) == 1
    assert not draw_split("camera", 2).random_scenes
    assert len(set(draw_split("goal", 2).goals)) == 2
    assert (draw_split("all", 4, seed=1).scene_seeds >= 2 ** 30).all()

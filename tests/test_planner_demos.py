"""The planner as demonstrator: its rollouts are datasets like any other, from training scenes only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dgform.cli.main import main
from dgform.sim.config import SimConfig
from dgform.sim.initial_dough import TEST_SEED_OFFSET
from dgform.task.goal_distribution import GoalDistribution
from dgform.demos.teleop import planner_demonstrations
from dgform.core.errors import InputError


@pytest.mark.slow
def test_a_planner_demonstration_reads_back_and_trains_dgform_il(tmp_path, capsys, taichi_cpu):
    from dgform.demos.dataset import list_demos, load_demo
    from dgform.learn.config import PPOConfig, TrainConfig
    from dgform.task.config import TaskConfig
    from dgform.learn.train import train

    root = tmp_path / "demos"
    assert main(["demos", "record", "--demonstrator", "planner", "--batch", "2", "--preset", "quick",
                 "--horizons", "1", "--candidates", "2", "--out", str(root), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["source"] == "planner" and len(data["datasets"]) == 2 and data["sim_steps"] == 2 * 2 * 2 * (25 + 5 * 5)  # + each decision's 5 released steps
    demo = load_demo(root / "planner_s0")
    assert demo.info["source"] == "planner" and demo.info["planner"]["privileged"] is True
    assert demo.info["planner"]["sim_steps"] == data["sim_steps"] and demo.info["planner"]["wall_s"] > 0
    manip = np.asarray(demo.graph.manip)
    assert demo.frames == 25 + 2 and np.abs(manip[-2] - manip[0]).max() > 0.01  # the pin moved
    assert {d.source for d in list_demos(root)} == {"planner"}
    main(["demos", "list", "--root", str(root)])
    listing = capsys.readouterr().out
    assert "planner_s0: 27 frames" in listing and ", planner, pending" in listing
    cfg = TrainConfig(algo="dgform-il", iterations=1, envs=2, demos=str(root), ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=4, horizons=1))
    assert train(cfg).iterations == 1


def test_planner_demonstrations_refuse_held_out_scenes():
    goal = GoalDistribution().sample_split("train", 1)
    with pytest.raises(InputError, match="training scenes only"):
        planner_demonstrations(SimConfig.preset("quick"), [TEST_SEED_OFFSET + 3], goal, 1)


@pytest.mark.parametrize("args", [["--batch", "2"], ["--batch", "2", "--demonstrator", "planner", "--scripted-goal",
                                                      "disc:0.23"], ["--demonstrator", "planner", "--scripted-goal",
                                                                     "disc:0.1"]])
def test_bad_planner_recordings_exit_2_with_one_line(tmp_path, capsys, args):
    assert main(["demos", "record", "--out", str(tmp_path / "x"), "--preset", "quick", *args]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()

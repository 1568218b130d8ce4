"""``dgform experiment`` on a tiny budget: every (method, seed) runs as a Ray task, the table and the
learning-curve PNG are written, and an interrupted experiment continues where it stopped."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from dgform.core.errors import Cancelled, InputError
from dgform.learn.config import PPOConfig, TrainConfig
from dgform.task.config import TaskConfig
from dgform.learn.experiment import ExperimentConfig, run_experiment
from dgform.core.progress import Progress

pytestmark = pytest.mark.slow
TINY = TrainConfig(envs=2, demos="demos", ppo=PPOConfig(episodes_per_update=1, epochs=1), task=TaskConfig(horizon=3, horizons=1))


def _config(steps: int) -> ExperimentConfig:
    return ExperimentConfig(methods=("dgform-il", "ppo-he"), seeds=2, steps=steps, train=TINY,
                            splits=("initial", "all"), scenes=2, rollouts=(1,))


def test_experiment_writes_table_and_curves_and_resumes(taichi_cpu, tmp_path):
    out = tmp_path / "exp"
    progress = Progress(lambda fraction, message: progress.cancel() if fraction > 0 else None)
    with pytest.raises(Cancelled):  # interrupted once the first run has finished
        run_experiment(_config(steps=12), out, progress)
    finished = sorted(p.parent.name for p in out.glob("*/*/eval.json"))
    assert finished and not (out / "table.json").exists()
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*/eval.json")}

    data = run_experiment(_config(steps=12), out)  # the same command again: it continues
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # finished runs are not redone
    table = json.loads((out / "table.json").read_text())
    assert table == data["table"]
    assert set(table) == {"dgform-il", "ppo-he", "dgform-il (untrained)", "ppo-he (untrained)", "scripted",
                          "expert"}
    for per_split in table.values():
        assert set(per_split) == {"initial", "all"}
        for metric in ("reward", "iou", "binary_iou", "sdf", "density"):
            cell = per_split["all"][metric]
            assert np.isfinite(cell["mean"]) and cell["std"] >= 0
    assert table["ppo-he"]["all"]["binary_iou"]["n"] == 2  # both seeds
    assert data["env_steps_per_run"] == 12 and len(data["runs"]) == 4
    for run in data["runs"]:  # 12 env steps = 2 updates of 2 envs x 3 steps
        assert len((tmp_path / run / "metrics.jsonl").read_text().splitlines()) == 2
    assert "| dgform-il |" in (out / "table.md").read_text()
    png = cv2.imread(data["plot"])
    assert png is not None and png.shape[0] > 300 and png.std() > 5  # a real figure, not a blank canvas


def test_changed_settings_retrain_only_the_runs_they_shape(taichi_cpu, tmp_path):
    """A new dual step for the Lagrange multiplier concerns DGform-il, not PPO-He: PPO-He's finished run is
    reused, DGform-il's run folder is not continued under the new setting but refused, naming it."""
    import dataclasses

    out = tmp_path / "exp"
    one = dataclasses.replace(_config(steps=6), seeds=1, splits=("all",))
    run_experiment(one, out, use_ray=False)
    ppo_eval = out / "runs" / "ppo-he-s0" / "eval.json"
    stamp = ppo_eval.stat().st_mtime_ns
    faster = dataclasses.replace(one, train=dataclasses.replace(
        TINY, imitation=dataclasses.replace(TINY.imitation, alpha_lr=0.5)))
    with pytest.raises(InputError, match=r"dgform-il-s0.*config\.json.*imitation"):
        run_experiment(faster, out, use_ray=False)
    assert ppo_eval.stat().st_mtime_ns == stamp
    shutil.rmtree(out / "runs" / "dgform-il-s0")
    data = run_experiment(faster, out, use_ray=False)
    assert ppo_eval.stat().st_mtime_ns == stamp  # not retrained, not re-evaluated
    cfg = json.loads((out / "runs" / "dgform-il-s0" / "config.json").read_text())
    assert cfg["imitation"]["alpha_lr"] == 0.5 and set(data["table"]) >= {"dgform-il", "ppo-he"}


def test_more_steps_train_each_finished_run_further(taichi_cpu, tmp_path):
    """The same experiment with a larger --steps continues every run from its checkpoint (the
    iterations it had are kept, not retrained) and evaluates it again."""
    import dataclasses

    out = tmp_path / "exp"
    short = dataclasses.replace(_config(steps=6), methods=("ppo-he",), seeds=1, splits=("all",))
    run_experiment(short, out, use_ray=False)
    metrics = out / "runs" / "ppo-he-s0" / "metrics.jsonl"
    before = metrics.read_text().splitlines()
    data = run_experiment(dataclasses.replace(short, steps=12), out, use_ray=False)
    after = metrics.read_text().splitlines()
    assert len(before) == 1 and len(after) == 2 and after[0] == before[0]
    assert json.loads(after[1])["env_steps"] == 12 and data["env_steps_per_run"] == 12
    saved = json.loads((out / "runs" / "ppo-he-s0" / "eval.json").read_text())
    assert saved["config"]["iterations"] == 2  # the evaluation is of the longer run


def test_bad_experiments_are_refused(tmp_path):
    with pytest.raises(InputError, match="methods"):
        ExperimentConfig(methods=("ppo-x",))
    with pytest.raises(InputError, match="splits"):
        ExperimentConfig(splits=("nowhere",))


def test_a_tiny_experiment_reports_k2_and_k10_side_by_side(taichi_cpu, tmp_path):
    """Two methods, one seed, a few updates: the table holds every metric after 2 and after 10
    rollouts of the same episodes, and table.md shows both columns."""
    import dataclasses

    from dgform.learn.config import DaggerConfig

    cfg = dataclasses.replace(_config(steps=6), methods=("dgform-il+planner", "ppo-he"), seeds=1, splits=("all",),
                              rollouts=(2, 10), teacher_demos="demos/planner", teacher=DaggerConfig(labels_per_update=2))
    data = run_experiment(cfg, tmp_path / "exp", use_ray=False)
    taught, ppo = data["table"]["dgform-il+planner"]["all"], data["table"]["ppo-he"]["all"]
    assert taught["planner_sim_steps"]["mean"] > 0 and ppo["planner_sim_steps"]["mean"] == 0  # the teacher's cost
    assert taught["env_steps"]["mean"] == ppo["env_steps"]["mean"] > 0  # the learner's, counted apart
    run_cfg = json.loads((tmp_path / "exp" / "runs" / "dgform-il+planner-s0" / "config.json").read_text())
    assert run_cfg["demos"] == "demos/planner" and run_cfg["dagger"]["labels_per_update"] == 2
    for label in ("dgform-il+planner", "ppo-he", "expert"):
        at = data["table"][label]["all"]["at_k"]
        assert set(at) == {"2", "10"}
        for k in ("2", "10"):
            for metric in ("shape_iou", "normalized_iou", "footprint_iou", "binary_iou_grid", "reward"):
                assert np.isfinite(at[k][metric]["mean"]), (label, k, metric)
        assert at["10"]["shape_iou"]["mean"] == data["table"][label]["all"]["shape_iou"]["mean"]
    md = (tmp_path / "exp" / "table.md").read_text()
    assert "shape_iou K=2" in md and "shape_iou K=10" in md

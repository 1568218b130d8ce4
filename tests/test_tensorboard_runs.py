"""Every run folder written by training holds TensorBoard events (``OUT/tensorboard/``) that
TensorBoard's own event reader reads back, with the curves RL users look for, at the env steps of
``metrics.jsonl``; a resumed run does not leave the dropped iterations' events behind."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from dgform.core.errors import Cancelled
from dgform.learn.config import PPOConfig, TrainConfig
from dgform.task.config import TaskConfig
from dgform.learn.tensorboard_log import TAGS, RunBoard
from dgform.learn.train import CHECKPOINT, METRICS, train
from dgform.core.progress import Progress

pytestmark = pytest.mark.slow
WANT = ["rollout/reward", "rollout/binary_iou", "rollout/iou", "loss/clip", "loss/value", "loss/entropy",
        "loss/imitation", "train/alpha", "train/approx_kl", "train/clip_fraction", "train/explained_variance"]


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _scalars(folder) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(folder / RunBoard.SUBDIR), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def _rows(folder) -> list[dict]:
    return [json.loads(line) for line in (folder / METRICS).read_text().splitlines()]


def test_training_writes_the_curves_rl_users_look_for(taichi_cpu, tmp_path):
    out = tmp_path / "run"
    cfg = TrainConfig(algo="dgform-il", iterations=2, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=3, horizons=1))
    train(cfg, out=out)
    got, rows = _scalars(out), _rows(out)
    missing = [t for t in WANT if t not in got]
    assert not missing, f"no {missing} in {sorted(got)}"
    steps = [r["env_steps"] for r in rows]
    assert steps == [6, 12]
    for key, tag in TAGS.items():
        want = [(r["env_steps"], r[key]) for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
        if want:
            assert [s for s, _ in got[tag]] == [s for s, _ in want], tag
            assert [v for _, v in got[tag]] == pytest.approx([v for _, v in want], rel=1e-6, abs=1e-6), tag
    for r in rows:
        assert 0.0 <= r["clip_fraction"] <= 1.0
        assert r["explained_variance"] is None or r["explained_variance"] <= 1.0


def test_a_resumed_run_drops_the_events_past_its_checkpoint(taichi_cpu, tmp_path):
    out = tmp_path / "run"
    cfg = TrainConfig(algo="ppo-he", iterations=3, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=2, horizons=1))

    def until(iteration: int, resume: bool) -> None:
        progress = Progress()
        with pytest.raises(Cancelled):
            train(cfg, progress, lambda row: row["iteration"] == iteration and progress.cancel(), out=out, resume=resume)

    until(0, resume=False)
    early = (out / CHECKPOINT).read_bytes()  # the checkpoint after iteration 0
    until(1, resume=True)
    (out / CHECKPOINT).write_bytes(early)  # as if iteration 1's checkpoint had never been written
    old = sorted((out / RunBoard.SUBDIR).glob("events.out.tfevents.*"))[-1]
    # an earlier session's file whose name sorts last (two sessions in one second, the writer's
    # counter past 9): its events past the checkpoint must not come back
    (old.parent / "events.out.tfevents.9999999999.host.1.0").write_bytes(old.read_bytes())
    train(cfg, out=out, resume=True)
    reward = _scalars(out)["rollout/reward"]
    rows = _rows(out)
    assert [r["env_steps"] for r in rows] == [4, 8, 12]
    assert reward == [(r["env_steps"], pytest.approx(r["reward"], rel=1e-6, abs=1e-6)) for r in rows]


def test_a_run_kept_in_memory_writes_no_events(taichi_cpu, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = TrainConfig(algo="ppo-he", iterations=1, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=2, horizons=1))
    res = train(cfg)
    assert res.iterations == 1 and 0.0 <= res.metrics[0]["clip_fraction"] <= 1.0
    assert not list(tmp_path.rglob("events.out.tfevents.*"))

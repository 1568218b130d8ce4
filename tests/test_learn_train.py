"""Learning in the quick simulator: the dynamics head learns, a short run writes/resumes its run folder,
evaluation and inference give finite metrics, and the shipped checkpoint drives the deployment loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dgform.demos.dataset import DemoRecord, write_demo
from dgform.core.errors import Cancelled, InputError
from dgform.learn import losses
from dgform.learn.networks import make_agent
from dgform.learn.checkpoint import load_policy, read_checkpoint, sim_config
from dgform.cli.learn import Eval, Infer, Train
from dgform.learn.config import PPOConfig, TrainConfig
from dgform.task.config import TaskConfig
from dgform.learn.evaluate import REPORT_KEYS, run_inference
from dgform.task.splits import REFERENCE_GOAL
from dgform.learn.features import norm_obj
from dgform.learn.train import train
from dgform.core.progress import Progress
from dgform.sim.env import DoughEnv
from dgform.sim.scripted import RollingScript, scripted_rolling_targets
from dgform.task.world import World

SHIPPED = Path(__file__).resolve().parents[1] / "demos" / "checkpoints" / "dgform-il-quick.pt"
pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def one_torch_thread():
    """The learning code runs torch on one thread (shared CI machines); so do its tests."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _scripted_world(envs: int, steps: int):
    """Scripted rolling in the quick sim: observed graphs [T+1,B,9,4], ok, handle poses [T+1,B,2,7]."""
    cfg = TrainConfig(algo="dgform", envs=envs, task=TaskConfig(random_scenes=False))
    sim = sim_config(cfg)
    world = World(DoughEnv(sim, envs, seed=3), REFERENCE_GOAL, "hetero")
    script = RollingScript(bottom_m=0.03)
    graphs, oks, handles = [], [], []
    for t in range(steps + 1):
        g, ok = world.observe_graph()
        graphs.append(g), oks.append(ok), handles.append(world.env.handle_poses())
        if t < steps:
            world.step(scripted_rolling_targets(world.env.handle_poses(), t, world.env.pin_radius, (0.0, 0.0), script))
    return cfg, np.stack(graphs), np.stack(oks), np.stack(handles)


def test_dynamics_head_learns_sim_transitions(taichi_cpu):
    torch.manual_seed(0)
    cfg, g, ok, h = _scripted_world(envs=2, steps=16)
    T, B = g.shape[0] - 1, g.shape[1]

    def flat(a):
        return torch.as_tensor(a.reshape(T * B, *a.shape[2:]), dtype=torch.float32)

    obj, m0, m1, nxt = flat(g[:-1]), flat(h[:-1]), flat(h[1:]), norm_obj(flat(g[1:]), cfg.norm)
    valid = torch.as_tensor((ok[:-1] & ok[1:]).reshape(-1))
    assert valid.float().mean() > 0.8
    agent = make_agent(cfg.policy, sim_config(cfg).n_particles, cfg.norm, cfg.task.action)
    opt = torch.optim.Adam(agent.parameters(), lr=1e-2)

    def l_dyn():
        return losses.dynamics_loss(norm_obj(agent.transition(obj, m0, m1), cfg.norm), nxt, valid)

    initial = l_dyn().item()
    no_change = losses.dynamics_loss(norm_obj(obj, cfg.norm), nxt, valid).item()
    for _ in range(800):
        loss = l_dyn()
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = l_dyn().item()
    assert final < 0.4 * initial
    assert final < 0.6 * no_change  # it learned how the pin changes the graph, not just "no change"


def _write_scripted_demo(folder: Path) -> None:
    """A demonstration as the importer writes it, from scripted rolling in the quick sim."""
    _, g, ok, h = _scripted_world(envs=1, steps=12)
    T = len(g)
    write_demo(folder / "scripted", DemoRecord(
        times=np.arange(T) / 15.0, obj=g[:, 0], nodes=g[:, 0, :, :3], ok=ok[:, 0], reasons=[""] * T,
        area_m2=np.zeros(T), handles=h[:, 0], rollouts=[(0, T)], thumbnails={}, info={"source": "test"}))


def test_short_train_run_writes_resumes_and_evaluates(taichi_cpu, tmp_path):
    demos = tmp_path / "demos"
    _write_scripted_demo(demos)
    out = tmp_path / "run"
    def run(iterations: int, resume: bool = False):
        cfg = TrainConfig(algo="dgform-il", envs=2, iterations=iterations, demos=str(demos), ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=4, horizons=2))
        return Train(config=cfg, out=out, resume=resume, json=True).run().data

    first = run(2)
    assert first["iterations"] == 2 and first["env_steps"] == 2 * 2 * 4 * 2
    assert first["alpha"] is not None and first["alpha"] >= 0
    assert np.isfinite(first["final_reward"]) and 0 <= first["final_binary_iou"] <= 1
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.pt", "config.json", "metrics.jsonl", "tensorboard"]
    with pytest.raises(InputError, match="--resume"):
        run(3)
    resumed = run(3, resume=True)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    assert resumed["iterations"] == 3 and resumed["env_steps"] == 3 * 2 * 4 * 2
    assert rows[-1]["wall_s"] >= rows[1]["wall_s"]
    assert TrainConfig.from_dict(json.loads((out / "config.json").read_text())) == TrainConfig(algo="dgform-il", envs=2, iterations=3, demos=str(demos), ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=4, horizons=2))
    ev = Eval(checkpoint=out / "checkpoint.pt", split="goal", scenes=2, rollouts=1, json=True).run().data
    assert ev["split"] == "goal" and ev["rollouts"] == 1 and ev["scenes"] == 2
    for k in REPORT_KEYS:
        assert np.isfinite(ev[k]["mean"]) and ev[k]["std"] >= 0
    fixed = Eval(checkpoint=out / "checkpoint.pt", split="initial", scenes=2, rollouts=1, goal="ellipse:0.27:0.18:30",
                 json=True).run().data
    assert fixed["binary_iou"]["mean"] != ev["binary_iou"]["mean"]


def test_cancelled_run_keeps_its_last_iteration_and_resumes(taichi_cpu, tmp_path):
    cfg = TrainConfig(algo="ppo-he", iterations=3, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=2, horizons=1))
    progress, rows = Progress(), []

    def on_metrics(row):
        rows.append(row)
        progress.cancel()

    with pytest.raises(Cancelled):
        train(cfg, progress, on_metrics, out=tmp_path / "run")
    assert len(rows) == 1 and read_checkpoint(tmp_path / "run" / "checkpoint.pt")["state"]["iteration"] == 1
    done = train(cfg, out=tmp_path / "run", resume=True)
    assert done.iterations == 3 and [m["iteration"] for m in done.metrics] == [0, 1, 2]


def test_imitation_variants_need_demonstrations(taichi_cpu, tmp_path):
    with pytest.raises(InputError, match="demonstration"):
        Train(config=TrainConfig(algo="dgform-i", iterations=1, envs=2, demos=str(tmp_path / "none"), task=TaskConfig(horizon=2)),
              out=tmp_path / "r").run()


@pytest.mark.parametrize("algo", ["ppo-ho", "ppo-f", "diffskill"])
def test_baselines_train_step_by_step(taichi_cpu, tmp_path, algo):
    cfg = TrainConfig(algo=algo, iterations=1, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=3, horizons=1))
    data = Train(config=cfg, out=tmp_path / algo, json=True).run().data
    assert data["alpha"] is None and data["env_steps"] == 6 and np.isfinite(data["final_reward"])
    assert 0 <= data["final_iou"] <= 1


@pytest.mark.skipif(not SHIPPED.exists(), reason="shipped checkpoint not built")
def test_shipped_checkpoint_drives_the_deployment_loop(taichi_cpu, tmp_path):
    policy = load_policy(SHIPPED)
    assert policy.model_based
    sim = sim_config(policy.cfg, random_scenes=True)
    env = DoughEnv(sim, 1, seed=1 << 30)
    res = run_inference(policy, env, REFERENCE_GOAL, rollouts=2)
    H = policy.cfg.task.sim_horizon(sim.horizon)
    wp = res.waypoints
    assert wp.shape == (2, H, 2, 7) and np.isfinite(wp).all()
    half = sim.pin.workspace_half_m + sim.pin.half_length_m
    assert np.abs(wp[..., :2]).max() < half and wp[..., 2].min() >= 0.0 and wp[..., 2].max() < sim.pin.max_height_m
    for r in res.rollouts:
        assert r.predicted_obj.shape == r.observed_obj.shape == (H, 9, 4)
        assert np.isfinite(r.predicted_obj).all()
    assert res.prediction_error_m is not None and res.prediction_error_m < 0.1
    wp_file = tmp_path / "wp.npy"
    data = Infer(checkpoint=SHIPPED, rollouts=1, out=wp_file, json=True).run().data
    assert data["waypoints_shape"] == [1, H, 2, 7] and np.load(wp_file).shape == (1, H, 2, 7)

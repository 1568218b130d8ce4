"""Training observes through kernels (render and metrics on the simulator's arch, one render for the
observation and the dynamics target) and reproduces the pre-kernel pipeline: host copies of the
particles, the NumPy renderer and metrics, one render per view. The learner runs on a torch device."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dgform.core.errors import InputError
from dgform.learn.checkpoint import build_agent, sim_config
from dgform.learn.config import TrainConfig
from dgform.task.config import TaskConfig
from dgform.learn.train import collect_episode, episode_draw, learner_device, train
from dgform.sim.env import DoughEnv
from dgform.sim.metrics.scores import evaluate_numpy
from dgform.sim.render.reference import render_rgbd_numpy
from dgform.task.world import World
from dgform.core.timing import Stopwatch, measuring, section

pytestmark = pytest.mark.slow


class NumpyWorld(World):
    """The task as it observed before the kernels: NumPy render of host particles, NumPy metrics, and a
    separate render for each view."""

    def _render(self, pin):
        pins = self.env.handle_poses()[:, :, :3] if pin else None
        return render_rgbd_numpy(self.env.particles(), self.cameras, pin_ends=pins, pin_radius=self.env.pin_radius)

    def _layers(self, views):
        return {v: self._render(v) for v in views}

    def metrics(self):
        return evaluate_numpy(self.env, self.goals)


def _first_episode(world_type, cfg: TrainConfig):
    world = world_type(DoughEnv(sim_config(cfg), cfg.envs, seed=0), episode_draw(cfg, 0).goals, cfg.policy.obs,
                       occlusion=cfg.task.occlusion)
    torch.manual_seed(0)
    agent = build_agent(cfg)
    episode_draw(cfg, 0).reset(world)
    segs, _ = collect_episode(agent, world, cfg, cfg.task.sim_horizon(world.env.cfg.horizon), lambda s, n: None)
    return segs


def test_kernel_pipeline_reproduces_the_numpy_pipelines_first_episode(taichi_cpu):
    cfg = TrainConfig(algo="dgform", envs=2, task=TaskConfig(horizon=6, horizons=2))
    new, old = _first_episode(World, cfg), _first_episode(NumpyWorld, cfg)
    for a, b in zip(new, old):
        # the images agree to a grey level and 3e-6 m of depth: the graphs to 0.01 mm
        np.testing.assert_allclose(a.obs.obj.numpy(), b.obs.obj.numpy(), atol=1e-5)
        np.testing.assert_allclose(a.obs_obj, b.obs_obj, atol=1e-5)
        assert (a.obs_ok == b.obs_ok).all()
        np.testing.assert_allclose(a.handles, b.handles, atol=1e-5)
        # rewards are % of the initial loss: the metrics agree to 1e-5 relative
        np.testing.assert_allclose(a.rewards, b.rewards, atol=1e-6)
        assert np.abs(a.rewards).max() > 0.01  # the episode did change the dough


def test_one_render_serves_observation_and_target(taichi_cpu):
    cfg = TrainConfig(algo="dgform", envs=2)
    world = World(DoughEnv(sim_config(cfg), 2, seed=1), episode_draw(cfg, 0).goals, "hetero")
    world.step(world.env.handle_poses()[:, :, :3] + np.array([0.01, 0.0, -0.004]))
    obs_t, ok_t, g_t, gok_t = world.observe_with_target()
    sw = Stopwatch()
    with measuring(sw):
        obs, ok = world.observe()
        g, gok = world.observe_graph()
    np.testing.assert_array_equal(obs.obj.numpy(), obs_t.obj.numpy())
    np.testing.assert_array_equal(g, g_t)
    assert (ok == ok_t).all() and (gok == gok_t).all()
    assert set(sw.seconds) == {"render", "graph"}


def test_stopwatch_sections_are_exclusive_and_shares_add_to_one():
    import time

    sw = Stopwatch()
    start = time.perf_counter()
    with measuring(sw):
        with section("learner"):
            busy(0.02)
            with section("sim"):
                busy(0.05)
    wall = time.perf_counter() - start
    with section("sim"):  # not measuring: nothing recorded
        busy(0.01)
    assert 0.05 <= sw.seconds["sim"] <= wall
    # exclusive: the learner section does not count the 0.05 s spent in the sim section inside it
    assert 0.02 <= sw.seconds["learner"] < 0.045
    shares = sw.shares(wall, ("sim", "learner", "render"))
    assert shares["render"] == 0.0 and abs(sum(shares.values()) - 1.0) < 1e-12
    assert shares["sim"] > shares["learner"] > 0


def test_stopwatch_counts_the_cores_each_section_keeps_busy():
    """A section that computes spends CPU time, one that waits spends none, and a section's CPU time
    is exclusive of its nested sections', as its wall time is."""
    import time

    sw = Stopwatch()
    start, cpu0 = time.perf_counter(), time.process_time()
    with measuring(sw):
        with section("graph"):
            end = time.process_time() + 0.05  # 0.05 s of CPU on this thread, however loaded the machine
            while time.process_time() < end:
                pass
            with section("sim"):
                time.sleep(0.05)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    assert sw.cpu_seconds["graph"] >= 0.05 and sw.cpu_seconds["sim"] < 0.02 <= cpu
    cores = sw.cores(wall, cpu, ("sim", "graph", "render"))
    assert cores["sim"] < 0.4  # asleep: the CPU clock stood still
    assert 0 < cores["graph"] <= 1.1  # one thread computing (exclusive of the sleep inside it)
    assert cores["render"] == 0.0 and set(cores) == {"sim", "graph", "render", "other"}
    sw.clear()
    assert not sw.seconds and not sw.cpu_seconds


def busy(seconds: float) -> None:
    import time

    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def test_learner_device_is_checked(taichi_cpu):
    with pytest.raises(InputError, match="device"):
        TrainConfig(device="gpu")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="no CUDA"):
            learner_device("cuda")
    assert learner_device("cpu") == torch.device("cpu")


@pytest.mark.parametrize("device", ["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
def test_training_on_a_device_matches_the_default(taichi_cpu, device):
    """The --device path: networks, buffers and the update on ``device`` give the CPU run's numbers
    (exactly on the CPU; to float tolerance on a GPU)."""
    base = TrainConfig(algo="dgform-il", envs=2, iterations=1, task=TaskConfig(horizon=4))
    runs = []
    for cfg in (base, TrainConfig(algo="dgform-il", envs=2, iterations=1, device=device, task=TaskConfig(horizon=4))):
        torch.manual_seed(0)
        runs.append(train(cfg).metrics[0])
    a, b = runs
    for k in ("reward", "binary_iou", "loss_clip", "loss_value", "loss_dyn", "loss_imi"):
        assert a[k] == pytest.approx(b[k], rel=1e-4 if device != "cpu" else 1e-12, abs=1e-9), k

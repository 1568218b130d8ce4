"""Device state copies: a copied env steps exactly as its source (bit for bit)."""

from __future__ import annotations

import numpy as np

from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.mpm.state_copy import Snapshot, copy_envs


def _state(env: DoughEnv, e: int) -> tuple:
    s = env.solver
    return (s.x.to_numpy()[e], s.v.to_numpy()[e], s.C.to_numpy()[e], s.F.to_numpy()[e], env.pin.centre[e].copy(),
            env.pin.yaw[e].copy())


def test_an_env_copied_then_stepped_equals_its_source_stepped(taichi_cpu):
    cfg = SimConfig.preset("quick").replace(scene=SceneConfig.random())
    src, dst = DoughEnv(cfg, 2, seed=5), DoughEnv(cfg, 4, seed=50)
    rng = np.random.default_rng(0)
    for _ in range(3):  # a deformed state, with velocities and plastic flow
        src.step_lowlevel(rng.uniform(-1, 1, (2, 3)))
    copy_envs(src, 1, dst, [0, 2, 3])
    a = rng.uniform(-1, 1, 3)
    for _ in range(2):
        src.step_lowlevel(np.stack([a, a]))
        dst.step_lowlevel(np.stack([a] * 4))
    for e in (0, 2, 3):
        for got, want in zip(_state(dst, e), _state(src, 1)):
            assert np.array_equal(got, want)
    assert not np.array_equal(_state(dst, 1)[0], _state(src, 1)[0])  # an env not copied kept its own


def test_snapshot_restores_a_batch(taichi_cpu):
    cfg = SimConfig.preset("quick")
    env = DoughEnv(cfg, 2, seed=1)
    env.step_lowlevel(np.tile([0.5, 0.2, -0.5], (2, 1)))
    snap = Snapshot(env)
    before = [_state(env, e) for e in range(2)]
    env.step_lowlevel(np.tile([1.0, 1.0, -1.0], (2, 1)))
    snap.restore([1])
    assert all(np.array_equal(g, w) for g, w in zip(_state(env, 1), before[1]))
    assert not np.array_equal(_state(env, 0)[0], before[0][0])
    snap.restore()
    assert all(np.array_equal(g, w) for g, w in zip(_state(env, 0), before[0]))

"""``init_taichi``: one arch per process, and Taichi's CPU workers each on a core of their own."""

from __future__ import annotations

import os

import numpy as np
import pytest

from dgform.core.runtime import _cpu_ns, init_taichi, pinned_workers


def test_asking_for_another_arch_after_init_is_an_error(taichi_cpu):
    assert init_taichi("cpu") == "cpu"
    with pytest.raises(RuntimeError, match="cannot switch"):
        init_taichi("cuda")


@pytest.mark.skipif(not os.path.exists("/proc/self/task") or len(os.sched_getaffinity(0)) < 2,
                    reason="pinning needs Linux and two cores")
def test_each_taichi_cpu_worker_runs_on_its_own_core_and_does_the_solvers_work(taichi_cpu):
    import taichi as ti

    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv

    allowed = sorted(os.sched_getaffinity(0))
    workers = ti.lang.impl.current_cfg().cpu_max_num_threads
    pinned = pinned_workers()
    if workers != len(allowed):  # not one worker per core: the process shares the machine, or cannot
        assert pinned == {}
        return
    assert len(pinned) == workers and sorted(pinned.values()) == allowed[:workers]
    for tid, core in pinned.items():
        assert os.sched_getaffinity(tid) == {core}
    # the pinned threads are the ones the solver's parallel step runs on
    env = DoughEnv(SimConfig.preset("quick"), 2 * workers, seed=0)
    before = {tid: _cpu_ns(tid) for tid in pinned}
    for _ in range(3):
        env.step_lowlevel(np.zeros((env.n_envs, 3)))
    assert all(_cpu_ns(tid) > ns for tid, ns in before.items())

"""The metric kernels against the NumPy oracle (``evaluate_numpy``, ``gridmass.grid_mass``): 1e-5 relative.

Scenes: the quick preset's random shapes after some rolling, with one pin lifted off its dough (a
positive contact loss), against a disc and a turned ellipse; on both CPU drivers (env_serial without
atomics, parallel with them, which is what a GPU runs).
"""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest

from dgform.sim.metrics import kernels as metric_kernels
from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.gridmass import grid_mass
from dgform.sim.metrics.scores import evaluate, evaluate_numpy

RTOL = 1e-5
RANDOM = SimConfig.preset("quick").replace(scene=SceneConfig.random())
ELLIPSE = GoalShape(kind="ellipse", centre=(0.03, -0.02), radii=(0.24, 0.14), yaw=0.7)
KEYS = ("density", "sdf", "contact", "loss", "iou", "binary_iou", "binary_iou_grid", "shape_iou", "outside_outline", "area_m2", "max_height_m")


@pytest.fixture(scope="module", params=[("auto", 4), ("parallel", 1)], ids=["env_serial", "parallel"])
def rolled(request, taichi_cpu):
    """Rolled doughs; the last env's pin lifted clear of its dough. The parallel driver's env has the
    shape test_sim_env's has, so that both take one compiled solver from the pool."""
    kernel, n_envs = request.param
    env = DoughEnv(RANDOM.replace(kernel=kernel), n_envs=n_envs, seed=5)
    for a in np.random.default_rng(1).uniform(-1, 1, (3, n_envs, 3)):
        env.step_lowlevel(a)
    env.pin.centre[-1, 2] += 0.05
    return env


def test_grid_mass_equals_numpy(rolled):
    ref = grid_mass(rolled.particles_sim(), RANDOM.n_grid, rolled.particle_mass)
    got = metric_kernels.grid_mass(rolled)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * ref.max())
    # the scratch grid was cleared (atomic adds may sum in another order: rounding only)
    np.testing.assert_allclose(metric_kernels.grid_mass(rolled), got, rtol=1e-12, atol=1e-12 * ref.max())


@pytest.mark.parametrize("shape", [GoalShape(), ELLIPSE])
def test_evaluate_equals_numpy(rolled, shape):
    goal = Goal.from_shape(shape, RANDOM)
    got, ref = evaluate(rolled, goal), evaluate_numpy(rolled, goal)
    assert set(got) == set(ref) == set(KEYS)
    for key in KEYS:
        assert got[key].shape == (rolled.n_envs,) and got[key].dtype == np.float64
        np.testing.assert_allclose(got[key], ref[key], rtol=RTOL, atol=0, err_msg=key)
    assert ref["contact"][-1] > 0 and np.all(ref["density"] > 0)
    again = evaluate(rolled, goal)["loss"]  # repeatable: the grids were reset
    if rolled.solver.serial:  # one thread per env's grid: bit for bit
        np.testing.assert_array_equal(again, got["loss"])
    else:  # atomic adds may sum in another order
        np.testing.assert_allclose(again, got["loss"], rtol=1e-12)


def test_goal_targets_are_made_on_the_device_once_per_set_of_goals(rolled):
    goal = Goal.from_shape(GoalShape(), RANDOM)
    first = metric_kernels.goal_stack(goal, rolled)
    assert metric_kernels.goal_stack(goal, rolled) is first  # every step of an episode
    np.testing.assert_array_equal(first.sdf.to_numpy()[0], goal.sdf)  # scipy's EDT, bit for bit
    np.testing.assert_allclose(first.mass.to_numpy()[0], goal.grid_mass, rtol=1e-12, atol=1e-12 * goal.grid_mass.max())
    assert first.total[0] == pytest.approx(goal.grid_mass.sum(), rel=1e-12)
    assert first.peak[0] == goal.grid_mass.max() or first.peak[0] == pytest.approx(goal.grid_mass.max(), rel=1e-12)
    nz = np.argwhere(goal.grid_mass > 0)  # the box the sums run over holds all of the goal's mass
    lo, hi = first.box.to_numpy()[0, :3], first.box.to_numpy()[0, 3:]
    assert np.all(lo <= nz.min(axis=0)) and np.all(hi >= nz.max(axis=0)) and np.all(hi - lo <= np.ptp(nz, axis=0) + 2)
    other = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), RANDOM)
    assert metric_kernels.goal_stack(other, rolled) is not first
    alive = weakref.ref(goal)
    del goal, first
    gc.collect()
    assert alive() is None  # only the last stack keeps its goals


def test_distance_fields_equal_scipy_bit_for_bit(taichi_cpu):
    """Scattered single nodes, a slab, corners and an empty line per grid: the exact EDT either way."""
    import taichi as ti
    from scipy.ndimage import distance_transform_edt

    from dgform.sim.metrics import edt_kernels

    n, rng = 16, np.random.default_rng(3)
    mass = np.zeros((3, n, n, n))
    mass[0][rng.random((n, n, n)) < 0.01] = 1.0
    mass[1, 3:12, 4:9, 2:4] = 0.5
    mass[2, 0, 0, 0] = mass[2, -1, -1, -1] = mass[2, 0, -1, 7] = 2.0
    dev, sdf = ti.ndarray(ti.f64, shape=mass.shape), ti.ndarray(ti.f64, shape=mass.shape)
    dev.from_numpy(mass)
    edt_kernels.distance_fields(dev, sdf, 1.0 / n, edt_kernels.Scratch(n))
    for g in range(len(mass)):
        np.testing.assert_array_equal(sdf.to_numpy()[g], distance_transform_edt(mass[g] <= 0) / n)


def test_each_env_against_its_own_goal_matches_numpy(rolled):
    goals = [Goal.from_shape(GoalShape("ellipse", centre=(0.02 * i, 0.0), radii=(0.27, 0.17), yaw=0.4 * i), RANDOM)
             for i in range(rolled.n_envs)]
    goals[-1] = goals[0]  # shared goals are stacked once
    got, ref = evaluate(rolled, goals), evaluate_numpy(rolled, goals)
    for key in KEYS:
        np.testing.assert_allclose(got[key], ref[key], rtol=RTOL, atol=0, err_msg=key)
    if rolled.n_envs > 2:
        single = evaluate(rolled, goals[1])
        assert got["loss"][1] == pytest.approx(single["loss"][1], rel=1e-12)
        assert got["loss"][0] != pytest.approx(single["loss"][0], rel=1e-3)

"""Simulator configs, scenes, pin kinematics, goals and metric functions (numpy only, fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.sim.config import MaterialConfig, PinConfig, SceneConfig, SimConfig
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.gridmass import grid_mass
from dgform.sim.metrics.scores import binary_iou, footprint_area, soft_iou
from dgform.sim.pin import PinState, capsule_sdf
from dgform.sim.initial_dough import SceneSampler, scene_seeds


@pytest.mark.parametrize("make, field", [
    (lambda: SimConfig(n_particles=0), "n_particles"),
    (lambda: SimConfig(n_grid=8), "n_grid"),
    (lambda: SimConfig(dt=1e-3), "dt"),
    (lambda: SimConfig(arch="tpu"), "arch"),
    (lambda: SimConfig.preset("quick").replace(substeps=0), "substeps"),
    (lambda: MaterialConfig(poisson_ratio=0.5), "poisson_ratio"),
    (lambda: PinConfig(radius_m=-0.01), "radius_m"),
    (lambda: SceneConfig(height_m=(0.2, 0.1)), "height_m"),
    (lambda: SceneConfig(kinds=("torus",)), "kinds"),
    (lambda: SimConfig(scene=SceneConfig(height_m=(0.01, 0.01))), "scene"),
    (lambda: SimConfig.preset("huge"), "preset"),
    (lambda: GoalShape(kind="disc", radii=(0.2, 0.1)), "radii"),
])
def test_invalid_config_names_the_field(make, field):
    with pytest.raises(InputError) as err:
        make()
    assert err.value.where == field
    assert field in str(err.value)


def test_presets_hold_the_paper_numbers():
    paper = SimConfig.preset("paper")
    assert (paper.n_particles, paper.n_grid, paper.substeps, paper.horizon) == (10_000, 64, 19, 50)
    assert paper.dt == 1e-4 and paper.material.youngs_modulus == 5e3 and paper.material.yield_stress == 50
    quick = SimConfig.preset("quick")
    assert quick.n_particles < paper.n_particles and quick.n_grid < paper.n_grid
    # The same physical time per action step.
    assert math.isclose(quick.dt * quick.substeps, paper.dt * paper.substeps, rel_tol=0.1)


def test_scene_sampler_is_seeded_and_train_test_disjoint():
    sampler = SceneSampler(SceneConfig.random())
    s1, p1 = sampler.particles(7, 500)
    s2, p2 = sampler.particles(7, 500)
    assert s1 == s2 and np.array_equal(p1, p2)
    assert not set(scene_seeds("train", 1000)) & set(scene_seeds("test", 1000))
    scenes = [sampler.sample(int(s)) for s in scene_seeds("train", 40)]
    assert {s.kind for s in scenes} == {"box", "cylinder", "ball"}
    assert len({s.yaw for s in scenes}) == 40
    with pytest.raises(InputError):
        scene_seeds("train", 5, start=int(scene_seeds("test", 1)[0]))


@pytest.mark.parametrize("seed", range(6))
def test_scene_particles_fill_the_shape_on_the_board(seed):
    cfg = SceneConfig.random()
    scene, pts = SceneSampler(cfg).particles(seed, 4000)
    assert pts.shape == (4000, 3) and pts[:, 2].min() >= 0.0
    assert pts[:, 2].max() <= scene.height + 1e-9
    # Uniform filling: the mean height is half the height for prisms, the ball's centre for a ball.
    assert abs(pts[:, 2].mean() - scene.height / 2) < 0.02 * scene.height + 0.003
    centre = pts[:, :2].mean(axis=0)
    assert np.allclose(centre, scene.centre_xy, atol=0.01)


def test_pin_handles_and_rolling_without_slipping():
    cfg = PinConfig()
    pin = PinState(cfg, 2)
    pin.set(np.arange(2), np.array([[0.0, 0.0, 0.1], [0.05, 0.0, 0.1]]), np.array([0.0, math.pi / 2]))
    poses = pin.handle_poses()
    assert poses.shape == (2, 2, 7)
    assert poses[0, 0, 0] < poses[0, 1, 0]  # left is -x at yaw 0
    assert np.allclose(np.linalg.norm(poses[:, 1, :3] - poses[:, 0, :3], axis=1), 2 * cfg.half_length_m)
    motion = pin.apply(np.array([[5.0, 0.0, -1.0], [1.0, 0.0, 0.0]]))  # 5 is clipped to 1
    assert np.allclose(motion.d_centre[0], [0.0, cfg.max_roll * cfg.radius_m, -cfg.max_dz_m])
    assert np.allclose(motion.d_centre[1], [-cfg.max_roll * cfg.radius_m, 0.0, 0.0], atol=1e-12)
    assert np.allclose(motion.d_roll, cfg.max_roll)  # barrel turn matches the distance rolled


def test_handle_targets_project_onto_the_rigid_pin():
    cfg = PinConfig()
    pin = PinState(cfg, 3)
    pin.set(np.arange(3), np.array([[0.0, 0.0, 0.1]] * 3), np.zeros(3))
    now = pin.handle_positions()
    sideways = now + np.array([0.05, 0.0, 0.0])  # along the axis: no rolling possible
    forward = now + np.array([0.0, 0.01, -0.0005])
    turn = now.copy()
    turn[2, 1, 1] += 0.3  # right handle far ahead: yaw, limited per step
    low = pin.lowlevel_from_handles(np.stack([sideways[0], forward[1], turn[2]]))
    motion = pin.apply(low)
    assert np.allclose(motion.d_centre[0], 0.0, atol=1e-12)
    assert np.allclose(motion.d_centre[1], [0.0, 0.01, -0.0005], atol=1e-9)
    assert math.isclose(motion.d_yaw[2], cfg.max_yaw)


def test_pin_stays_in_the_workspace_and_above_the_board():
    cfg = PinConfig()
    pin = PinState(cfg, 1)
    pin.set(np.arange(1), np.array([[0.0, 0.0, cfg.radius_m + 0.002]]), np.zeros(1))
    for _ in range(100):
        pin.apply(np.array([[1.0, 0.0, -1.0]]))
    assert pin.centre[0, 2] == pytest.approx(cfg.radius_m)
    assert pin.centre[0, 1] == pytest.approx(cfg.workspace_half_m)
    # Once clipped, the barrel stops turning: no slipping against the board.
    roll = pin.roll.copy()
    pin.apply(np.array([[1.0, 0.0, 0.0]]))
    assert pin.roll[0] == pytest.approx(roll[0])


def test_capsule_sdf():
    pts = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.25, 0.0, 0.0]]])
    d = capsule_sdf(pts, np.zeros((1, 3)), np.zeros(1), 0.03, 0.15)
    assert np.allclose(d, [[-0.03, 0.07, 0.07]])


@pytest.mark.parametrize("shape", [
    GoalShape(kind="disc", radii=(0.2, 0.2)),
    GoalShape(kind="ellipse", centre=(0.05, -0.03), radii=(0.25, 0.15), yaw=0.6),
])
def test_goal_conserves_volume_and_has_an_exact_sdf(shape):
    cfg = SimConfig.preset("quick")
    goal = Goal.from_shape(shape, cfg)
    assert goal.particles.shape == (cfg.n_particles, 3) and goal.particles.dtype == np.float32
    assert goal.grid_mass.sum() == pytest.approx(cfg.material.density * cfg.scene.volume_m3, rel=1e-6)
    assert goal.particles[:, 2].max() <= shape.height(cfg.scene.volume_m3) + 1e-6
    assert np.all(goal.sdf[goal.grid_mass > 0] == 0) and np.all(goal.sdf[goal.grid_mass <= 0] >= cfg.dx)
    # Exact Euclidean distance: a node 3 cells above the highest occupied node in its column.
    occ = goal.grid_mass > 0
    i, j = np.argwhere(occ.any(axis=2))[0]
    k = np.flatnonzero(occ[i, j]).max()
    if k + 3 < cfg.n_grid:
        assert goal.sdf[i, j, k + 3] <= 3 * cfg.dx + 1e-12


def test_goal_outside_the_board_is_refused():
    with pytest.raises(InputError) as err:
        Goal.from_shape(GoalShape(radii=(0.6, 0.6)), SimConfig.preset("quick"))
    assert err.value.where == "radii"


def test_grid_mass_conserves_mass_and_iou_identities():
    rng = np.random.default_rng(0)
    x = rng.uniform(0.3, 0.7, size=(2, 500, 3)).astype(np.float32)
    m = grid_mass(x, 32, 0.01)
    assert np.allclose(m.sum(axis=(1, 2, 3)), 5.0)
    assert np.allclose(binary_iou(m[:1] > 1e-3, m[0] > 1e-3), 1.0)
    assert binary_iou(m[1:] > 1e-3, m[0] > 1e-3)[0] < 1.0
    self_iou = soft_iou(m[:1], m[0])[0]
    assert 0 < self_iou < 1 and self_iou > soft_iou(m[1:], m[0])[0]


def test_footprint_area():
    x = np.zeros((1, 4, 3))
    x[0, :, :2] = [[0.001, 0.001], [0.002, 0.002], [0.031, 0.001], [0.1, 0.1]]
    assert footprint_area(x, 0.01)[0] == pytest.approx(3 * 1e-4)

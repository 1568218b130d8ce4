"""The batched Taichi dough env on the quick preset: conservation, rest, rolling, batching, faults.

Reproducibility tolerance: a seed reproduces a run up to float32 reordering. The CPU driver has one
thread per env (no atomics), the GPU driver adds atomically; both agree with a single-env run to
within ``POS_TOL`` metres after a few steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate
from dgform.sim.pin import start_centre
from dgform.sim.runs import run_scripted
from dgform.sim.initial_dough import SceneSampler

POS_TOL = 1e-4
QUICK = SimConfig.preset("quick")
RANDOM = QUICK.replace(scene=SceneConfig.random())


@pytest.fixture(scope="module")
def env4(taichi_cpu):
    return DoughEnv(RANDOM, n_envs=4, seed=0)


@pytest.fixture(scope="module")
def env1(taichi_cpu):
    return DoughEnv(RANDOM, n_envs=1, seed=0)


def _actions(n_steps: int, n_envs: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n_steps, n_envs, 3))


def test_shapes_and_frames(env4):
    x = env4.particles()
    assert x.shape == (4, QUICK.n_particles, 3) and x.dtype == np.float32
    assert x[..., 2].min() >= 0.0  # on the board, board frame in metres
    assert env4.handle_poses().shape == (4, 2, 7)
    assert env4.pin_radius == pytest.approx(0.03) and env4.pin_half_length == pytest.approx(0.15)


def test_rest_on_the_board_does_not_drift_for_1000_substeps(env4):
    env = env4  # the paper's box, placed with set_state (the pins restart over it)
    sampler = SceneSampler(SceneConfig())
    env.set_state(np.stack([sampler.particles(s, QUICK.n_particles)[1] for s in range(4)]))
    substeps0, resets0 = env.substeps_done, env.nan_resets
    x0 = env.particles()
    env.step_lowlevel(np.zeros((4, 3)))
    x_settled = env.particles()
    n_steps = 1000 // QUICK.substeps
    for _ in range(n_steps - 1):
        env.step_lowlevel(np.zeros((4, 3)))
    x1 = env.particles()
    assert env.substeps_done - substeps0 >= 1000 and env.nan_resets == resets0
    assert x1.shape == x0.shape  # particle count conserved
    # Elastic settling under gravity is a few mm; the centroid stays put and nothing flows.
    assert np.abs(x1 - x0).max() < 0.01
    assert np.abs(x1.mean(axis=1) - x0.mean(axis=1)).max() < 0.003
    assert np.abs(x1 - x_settled).max() < 0.008
    assert np.abs(env.velocities()).max() < 0.2
    env.step_lowlevel(np.array([[1.0, 0.0, -1.0]] * 4))
    env.reset_pin()  # over the dough as it is now: centred on its footprint, start_depth into its top
    centre, yaw = env.pin_pose()
    assert np.allclose(centre, start_centre(env.particles().astype(np.float64), env.cfg.pin)) and np.all(yaw == 0)


def test_scripted_rolling_flattens_toward_the_disc(taichi_cpu):
    out = run_scripted(QUICK, n_envs=4, steps=50, seed=0, goal_shape=GoalShape(radii=(0.25, 0.25)))
    assert out["nan_resets"] == 0
    assert out["mass_drift"] < 1e-6
    assert out["height_ratio"] < 0.8
    assert out["area_ratio"] > 1.2
    assert out["binary_iou_end"] > out["binary_iou_start"] + 0.1
    assert out["density_end"] < out["density_start"] and out["reward"] > 0


def test_state_equal_to_the_goal_scores_perfectly(env4):
    goal = Goal.from_shape(GoalShape(kind="ellipse", radii=(0.22, 0.18), yaw=0.3), QUICK)
    env4.reset()
    before = evaluate(env4, goal)
    env4.set_state(np.repeat(goal.particles[None], 2, axis=0), env_ids=[1, 3])
    m = evaluate(env4, goal)
    assert np.all(m["density"][[1, 3]] == 0) and np.all(m["sdf"][[1, 3]] == 0)
    assert np.all(m["binary_iou"][[1, 3]] == 1.0)
    assert np.all(before["density"] > 0) and np.all(before["binary_iou"] < 0.9)
    assert np.allclose(m["density"][[0, 2]], before["density"][[0, 2]])
    for key in ("density", "sdf", "contact", "loss", "iou", "binary_iou", "area_m2", "max_height_m"):
        assert m[key].shape == (4,) and np.isfinite(m[key]).all()


def test_batched_envs_match_single_env_runs(env4, env1):
    seeds = [11, 12, 13, 14]
    actions = _actions(4, 4, seed=5)
    resets0 = env4.nan_resets, env1.nan_resets
    env4.reset(seeds=seeds)
    for a in actions:
        env4.step_lowlevel(a)
    batched = env4.particles()
    for i, s in enumerate(seeds):
        env1.reset(seeds=[s])
        for a in actions:
            env1.step_lowlevel(a[i:i + 1])
        assert np.abs(env1.particles()[0] - batched[i]).max() < POS_TOL
        assert np.allclose(env1.handle_poses()[0], env4.handle_poses()[i])
    assert (env4.nan_resets, env1.nan_resets) == resets0


def test_handle_actions_drive_the_same_motion_as_lowlevel(env4):
    env4.reset(seeds=[1, 2, 3, 4])
    start = env4.handle_poses()[..., :3]
    target = start + np.array([0.0, 0.01, -0.0005])
    env4.step(target)
    assert np.allclose(env4.handle_poses()[..., :3], target, atol=1e-6)


def test_watching_the_substeps_changes_nothing(env4):
    """``on_substep`` sees each substep's new state, and the steps end bit for bit where they would."""
    actions = _actions(3, 4, seed=4)
    env4.reset(seeds=[5, 6, 7, 8])
    for a in actions:
        env4.step_lowlevel(a)
    plain = env4.solver.x.to_numpy(), env4.solver.F.to_numpy(), env4.handle_poses()
    env4.reset(seeds=[5, 6, 7, 8])
    seen = []
    for a in actions:
        env4.step_lowlevel(a, on_substep=lambda done, n: seen.append((done, n, env4.particles())))
    assert [(d, n) for d, n, _ in seen] == [(d, QUICK.substeps) for _ in actions for d in range(1, QUICK.substeps + 1)]
    assert all(np.abs(b[2] - a[2]).max() > 0 for a, b in zip(seen, seen[1:]))  # every one a new state
    watched = env4.solver.x.to_numpy(), env4.solver.F.to_numpy(), env4.handle_poses()
    for p, w in zip(plain, watched):
        np.testing.assert_array_equal(p, w)


def test_a_faulty_env_is_reset_and_counted_without_touching_the_others(env4, env1):
    seeds = [21, 22, 23, 24]
    actions = _actions(3, 4, seed=9)
    env4.reset(seeds=seeds)
    resets0 = env4.nan_resets
    x = env4.solver.x.to_numpy()
    x[2, 17] = np.nan  # a blown-up particle
    x[3, 5] = 2.0  # a particle outside the domain
    env4.solver.x.from_numpy(x)
    faulted = env4.step_lowlevel(actions[0])
    assert faulted.tolist() == [2, 3] and env4.nan_resets == resets0 + 2
    for a in actions[1:]:
        assert env4.step_lowlevel(a).size == 0
    assert np.isfinite(env4.particles()).all()
    assert env4.scene_seeds[2] not in seeds and env4.scene_seeds[0] == 21
    env1.reset(seeds=[seeds[0]])
    for a in actions:
        env1.step_lowlevel(a[:1])
    assert np.abs(env1.particles()[0] - env4.particles()[0]).max() < POS_TOL


def test_bad_actions_are_refused(env4):
    from dgform.core.errors import InputError

    with pytest.raises(InputError):
        env4.step_lowlevel(np.zeros((3, 3)))
    with pytest.raises(InputError):
        env4.step(np.full((4, 2, 3), np.nan))
    with pytest.raises(InputError):
        env4.reset(env_ids=[7])
    with pytest.raises(InputError):
        env4.set_state(np.full((1, QUICK.n_particles, 3), 2.0), env_ids=[0])


@pytest.mark.slow
def test_200_episodes_of_random_maximal_actions_keep_metrics_finite(env4):
    goal = Goal.from_shape(GoalShape(), RANDOM)
    rng = np.random.default_rng(0)
    episodes = 0
    while episodes < 200:
        env4.reset()
        for _ in range(RANDOM.horizon):
            env4.step_lowlevel(rng.choice([-1.0, 1.0], size=(4, 3)))
        m = evaluate(env4, goal)
        assert all(np.isfinite(v).all() for v in m.values())
        assert np.isfinite(env4.particles()).all()
        episodes += 4


@pytest.mark.slow
def test_parallel_driver_matches_the_env_serial_driver(env1, taichi_cpu):
    par = DoughEnv(RANDOM.replace(kernel="parallel"), n_envs=1, seed=0)
    actions = _actions(3, 1, seed=2)
    for env in (env1, par):
        env.reset(seeds=[31])
        for a in actions:
            env.step_lowlevel(a)
    assert np.abs(env1.particles() - par.particles()).max() < POS_TOL


def _reference_return_mapping(F: np.ndarray, cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """Textbook von Mises on Hencky strain + fixed-corotated stress, via numpy's SVD (float64)."""
    mat = cfg.material
    U, sig, Vt = np.linalg.svd(F.astype(np.float64))
    eps = np.log(np.maximum(sig, mat.min_singular_value))
    dev = eps - eps.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(dev, axis=1, keepdims=True)
    excess = np.maximum(norm - mat.yield_stress / (2 * mat.mu), 0.0)
    eps = eps - excess * dev / np.maximum(norm, 1e-12)
    Fe = U @ (np.exp(eps)[:, :, None] * Vt)
    R = U @ Vt
    J = np.linalg.det(Fe)[:, None, None]
    stress = 2 * mat.mu * (Fe - R) @ np.swapaxes(Fe, 1, 2) + mat.lam * J * (J - 1) * np.eye(3)
    return Fe, stress


@pytest.mark.parametrize("spread", [0.01, 0.05, 0.3])
def test_fast_material_path_matches_the_svd_return_mapping(env1, spread):
    """Small stretches take the polar + series path, large ones the SVD path: both are exact."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(int(spread * 100))
    R = Rotation.random(500, random_state=rng).as_matrix()
    A = rng.uniform(-spread, spread, size=(500, 3, 3))
    F = R @ (np.eye(3) + 0.5 * (A + np.swapaxes(A, 1, 2)))
    Fe, stress = env1.solver.material(F)
    Fe_ref, stress_ref = _reference_return_mapping(F, RANDOM)
    assert np.abs(Fe - Fe_ref).max() < 5e-6
    assert np.abs(stress - stress_ref).max() < 1e-4 * np.abs(stress_ref).max()
    yielded = np.abs(Fe_ref - F).max(axis=(1, 2)) > 1e-4
    assert yielded.mean() > 0.5  # the plastic projection is exercised, not only elasticity

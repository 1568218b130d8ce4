"""Bimanual planning: via-points, Bi-RP coupling under waypoint noise, learned relative motion, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dgform.cli import main as cli
from dgform.core.errors import InputError
from dgform.core.geometry import quat_conj, quat_log, quat_mul
from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual, validate_waypoints
from dgform.robot.planning.relative import fit_relative_model, relative_motion
from dgform.robot.planning.synthetic import RollingMotion, perturb, rolling_handles

PIN = RollingMotion().pin_length


@pytest.fixture(scope="module")
def clean_waypoints() -> np.ndarray:
    return rolling_handles(np.linspace(0.0, 10.0, 50))


def pin_length_error_mm(poses: np.ndarray) -> float:
    return float(np.abs(np.linalg.norm(poses[:, 0, :3] - poses[:, 1, :3], axis=1) - PIN).max() * 1e3)


def test_plan_meets_via_points_within_1mm(taichi_cpu, clean_waypoints):
    traj = plan_bimanual(clean_waypoints)
    assert traj.poses.shape == (10_000, 2, 7) and traj.velocities.shape == (10_000, 2, 6)
    np.testing.assert_allclose(traj.times[[0, -1]], [0.0, 9.999])
    via = np.round(np.linspace(0, 9999, 50)).astype(int)
    assert np.linalg.norm(traj.poses[via, :, :3] - clean_waypoints[:, :, :3], axis=-1).max() < 1e-3
    rot = quat_log(quat_mul(quat_conj(clean_waypoints[:, :, 3:]), traj.poses[via, :, 3:]))
    assert np.degrees(np.linalg.norm(rot, axis=-1).max()) < 0.5
    np.testing.assert_allclose(np.linalg.norm(traj.poses[..., 3:], axis=-1), 1.0, atol=1e-9)
    # velocities are the derivative of the positions (and the start and end at rest)
    fd = np.gradient(traj.poses[:, :, :3], 1e-3, axis=0)
    assert np.abs(fd[1:-1] - traj.velocities[1:-1, :, :3]).max() < 1e-2
    assert np.abs(traj.velocities[[0, -1]]).max() < 1e-2
    assert traj.stats["via_error_mm"] < 1.0


def test_coupling_keeps_pin_length_under_waypoint_noise(taichi_cpu, clean_waypoints):
    noisy = perturb(clean_waypoints, np.random.default_rng(3), pos_std_m=0.004, rot_std_rad=0.01)
    coupled = plan_bimanual(noisy)
    uncoupled = plan_bimanual(noisy, PlanConfig(couple=False))
    assert pin_length_error_mm(coupled.poses) < 2.0
    assert pin_length_error_mm(uncoupled.poses) > 2.0
    # both handles keep one orientation (the pin is rigid)
    rel = quat_log(quat_mul(quat_conj(coupled.poses[:, 0, 3:]), coupled.poses[:, 1, 3:]))
    assert np.degrees(np.linalg.norm(rel, axis=-1).max()) < 0.5


def test_learned_relative_model_from_demonstrations(taichi_cpu, clean_waypoints):
    rng = np.random.default_rng(5)
    demos = [perturb(rolling_handles(np.linspace(0.0, rng.uniform(6, 12), int(rng.integers(300, 600))),
                                     rng=rng), rng, 5e-4) for _ in range(6)]
    model = fit_relative_model(demos)
    mean, cov = model.predict(np.linspace(0.0, 1.0, 20))
    np.testing.assert_allclose(mean, np.broadcast_to([-PIN, 0.0, 0.0], mean.shape), atol=2e-3)
    assert np.sqrt(np.linalg.eigvalsh(cov).max()) < 3e-3
    assert np.abs(relative_motion(demos[0]) - [-PIN, 0, 0]).max() < 5e-3
    noisy = perturb(clean_waypoints, np.random.default_rng(4), pos_std_m=0.004)
    assert pin_length_error_mm(plan_bimanual(noisy, relative_model=model).poses) < 2.0


@pytest.mark.parametrize("demos, where, problem", [
    ([], "", "at least one"),
    ([np.zeros((10, 2, 3))], "demonstration 0", "[T, 2, 7]"),
    ([rolling_handles(np.linspace(0.0, 6.0, 50)), np.zeros((1, 2, 7))], "demonstration 1", "T >= 2"),
    ([np.full((5, 2, 7), np.nan)], "demonstration 0", "NaN"),
])
def test_bad_demonstrations_for_the_relative_model_are_input_errors(demos, where, problem):
    with pytest.raises(InputError) as e:
        fit_relative_model(demos)
    assert e.value.source == "demonstrations" and e.value.where == where and problem in e.value.problem


def test_position_only_waypoints_get_the_pin_yaw(taichi_cpu, clean_waypoints):
    traj = plan_bimanual(clean_waypoints[:, :, :3], PlanConfig(points=2000, rate_hz=200.0))
    full = validate_waypoints(clean_waypoints[:, :, :3])
    np.testing.assert_allclose(np.abs(full[:, 0, 3:] * clean_waypoints[:, 0, 3:]).sum(-1), 1.0, atol=1e-9)
    assert traj.stats["via_error_mm"] < 1.0


@pytest.mark.parametrize("edit, where", [
    (lambda w: w.__setitem__((7, 1, 2), np.nan), "waypoint 7"),
    (lambda w: w.__setitem__((12, 0, 0), 2.0), "waypoint 12"),
])
def test_bad_waypoints_name_the_index(clean_waypoints, edit, where):
    w = clean_waypoints.copy()
    edit(w)
    with pytest.raises(InputError, match=where):
        validate_waypoints(w, "w.npy")
    with pytest.raises(InputError, match="shape"):
        validate_waypoints(w[:, :, :5], "w.npy")


def test_plan_cli_json_and_exit_codes(taichi_cpu, clean_waypoints, tmp_path, capsys):
    np.save(tmp_path / "w.npy", clean_waypoints)
    out = tmp_path / "traj.npz"
    assert cli.main(["plan", "--waypoints", str(tmp_path / "w.npy"), "--points", "3000", "--rate", "300",
                     "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("points", "duration_s", "solve_ms", "via_error_mm", "relative_error_mm", "max_accel"):
        assert key in data
    assert data["points"] == 3000 and data["via_error_mm"] < 1.0
    with np.load(out) as saved:
        assert saved["poses"].shape == (3000, 2, 7) and saved["velocities"].shape == (3000, 2, 6)
    bad = clean_waypoints.copy()
    bad[3, 0, 0] = np.inf
    np.save(tmp_path / "bad.npy", bad)
    assert cli.main(["plan", "--waypoints", str(tmp_path / "bad.npy"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "bad.npy" in err and "waypoint 3" in err


def test_plan_cli_fits_bi_rp_on_a_demos_folder_or_says_there_is_none(taichi_cpu, clean_waypoints, tmp_path, capsys):
    import shutil

    np.save(tmp_path / "w.npy", clean_waypoints)
    shipped = Path(__file__).resolve().parents[1] / "demos"
    args = ["plan", "--waypoints", str(tmp_path / "w.npy"), "--points", "1000", "--rate", "100", "--json"]
    assert cli.main([*args, "--demos", str(shipped)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["relative_model"].startswith("Bi-RP from ") and data["via_error_mm"] < 1.0
    rejected = tmp_path / "rejected"
    rejected.mkdir()
    for f in shipped.glob("*.mcap"):
        shutil.copy(f, rejected / f.name)
        (rejected / f"{f.stem}.curation.json").write_text('{"status": "rejected"}')
    for folder in (rejected, tmp_path / "empty"):
        folder.mkdir(exist_ok=True)
        assert cli.main([*args, "--demos", str(folder)]) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert captured.out == "" and len(lines) == 1 and str(folder) in lines[0], captured.err
        assert "no demonstrated rollouts" in lines[0]

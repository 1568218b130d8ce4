"""The Cartesian impedance controller executes planned rolling trajectories on CURI in MuJoCo."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dgform.cli import main as cli
from dgform.core.errors import InputError
from dgform.robot.planning.bimanual import BimanualTrajectory, PlanConfig, plan_bimanual
from dgform.robot.planning.synthetic import perturb, rolling_handles
from dgform.robot.controller import track


@pytest.mark.slow
def test_tracks_a_10s_rolling_trajectory(taichi_cpu):
    waypoints = perturb(rolling_handles(np.linspace(0.0, 10.0, 50)), np.random.default_rng(0), 0.002, 0.005)
    plan = plan_bimanual(waypoints)
    result = track(plan)
    stats = result.stats
    assert stats["steps"] == 10_000
    assert stats["tracking_rms_mm"] < 5.0
    assert stats["joint_limit_violations"] == 0 and stats["ik_failures"] == 0
    assert result.handle_poses.shape == (10_000, 2, 7)
    # the pin really moved along the plan (not a robot standing still inside a loose tolerance)
    travel = np.linalg.norm(np.diff(result.handle_poses[:, 0, :3], axis=0), axis=1).sum()
    assert travel > 0.5


def test_unreachable_start_is_an_input_error():
    T = 20
    poses = np.zeros((T, 2, 7))
    poses[:, 0, :3] = [-0.15, 1.5, 0.1]
    poses[:, 1, :3] = [0.15, 1.5, 0.1]
    poses[:, :, 3] = 1.0
    bad = BimanualTrajectory(np.arange(T) * 1e-3, poses, np.zeros((T, 2, 6)))
    with pytest.raises(InputError, match="step 0"):
        track(bad)


def test_robot_cli_json_and_bad_files(taichi_cpu, tmp_path, capsys):
    plan = plan_bimanual(rolling_handles(np.linspace(0.0, 2.0, 12)), PlanConfig(points=2000))
    plan.save(tmp_path / "traj.npz")
    assert cli.main(["robot", "--trajectory", str(tmp_path / "traj.npz"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("steps", "tracking_rms_mm", "tracking_max_mm", "joint_limit_violations", "realtime_factor",
                "ik_failures"):
        assert key in data
    assert data["steps"] == 2000 and data["tracking_rms_mm"] < 5.0
    poses = plan.poses.copy()
    poses[5, 1, 0] = np.nan
    np.savez(tmp_path / "nan.npz", times=plan.times, poses=poses, velocities=plan.velocities)
    assert cli.main(["robot", "--trajectory", str(tmp_path / "nan.npz"), "--json"]) == 2
    assert "poses step 5" in capsys.readouterr().err
    np.savez(tmp_path / "slow.npz", times=plan.times * 10, poses=plan.poses, velocities=plan.velocities)
    assert cli.main(["robot", "--trajectory", str(tmp_path / "slow.npz")]) == 2


def test_replaying_recorded_states_reproduces_the_handles(taichi_cpu):
    from dgform.robot.curi import CuriScene

    plan = plan_bimanual(rolling_handles(np.linspace(0.0, 1.0, 10)), PlanConfig(points=1000))
    scene = CuriScene()
    result = track(plan, scene)
    for t in (0, 500, 999):
        scene.set_qpos(result.qpos[t])
        np.testing.assert_allclose(scene.handle_poses()[:, :3], result.handle_poses[t, :, :3], atol=1e-9)

"""CURI scene: MuJoCo and Pinocchio agree on one MJCF; IK round trips; camera and geoms for the app."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.geometry import quat_conj, quat_from_yaw, quat_log, quat_mul
from dgform.robot.ik import solve_ik
from dgform.robot.curi import CuriScene


@pytest.fixture(scope="module")
def scene() -> CuriScene:
    return CuriScene()


def handles(centre, yaw: float, pin_length: float = 0.30) -> np.ndarray:
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    q = quat_from_yaw(yaw)
    c = np.asarray(centre, dtype=float)
    return np.array([np.r_[c - 0.5 * pin_length * axis, q], np.r_[c + 0.5 * pin_length * axis, q]])


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    pos = np.linalg.norm(a[:, :3] - b[:, :3], axis=1).max()
    rot = np.linalg.norm(quat_log(quat_mul(quat_conj(a[:, 3:]), b[:, 3:])), axis=1).max()
    return float(pos), float(rot)


def test_pinocchio_and_mujoco_share_the_kinematics(scene):
    import mujoco

    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(scene.lower, scene.upper)
        scene.data.qpos[scene.qpos_idx] = q
        mujoco.mj_kinematics(scene.model, scene.data)
        pos, rot = pose_error(scene.forward_kinematics(q), scene.tcp_poses())
        assert pos < 1e-9 and rot < 1e-9
    scene.reset()


def test_home_holds_the_pin_level_over_the_dough(scene):
    scene.reset()
    tcp, pin = scene.tcp_poses(), scene.handle_poses()
    assert pose_error(tcp, pin)[0] < 1e-3          # the pin is placed from the left hand
    assert abs(np.linalg.norm(pin[0, :3] - pin[1, :3]) - 0.30) < 1e-3
    assert np.all(np.abs(pin[:, :2]) < 0.2) and np.all((pin[:, 2] > 0.03) & (pin[:, 2] < 0.15))


@pytest.mark.parametrize("centre, yaw", [
    ((0.0, 0.0, 0.09), 0.0), ((-0.1, -0.15, 0.03), -0.5), ((0.1, 0.15, 0.15), 0.5),
    ((0.1, -0.15, 0.03), 0.3), ((-0.1, 0.15, 0.12), -0.3), ((0.0, 0.1, 0.05), 0.0),
])
def test_ik_round_trip_over_the_dough_area(scene, centre, yaw):
    target = handles(centre, yaw)
    result = solve_ik(scene, target)
    assert result.ok
    pos, rot = pose_error(scene.forward_kinematics(result.q), target)
    assert pos < 1e-3 and rot < 1e-2
    assert np.all(result.q >= scene.lower) and np.all(result.q <= scene.upper)


@pytest.mark.parametrize("centre", [(0.0, 1.5, 0.1), (0.0, 0.0, 1.6), (2.0, 0.0, 0.1)])
def test_ik_reports_unreachable_targets(scene, centre):
    result = solve_ik(scene, handles(centre, 0.0))
    assert not result.ok
    assert result.error[:, 0].max() > 1e-2


def test_head_camera_sees_the_board(scene):
    scene.reset()
    cam = scene.head_camera()
    corners = np.array([[x, y, 0.0] for x in (-0.25, 0.25) for y in (-0.25, 0.25)] + [[0.0, 0.0, 0.0]])
    uv, depth = cam.project(corners)
    assert np.all(depth > 0.2)
    assert np.all((uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height))
    small = scene.head_camera(128, 128)
    assert small.width == 128 and np.allclose(small.T_board_camera, cam.T_board_camera)


def test_geom_poses_for_drawing(scene):
    g = scene.geom_poses()
    G = len(g.names)
    assert g.positions.shape == (G, 3) and g.quats.shape == (G, 4) and g.sizes.shape == (G, 3)
    assert len(g.types) == G and {"capsule", "box", "cylinder", "plane"} <= set(g.types)
    np.testing.assert_allclose(np.linalg.norm(g.quats, axis=1), 1.0, atol=1e-9)
    pin = g.names.index("pin_geom")
    np.testing.assert_allclose(g.positions[pin], scene.handle_poses()[:, :3].mean(axis=0), atol=1e-9)


def test_ik_with_the_torso_reaches_further(scene):
    from dgform.robot.ik import IKConfig

    target = handles((0.0, 0.7, 0.1), 0.0)                 # 0.4 m beyond the board's far edge
    arms_only = solve_ik(scene, target, cfg=IKConfig(restarts=0))
    with_torso = solve_ik(scene, target, cfg=IKConfig(use_torso=True, max_iterations=600))
    assert with_torso.ok and not arms_only.ok
    assert pose_error(scene.forward_kinematics(with_torso.q), target)[0] < 1e-3

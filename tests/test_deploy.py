"""``dgform deploy``: the closed loop on the simulator and on a shipped recording, and where it stops."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from dgform.cli.main import main

REPO = Path(__file__).resolve().parents[1]
POINTS = "400"  # 1 kHz points per rollout: 0.4 s of motion for the short-trained horizon of 4


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, taichi_cpu) -> str:
    from dgform.learn.config import PPOConfig, TrainConfig
    from dgform.task.config import TaskConfig
    from dgform.learn.train import train

    out = tmp_path_factory.mktemp("deploy_run")
    cfg = TrainConfig(algo="dgform", iterations=1, envs=2, ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=4, horizons=1))
    return train(cfg, out=out).checkpoint


def _deploy(capsys, *args: str) -> tuple[int, dict | None, str]:
    rc = main(["deploy", "--points", POINTS, "--demos", str(REPO / "demos"), "--json", *args])
    captured = capsys.readouterr()
    return rc, json.loads(captured.out) if rc == 0 else None, captured.err


def _rows(summary: str, entity: str) -> int:
    """Rows logged to ``entity`` over all its chunks."""
    return sum(int(n) for n in re.findall(rf"^{re.escape(entity)} rows=(\d+)", summary, re.M))


@pytest.mark.slow
def test_sim_deploy_runs_two_rollouts_and_every_file_reads_back(checkpoint, tmp_path, capsys):
    from mcap.reader import make_reader
    from rerun.chunk import RrdReader

    from dgform.core.rig import RIG
    from dgform.cli.robot import load_trajectory
    from dgform.sim.config import SimConfig
    from dgform.sim.pin import executed_handle_poses

    rc, data, _ = _deploy(capsys, "--checkpoint", checkpoint, "--rollouts", "2", "--out", str(tmp_path))
    assert rc == 0
    assert data["rollouts"] == 2
    for key in ("iou_per_rollout", "binary_iou_per_rollout", "plan_ms_per_rollout", "tracking_rms_mm_per_rollout"):
        assert len(data[key]) == 2 and all(np.isfinite(v) for v in data[key]), key
    assert all(v < 5.0 for v in data["tracking_rms_mm_per_rollout"])
    assert data["relative_model"].startswith("Bi-RP from")
    files = [Path(f) for f in data["files"]]
    assert all(f.is_file() for f in files) and not list(tmp_path.rglob(".*tmp"))
    assert {f.name for f in files} == {"frame.npz", "graph.json", "waypoints.npy", "trajectory.npz",
                                       "execution.npz", "joints.mcap", "deploy.rrd"}
    pin = SimConfig.preset("quick").pin
    for k in range(2):
        folder = tmp_path / f"rollout_{k}"
        frame = np.load(folder / "frame.npz")
        assert frame["rgb"].dtype == np.uint8 and frame["rgb"].shape[:2] == frame["depth"].shape
        assert json.loads((folder / "graph.json").read_text())["ok"]
        waypoints = np.load(folder / "waypoints.npy")
        assert waypoints.shape == (5, 2, 7)                     # the start pose + H = 4 policy waypoints
        trajectory = load_trajectory(folder / "trajectory.npz")
        assert len(trajectory.times) == int(POINTS)
        with open(folder / "joints.mcap", "rb") as f:
            messages = [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages()]
        assert len(messages) == int(POINTS)
        assert np.all(np.diff([t for t, _ in messages]) == 1_000_000)  # 1 kHz
        assert messages[0][1]["name"][-7:] == list(RIG.arm_joints[1]) and len(messages[0][1]["position"]) == 19
        # the simulated pin moved exactly as CURI's reached handle poses, at the via-points, command it
        ex = np.load(folder / "execution.npz")
        sim, reached = ex["sim_handles"], ex["reached_steps"]
        assert reached.shape == (4, 2, 7) and sim.shape == (5, 2, 7)
        np.testing.assert_allclose(sim[1:], executed_handle_poses(sim[:-1], reached[:, :, :3], pin), atol=1e-9)
        np.testing.assert_allclose(sim[1:, :, :3], reached[:, :, :3], atol=3e-3)
        np.testing.assert_allclose(reached, ex["handle_poses"][np.round(np.linspace(0, int(POINTS) - 1, 5))
                                                              .astype(int)[1:]])
    summary = str(RrdReader(tmp_path / "deploy.rrd").store().summary())
    assert _rows(summary, "/camera/head/rgb") == 2
    assert _rows(summary, "/board/predicted/nodes") == 8
    assert _rows(summary, "/board/robot/reached") == 2
    assert _rows(summary, "/metrics/tracking_rms_mm") == 2


def test_deploy_on_a_sample_recording_starts_from_its_frame(checkpoint, tmp_path, capsys):
    from dgform.demos.capture.zed import open_rgbd

    capture = REPO / "demos" / "captures" / "rolling_a"
    rc, data, _ = _deploy(capsys, "--checkpoint", checkpoint, "--rollouts", "1", "--source", str(capture),
                          "--out", str(tmp_path))
    assert rc == 0 and data["rollouts"] == 1
    assert data["iou_per_rollout"] == [None]  # no simulator behind a recording
    graph = json.loads((tmp_path / "rollout_0" / "graph.json").read_text())
    assert graph["ok"] and graph["frame"] == 0 and graph["source"] == str(capture / "zed")
    first = next(open_rgbd(capture / "zed").frames(1))
    np.testing.assert_array_equal(np.load(tmp_path / "rollout_0" / "frame.npz")["rgb"], first.rgb)
    waypoints = np.load(tmp_path / "rollout_0" / "waypoints.npy")
    np.testing.assert_allclose(waypoints[0, :, :2].mean(axis=0), np.asarray(graph["nodes"])[0, :2], atol=0.03)


def test_a_frame_without_dough_stops_with_exit_2_naming_the_frame(checkpoint, tmp_path, capsys):
    import cv2

    from dgform.robot.curi import CuriScene
    from dgform.sim.render.rgbd import render_rgbd

    cam = CuriScene().head_camera(320, 180)
    empty = render_rgbd(np.zeros((0, 3)), cam)  # the board and table only
    folder = tmp_path / "frames"
    folder.mkdir()
    cam.save(folder / "camera.json")
    obj = json.loads((folder / "camera.json").read_text())
    (folder / "camera.json").write_text(json.dumps({**obj, "fps": 15}))
    cv2.imwrite(str(folder / "color_0000.png"), empty.rgb[..., ::-1])
    np.save(folder / "depth_0000.npy", empty.depth)
    rc, _, err = _deploy(capsys, "--checkpoint", checkpoint, "--rollouts", "2", "--source", str(folder),
                         "--out", str(tmp_path / "out"))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"{folder}: frame 0:" in lines[0] and "no object graph" in lines[0]
    assert not (tmp_path / "out").exists()  # nothing planned, nothing written

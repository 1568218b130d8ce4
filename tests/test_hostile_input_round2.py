"""Hostile input, second round (issue 29): crafted curation files, archives, frame folders, camera
files, training configs and checkpoints are refused with exit 2 and one line naming the file and
place, before anything is written; a capture folder cannot reach files outside itself."""

from __future__ import annotations

import io
import json
import math
import shutil
import time
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import taichi  # noqa: F401  (its banner, printed on import, would otherwise land in a command's stdout)
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dgform.core.camera import Camera
from dgform.demos.dataset import STATUSES, list_demos, load_curation, read_info
from dgform.core.errors import InputError
from tests.test_hostile_input import assert_refused, npy_header, png_header, run_cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "demos" / "captures" / "rolling_a"
DEEP = "[" * 100_000 + "]" * 100_000
FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# ---- curation files (High; Low: a reversed trim)

@pytest.fixture
def demos(tmp_path):
    for name in ("good", "bad"):
        shutil.copy(ROOT / "demos" / "rolling_c.mcap", tmp_path / f"{name}.mcap")
    return tmp_path


@pytest.mark.parametrize("text", ["[]", DEEP, '{"trim": [5, 1]}', '{"trim": [0, 100000]}', '{"status": 3}',
                                  '{"notes": [1, 2]}', '"accepted"'],
                         ids=["list", "deep", "reversed-trim", "trim-past-the-end", "status", "notes", "string"])
def test_a_bad_curation_file_hides_only_its_own_dataset(demos, text):
    (demos / "bad.curation.json").write_text(text)
    rc, out, err = run_cli(["demos", "list", "--root", demos, "--json"])
    assert rc == 0, err
    listed = {d["name"]: d for d in json.loads(out[out.index("{"):])["demos"]}
    assert listed["good"]["status"] == "pending" and listed["good"]["frames"] > 0
    assert listed["bad"]["status"] == "error" and "bad.curation.json" in listed["bad"]["error"]
    assert_refused(["demos", "curate", "bad", "--root", demos, "--accept"], "bad.curation.json")
    assert (demos / "bad.curation.json").read_text() == text


def test_the_app_starts_beside_a_bad_curation_file(taichi_cpu, demos, tmp_path):
    from app.main import build
    from tests.conftest import free_port

    (demos / "bad.curation.json").write_text(DEEP)
    studio = build(port=free_port(), demos=demos, runs=tmp_path / "runs")
    try:
        assert "good" in studio.demos_panel.choice.options and "bad" not in studio.demos_panel.choice.options
    finally:
        studio.shutdown()
        studio.server.stop()


JSON = st.recursive(st.none() | st.booleans() | st.integers(-10, 10 ** 6) | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                    max_leaves=8)
CURATION = st.fixed_dictionaries({}, optional={"status": st.sampled_from(STATUSES) | JSON,
                                               "trim": st.lists(st.integers(-5, 600), max_size=3) | JSON,
                                               "notes": st.lists(st.text(max_size=5), max_size=3) | JSON,
                                               "updated_utc": JSON}) | JSON


@FUZZ
@given(CURATION)
def test_fuzzed_curation_file(demos, value):
    frames = read_info(demos / "good")["frames"]
    path = demos / "bad.curation.json"
    path.write_text(json.dumps(value))
    try:
        cur = load_curation(demos / "bad", frames)
    except InputError as e:
        assert "bad.curation.json" in str(e)
        assert [d.status for d in list_demos(demos)] == ["error", "pending"]
        return
    assert cur.status in STATUSES and all(isinstance(n, str) for n in cur.notes)
    assert cur.trim is None or (0 <= cur.trim[0] < cur.trim[1] <= frames)
    assert [d.status for d in list_demos(demos)] == [cur.status, "pending"]


# ---- .npz archives whose member is not named *.npy (Medium)

def _archive(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _header_bytes(shape, dtype="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + b"\0" * 64


def test_npz_member_without_the_npy_suffix(tmp_path):
    huge = _header_bytes((10 ** 6, 10 ** 6))
    traj = _archive(tmp_path / "traj.npz", {"times": huge, "poses.npy": _header_bytes((2, 2, 7))})
    assert "times" in assert_refused(["robot", "--trajectory", traj], "traj.npz", tmp_path)
    way = _archive(tmp_path / "w.npz", {"q": huge})
    assert "GiB" in assert_refused(["plan", "--waypoints", way], "w.npz: q", tmp_path)
    text = _archive(tmp_path / "t.npz", {"q": b"not an array"})
    assert "not a .npy array" in assert_refused(["plan", "--waypoints", text], "t.npz", tmp_path)


# ---- frame folders (Medium, Low)

def _frame_folder(path: Path, n: int = 3, **camera) -> Path:
    path.mkdir()
    for k in range(n):
        cv2.imwrite(str(path / f"color_{k:04d}.png"), np.full((24, 32, 3), 100, np.uint8))
        cv2.imwrite(str(path / f"depth_{k:04d}.png"), np.full((24, 32), 900, np.uint16))
    cam = {"K": [[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]], "width": 32, "height": 24, "fps": 15.0, **camera}
    (path / "camera.json").write_text(json.dumps(cam))
    return path


def _import(tmp_path: Path, zed: Path, *extra) -> list:
    return ["demos", "import", "--optitrack", SAMPLE / "optitrack.csv", "--zed", zed, "--out", tmp_path / "out" / "d",
            "--camera-calib", SAMPLE / "camera_calib.json", "--json", *extra]


def test_frame_folder_depth_npy_with_a_huge_header(tmp_path):
    zed = _frame_folder(tmp_path / "zed")
    (zed / "depth_0001.png").unlink()
    npy_header(zed / "depth_0001.npy", (10 ** 6, 10 ** 6), "<f4")
    assert "GiB" in assert_refused(_import(tmp_path, zed), "depth_0001.npy", tmp_path)


def test_frame_folder_colour_png_past_the_pixel_limit(tmp_path):
    zed = _frame_folder(tmp_path / "zed")
    png_header(zed / "color_0001.png", 10_000, 10_000)
    assert "Mpx" in assert_refused(_import(tmp_path, zed), "color_0001.png", tmp_path)


@pytest.mark.parametrize("rows, place", [(["frame", "0", "1", "2"], "column"),
                                         (["frame,time_s", "0,0.0", "1,nan", "2,0.2"], "row 2"),
                                         (["frame,time_s", "0,0.0", "1,0.1", "2,4e7"], "at most"),
                                         (["frame,time_s", "0,0.0", "1,0.1", "2,1e15"], "at most")],
                         ids=["one-column", "nan", "far-future", "absurd"])
def test_timestamps_csv(tmp_path, rows, place):
    zed = _frame_folder(tmp_path / "zed")
    (zed / "timestamps.csv").write_text("\n".join(rows) + "\n")
    start = time.perf_counter()
    assert place in assert_refused(_import(tmp_path, zed), "timestamps.csv", tmp_path)
    assert time.perf_counter() - start < 30.0


def test_mcap_header_stamp_in_the_far_future(tmp_path):
    from dgform.demos.capture.rosbag import Rosbag2Writer, camera_info_msg, image_msg

    bag = tmp_path / "bag"
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    with Rosbag2Writer(bag) as w:
        for s in (1_700_000_000 * 10 ** 9, 1_700_000_000 * 10 ** 9 + 50_000_000, (2 ** 31 - 1) * 10 ** 9):
            w.write("/zed/zed_node/rgb/camera_info", "sensor_msgs/msg/CameraInfo", camera_info_msg(s, K, 32, 24), s)
            w.write("/zed/zed_node/rgb/image_rect_color", "sensor_msgs/msg/Image",
                    image_msg(s, np.full((24, 32, 4), 90, np.uint8), "bgra8"), s)
            w.write("/zed/zed_node/depth/depth_registered", "sensor_msgs/msg/Image",
                    image_msg(s, np.full((24, 32), 0.9, np.float32), "32FC1"), s)
    start = time.perf_counter()
    line = assert_refused(_import(tmp_path, bag), "frame 2", tmp_path)
    assert str(bag) in line and "at most" in line and time.perf_counter() - start < 30.0


@pytest.mark.parametrize("width", ['"abc"', "[320]", "1e400", "true", "0", "2.5"],
                         ids=["text", "list", "overflow", "bool", "zero", "fraction"])
def test_camera_json_with_a_bad_width(tmp_path, width):
    """The frame folder's camera.json, and --camera-calib (a later "width" key wins in JSON)."""
    zed = _frame_folder(tmp_path / "zed")
    text = (zed / "camera.json").read_text()
    (zed / "camera.json").write_text(text[:-1] + f', "width": {width}}}')
    assert "width" in assert_refused(_import(tmp_path, zed), "camera.json", tmp_path)
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps(json.loads((SAMPLE / "camera_calib.json").read_text()))[:-1] + f', "width": {width}}}')
    argv = ["demos", "import", "--optitrack", SAMPLE / "optitrack.csv", "--zed", SAMPLE / "zed",
            "--out", tmp_path / "out" / "d", "--camera-calib", calib, "--json"]
    assert "width" in assert_refused(argv, "calib.json", tmp_path)
    calib.write_text(DEEP)
    assert "nested" in assert_refused(argv, "calib.json", tmp_path)


CAMERA = st.fixed_dictionaries({}, optional={
    "K": st.just([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]]) | JSON,
    "T_board_camera": st.just(np.eye(4).tolist()) | JSON,
    "width": st.integers(-5, 2 ** 40) | JSON, "height": st.integers(-5, 2 ** 40) | JSON}) | JSON


@FUZZ
@given(CAMERA)
def test_fuzzed_camera_json(tmp_path, value):
    path = tmp_path / "cam.json"
    path.write_text(json.dumps(value))
    try:
        cam = Camera.load(path)
    except InputError as e:
        assert str(path) in str(e)
        return
    assert type(cam.width) is int and type(cam.height) is int and cam.width >= 1 and cam.height >= 1
    assert np.all(np.isfinite(cam.K)) and np.all(np.isfinite(cam.T_board_camera))


# ---- the capture folder is the boundary of what an import opens ("also")

def test_symlink_or_metadata_pointing_outside_the_capture_folder(tmp_path):
    secret = tmp_path / "secret"
    secret.mkdir()
    cv2.imwrite(str(secret / "img.png"), np.full((24, 32, 3), 1, np.uint8))
    zed = _frame_folder(tmp_path / "zed")
    (zed / "color_0001.png").unlink()
    (zed / "color_0001.png").symlink_to(secret / "img.png")
    assert "outside the capture folder" in assert_refused(_import(tmp_path, zed), "color_0001.png", tmp_path)
    bag = tmp_path / "bag"
    shutil.copytree(SAMPLE / "zed", bag)
    shutil.move(bag / "zed_0.mcap", secret / "zed_0.mcap")
    meta = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(meta.replace("- zed_0.mcap", "- ../secret/zed_0.mcap"))
    assert "../secret/zed_0.mcap" in (bag / "metadata.yaml").read_text()
    assert "outside the capture folder" in assert_refused(_import(tmp_path, bag), "zed_0.mcap", tmp_path)
    (bag / "metadata.yaml").unlink()
    (bag / "metadata.yaml").symlink_to(secret / "meta.yaml")
    (secret / "meta.yaml").write_text(meta)
    assert "outside the capture folder" in assert_refused(_import(tmp_path, bag), "metadata.yaml", tmp_path)


# ---- training configs and checkpoints (Medium)

@pytest.mark.parametrize("change, place", [({"seed": -1}, "seed"), ({"policy": {"name": "ppo-he", "hidden": -5}},
                                                                    "hidden"),
                                           ({"threads": 1.5}, "threads"), (None, "nested")],
                         ids=["seed", "hidden", "threads", "deep"])
def test_config_file_with_bad_values_writes_no_run(tmp_path, change, place):
    from dgform.learn.config import TrainConfig

    cfg = tmp_path / "cfg.json"
    cfg.write_text(DEEP if change is None else json.dumps({**TrainConfig(algo="ppo-he").to_dict(), **change}))
    line = assert_refused(["train", "--config-file", cfg, "--out", tmp_path / "run"], "cfg.json", tmp_path)
    assert place in line and not (tmp_path / "run").exists()


def _tamper_ppo_he(blob: dict, what: str) -> None:
    if what == "iteration":
        blob["state"]["iteration"] = "x"
    elif what == "optimizer":
        blob["optimizer"] = None
    elif what == "weights":
        key = next(iter(blob["model"]))
        blob["model"][key] = torch.zeros(3, 3)
    elif what == "moments":
        st0 = blob["optimizer"]["state"][0]
        st0["exp_avg"] = torch.zeros(7)
    elif what == "rng":
        blob["torch_rng"] = torch.zeros_like(blob["torch_rng"])


@pytest.mark.parametrize("what, place", [("iteration", "state.iteration"), ("optimizer", "optimizer"),
                                         ("weights", "model"), ("moments", "optimizer.state.0"), ("rng", "torch_rng")])
def test_resume_from_a_checkpoint_that_cannot_continue_the_run(tmp_path, what, place):
    from dgform.learn.checkpoint import build_agent, save_checkpoint
    from dgform.learn.config import TrainConfig
    from dgform.task.config import TaskConfig

    cfg = TrainConfig(algo="ppo-he", envs=2, task=TaskConfig(horizon=2))
    agent = build_agent(cfg)
    opt = torch.optim.Adam(agent.parameters())
    loss = sum(p.sum() for p in agent.parameters())
    loss.backward()
    opt.step()  # moments exist, as after a real update
    run = tmp_path / "run"
    save_checkpoint(run / "checkpoint.pt", cfg, agent, opt, {"iteration": 1, "env_steps": 8, "alpha": 0.1,
                                                              "wall_s": 1.0, "tau": None})
    blob = torch.load(run / "checkpoint.pt", weights_only=True)
    _tamper_ppo_he(blob, what)
    torch.save(blob, run / "checkpoint.pt")
    (run / "config.json").write_text("the config of the first run\n")
    line = assert_refused(["train", "--algo", "ppo-he", "--envs", "2", "--horizon", "2", "--iterations", "2",
                           "--resume", "--out", run], "checkpoint.pt", tmp_path)
    assert place in line
    assert (run / "config.json").read_text() == "the config of the first run\n"


def test_a_whole_checkpoint_still_resumes_its_checks(tmp_path):
    """The checks accept what training itself writes (the shipped checkpoint)."""
    from dgform.learn.checkpoint import check_resume, read_checkpoint
    from dgform.learn.config import TrainConfig

    shipped = ROOT / "demos" / "checkpoints" / "dgform-il-quick.pt"
    blob = read_checkpoint(shipped)
    check_resume(blob, shipped, TrainConfig.from_dict(blob["config"]))
    assert math.isfinite(blob["state"]["alpha"])

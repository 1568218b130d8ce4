"""End to end: a capture (Motive CSV + rosbag2) -> demonstration dataset, via the CLI commands' run()."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dgform.cli.bench.demos import BenchConfig, pin_trajectory, write_bench_capture
from dgform.cli.demos import DemosCurate, DemosImport, DemosInspect, DemosList
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.importer import import_capture
from dgform.demos.capture.synth import SAMPLES
from dgform.demos.dataset import demo_paths, list_demos, load_demo
from dgform.core.errors import InputError

SMALL = BenchConfig(seconds=8.0, width=320, height=180, camera_hz=15.0)
TRUE_OFFSET_S = 0.25  # what write_bench_capture puts between the clocks
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("capture")
    csv, bag, calib = write_bench_capture(d, SMALL)
    return csv, bag, calib


def test_import_contract_and_dataset(capture, tmp_path):
    csv, bag, calib = capture
    out = tmp_path / "demos" / "take1"
    r = DemosImport(optitrack=csv, zed=bag, out=out, camera_calib=calib, json=True).run()
    data = json.loads(r.to_json())
    for key in ("frames", "rollouts", "duration_s", "sync_offset_ms", "sync_residual_ms", "dropped_frames", "path"):
        assert key in data
    assert data["frames"] == 120 and data["dropped_frames"] == 0
    assert data["rollouts"] == 2  # 5 s rolling, a lift, then rolling again
    assert abs(data["sync_offset_ms"] - TRUE_OFFSET_S * 1e3) < 6.0  # a tenth of a camera frame
    mcap, cur = demo_paths(out)
    assert Path(data["path"]) == mcap and mcap.exists() and cur.exists()
    demo = load_demo(out)
    assert demo.frames == 120 and len(demo.rollouts) == 2
    assert demo.graph.ok.mean() > 0.5
    assert len(demo.thumbnails) == 40 and all(t[:2] == b"\xff\xd8" for t in demo.thumbnails.values())
    # handle poses come back in the board frame, at the camera frame times, as the pin really moved
    truth = pin_trajectory(demo.graph.times, SMALL)
    np.testing.assert_allclose(demo.graph.manip[:, :, :3], truth[:, :, :3], atol=4e-3)
    listed = json.loads(DemosList(root=out.parent, json=True).run().to_json())["demos"]
    assert [d["name"] for d in listed] == ["take1"] and listed[0]["status"] == "pending"


def test_reimport_is_idempotent_and_curated_data_is_never_overwritten_silently(capture, tmp_path):
    csv, bag, calib = capture
    out = tmp_path / "take"
    import_capture(csv, bag, out, calib)
    mcap, cur = demo_paths(out)
    stamp = mcap.stat().st_mtime_ns
    again = import_capture(csv, bag, out, calib)
    assert again.unchanged and mcap.stat().st_mtime_ns == stamp
    DemosCurate(name="take", root=tmp_path, accept=True, trim=(10, 100), note="good stroke").run()
    other = tmp_path / "other.csv"
    other.write_text(csv.read_text().replace("Take", "Take2", 1))  # a different capture
    before = (mcap.read_bytes(), cur.read_text())
    with pytest.raises(InputError, match="curated dataset"):
        import_capture(other, bag, out, calib)
    assert (mcap.read_bytes(), cur.read_text()) == before
    r = import_capture(other, bag, out, calib, overwrite=True)
    assert not r.unchanged and load_demo(out).curation.status == "pending"


def test_captures_that_do_not_overlap_write_nothing(capture, tmp_path):
    csv, bag, calib = capture
    cfg = ImportConfig()
    cfg.sync.auto = False
    cfg.sync.clock_offset_s = 100.0
    out = tmp_path / "late"
    with pytest.raises(InputError, match="do not overlap"):
        import_capture(csv, bag, out, calib, cfg)
    assert list(tmp_path.iterdir()) == []


def test_missing_camera_pose_is_an_input_error(capture, tmp_path):
    csv, bag, _ = capture
    with pytest.raises(InputError, match="camera-calib"):
        import_capture(csv, bag, tmp_path / "x", None)


def test_curate_validates_trim_and_status(capture, tmp_path):
    csv, bag, calib = capture
    import_capture(csv, bag, tmp_path / "t", calib)
    with pytest.raises(InputError, match="outside the 120 frames"):
        DemosCurate(name="t", root=tmp_path, trim=(50, 500)).run()
    with pytest.raises(InputError, match="at most one"):
        DemosCurate(name="t", root=tmp_path, accept=True, reject=True).run()
    d = json.loads(DemosCurate(name="t", root=tmp_path, reject=True, json=True).run().to_json())
    assert d["status"] == "rejected" and d["trim"] is None


def test_inspect_contract(capture):
    csv, _, _ = capture
    d = json.loads(DemosInspect(capture=csv, json=True).run().to_json())
    assert d["format_version"] == "1.24" and d["rate_hz"] == 120.0 and d["units"] == "Millimeters"
    last_frame = SMALL.seconds - 1 / SMALL.camera_hz  # mocap runs 0.25 s before to 0.2 s after the camera
    assert d["frames"] == pytest.approx((last_frame + 0.45) * 120, abs=2)
    assert d["rigid_bodies"] == ["LeftWrist", "RightWrist"]
    assert "Board:Corner1" in d["markers"] and 0 < d["occluded_fraction"] < 0.2


SHIPPED = sorted((REPO / "demos" / "captures").glob("*/optitrack.csv"))


@pytest.mark.parametrize("csv", SHIPPED, ids=[p.parent.name for p in SHIPPED])
def test_shipped_sample_captures_import_to_the_shipped_datasets(csv, tmp_path):
    cap = csv.parent
    shutil.copytree(cap, tmp_path / cap.name)
    local = tmp_path / cap.name
    calib = local / "camera_calib.json"
    r = import_capture(local / "optitrack.csv", local / "zed", tmp_path / "out" / cap.name,
                       calib if calib.exists() else None)
    shipped = {d.name: d for d in list_demos(REPO / "demos")}[cap.name]
    assert r.frames == shipped.frames and r.rollouts == shipped.rollouts >= 2
    true_offset_ms = {s.name: s.clock_offset_s for s in SAMPLES}[cap.name] * 1e3
    assert abs(r.sync_offset_ms - true_offset_ms) < 3.0 and r.sync_residual_ms < 3.0
    imported, stored = load_demo(tmp_path / "out" / cap.name).graph, load_demo(REPO / "demos" / cap.name).graph
    assert imported.ok.mean() > 0.8
    # the shipped dataset is what today's importer makes of its capture (0.1 mm: other CPUs' rounding)
    np.testing.assert_array_equal(imported.ok, stored.ok)
    np.testing.assert_allclose(imported.obj[imported.ok], stored.obj[stored.ok], atol=1e-4)
    np.testing.assert_allclose(imported.manip, stored.manip, atol=1e-4)


def test_frame_folder_imports_like_the_rosbag(capture, tmp_path):
    import cv2

    from dgform.core.camera import Camera
    from dgform.demos.capture.zed import open_rgbd

    csv, bag, calib = capture
    folder = tmp_path / "frames"
    folder.mkdir()
    src = open_rgbd(bag)
    rows = ["frame,time_s"]
    for f in src.frames():
        cv2.imwrite(str(folder / f"color_{f.index:05d}.png"), f.rgb[..., ::-1])
        cv2.imwrite(str(folder / f"depth_{f.index:05d}.png"), np.nan_to_num(f.depth * 1000).round().astype(np.uint16))
        rows.append(f"{f.index},{100.0 + f.t:.6f}")
    (folder / "timestamps.csv").write_text("\n".join(rows) + "\n")
    cam = Camera(src.K, Camera.load(calib).T_board_camera, src.width, src.height)
    cam.save(folder / "camera.json")  # extrinsics in the folder: no --camera-calib needed
    a = import_capture(csv, bag, tmp_path / "from_bag", calib)
    b = import_capture(csv, folder, tmp_path / "from_folder")
    assert (b.frames, b.rollouts) == (a.frames, a.rollouts)
    assert b.sync_offset_ms == pytest.approx(a.sync_offset_ms, abs=2.0)
    np.testing.assert_allclose(load_demo(tmp_path / "from_folder").graph.manip,
                               load_demo(tmp_path / "from_bag").graph.manip, atol=2e-3)


def test_cli_prints_one_json_object_and_one_error_line(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "dgform.cli.main", "demos", "list", "--root", str(REPO / "demos"), "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    names = [d["name"] for d in json.loads(out.stdout)["demos"]]
    assert names == sorted(p.parent.name for p in SHIPPED)
    bad = tmp_path / "bad.csv"
    bad.write_text("Frame,Time\n0,0\n")
    out = subprocess.run([sys.executable, "-m", "dgform.cli.main", "demos", "inspect", str(bad), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and str(bad) in out.stderr and "line 1" in out.stderr


def test_a_recording_that_changes_between_the_two_passes_is_named_and_nothing_is_written(capture, tmp_path,
                                                                                         monkeypatch):
    """The importer reads the frames twice (the sync, then the graphs). If the recording is cut short
    in between (still being copied, say), the import stops with an error naming it and writes nothing."""
    from dgform.demos.capture.frame_processor import FrameProcessor

    csv, bag, calib = capture
    copy = tmp_path / "bag"
    shutil.copytree(bag, copy)
    scan = FrameProcessor.scan

    def scan_then_cut(self, source, progress):
        out = scan(self, source, progress)
        mcap = next(copy.glob("*.mcap"))
        mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
        return out

    monkeypatch.setattr(FrameProcessor, "scan", scan_then_cut)
    out = tmp_path / "take"
    with pytest.raises(InputError) as e:
        import_capture(csv, copy, out, calib)
    assert str(copy) in str(e.value), str(e.value)
    assert not any(tmp_path.glob("take*"))

"""`dgform graph` and `dgform bench graph`: JSON keys, file formats, bad input -> exit 2."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dgform.cli import main as cli
from dgform.core.errors import InputError
from dgform.cli.graph import Graph
from dgform.sim.render.rgbd import render_rgbd, topdown_camera

KEYS = {"ok", "reason", "nodes", "pixels", "edges", "area_m2", "centre_px"}


@pytest.fixture(scope="module")
def frame_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("frame")
    rng = np.random.default_rng(0)
    r = 0.17 * np.sqrt(rng.uniform(0, 1, 8000))
    a = rng.uniform(0, 2 * np.pi, 8000)
    parts = np.column_stack([r * np.cos(a) + 0.02, 0.7 * r * np.sin(a), rng.uniform(0, 0.04, 8000)])
    cam = topdown_camera()
    f = render_rgbd(parts, cam)
    cv2.imwrite(str(d / "rgb.png"), f.rgb[..., ::-1])
    np.save(d / "depth.npy", f.depth)
    cv2.imwrite(str(d / "depth.png"), np.rint(np.nan_to_num(f.depth) * 1000).astype(np.uint16))
    cam.save(d / "camera.json")
    return d


@pytest.fixture
def graph_cli(monkeypatch):
    """The real CLI entry point, assembled with this area's subcommands only."""
    monkeypatch.setattr(cli, "COMMANDS", [("graph", ("dgform.cli.graph", "Graph")),
                                          ("bench", [("graph", ("dgform.cli.bench.graph", "BenchGraph")),
                                                     ("sim", ("dgform.cli.bench.sim", "BenchSim"))])])
    return cli.main


def test_graph_json_with_camera(frame_files, graph_cli, capsys):
    d = frame_files
    rc = graph_cli(["graph", "--rgb", str(d / "rgb.png"), "--depth", str(d / "depth.npy"),
                    "--camera", str(d / "camera.json"), "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    data = json.loads(out)  # exactly one JSON object on stdout
    assert KEYS <= set(data) and data["ok"] is True and data["reason"] == ""
    nodes = np.array(data["nodes"])
    assert nodes.shape == (9, 3) and np.array(data["pixels"]).shape == (9, 2)
    assert nodes[0, :2] == pytest.approx([0.02, 0.0], abs=0.008)
    assert nodes[1, 0] == pytest.approx(0.02 + 0.17, abs=0.015)
    assert len(data["edges"]) == 16 and data["area_m2"] == pytest.approx(np.pi * 0.17 * 0.119, rel=0.12)
    assert data["centre_px"] == pytest.approx(data["pixels"][0])


def test_png_depth_in_millimetres_matches_npy(frame_files):
    d = frame_files
    a = Graph(rgb=d / "rgb.png", depth=d / "depth.npy", camera=d / "camera.json").run().data
    b = Graph(rgb=d / "rgb.png", depth=d / "depth.png", camera=d / "camera.json").run().data
    np.testing.assert_allclose(a["nodes"], b["nodes"], atol=2e-3)


def test_orthographic_default_uses_the_sim_scale(frame_files):
    d = frame_files
    res = Graph(rgb=d / "rgb.png", depth=d / "depth.npy").run()
    assert res.data["ok"] and res.data["mode"] == "orthographic"
    assert "area" in res.summary
    scaled = Graph(rgb=d / "rgb.png", depth=d / "depth.npy", meters_per_pixel=0.01).run().data
    ratio = np.array(scaled["nodes"])[1, 0] / np.array(res.data["nodes"])[1, 0]
    assert ratio == pytest.approx(0.01 / 0.00729, rel=0.02)


def test_failure_is_reported_not_raised(tmp_path):
    cv2.imwrite(str(tmp_path / "board.png"), np.full((64, 64, 3), (200, 180, 165), np.uint8))
    np.save(tmp_path / "d.npy", np.ones((64, 64), np.float32))
    data = json.loads(Graph(rgb=tmp_path / "board.png", depth=tmp_path / "d.npy").run().to_json())
    assert data["ok"] is False and "no dough" in data["reason"] and data["nodes"] is None


def test_bad_files_exit_2_with_one_line(frame_files, tmp_path, graph_cli, capsys):
    d = frame_files
    np.save(tmp_path / "small.npy", np.ones((10, 10), np.float32))
    (tmp_path / "cam.json").write_text('{"K": [[1, 0], [0, 1]], "T_board_camera": []}')
    (tmp_path / "notimage.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "d8.png"), np.zeros((128, 128), np.uint8))
    cases = [
        (["--rgb", str(tmp_path / "notimage.png"), "--depth", str(d / "depth.npy")], "notimage.png"),
        (["--rgb", str(d / "rgb.png"), "--depth", str(tmp_path / "small.npy")], "small.npy"),
        (["--rgb", str(d / "rgb.png"), "--depth", str(tmp_path / "d8.png")], "16-bit"),
        (["--rgb", str(d / "rgb.png"), "--depth", str(d / "depth.npy"), "--camera", str(tmp_path / "cam.json")],
         "cam.json"),
        (["--rgb", str(d / "missing.png"), "--depth", str(d / "depth.npy")], "missing.png"),
    ]
    for args, needle in cases:
        rc = graph_cli(["graph", *args, "--json"])
        cap = capsys.readouterr()
        assert rc == 2 and cap.out == ""
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], (args, cap.err)


def test_camera_of_another_size_is_rejected(frame_files, tmp_path):
    cam = topdown_camera()
    cam_json = cam.to_json()
    cam_json["width"] = 256
    (tmp_path / "wide.json").write_text(json.dumps(cam_json))
    with pytest.raises(InputError, match="wide.json"):
        Graph(rgb=frame_files / "rgb.png", depth=frame_files / "depth.npy", camera=tmp_path / "wide.json").run()


@pytest.mark.slow
def test_bench_graph_json(graph_cli, capsys):
    rc = graph_cli(["bench", "graph", "--repeats", "3", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("ms_per_frame_128", "ms_per_frame_720p", "ms_per_batch64_extract", "ms_per_batch64_render",
                "baseline_ms_threshold_contour_moments_128", "ratio_128_to_baseline"):
        assert data[key] > 0
    assert data["batch64_ok"] == 64

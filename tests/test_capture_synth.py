"""``dgform demos synth``: the simulated capture is written in the real formats and imports back."""

from __future__ import annotations

from dataclasses import replace

import pytest

from dgform.demos.capture.importer import import_capture
from dgform.demos.capture.optitrack import read_motive_csv
from dgform.demos.capture.synth import SAMPLES, write_capture
from dgform.demos.capture.zed import open_rgbd
from dgform.demos.dataset import load_demo


@pytest.mark.slow
def test_synthetic_capture_round_trip(taichi_cpu, tmp_path):
    cfg = replace(SAMPLES[1], rollouts=2, roll_steps=16, lift_steps=15)  # paper preset: quick is too coarse
    cap = write_capture(cfg, tmp_path / "cap")
    assert sorted(p.name for p in cap.directory.iterdir()) == ["camera_calib.json", "optitrack.csv", "zed"]
    take = read_motive_csv(cap.optitrack)
    assert take.format_version == "1.23" and take.rate_hz == 120.0 and take.units == "Millimeters"
    assert not take.names("Rigid Body")  # this sample has wrist marker clusters only
    assert 0 < take.occluded_fraction < 0.3
    src = open_rgbd(cap.zed)
    assert (src.width, src.height) == (320, 180) and src.topics["color"].endswith("rgb/image_rect_color")
    r = import_capture(cap.optitrack, cap.zed, tmp_path / "demo", cap.camera_calib)
    assert r.rollouts == 2
    assert abs(r.sync_offset_ms - cfg.clock_offset_s * 1e3) < 10.0
    demo = load_demo(tmp_path / "demo")
    assert demo.graph.ok.mean() > 0.5
    # the imported handles are the simulated pin's ends: 2 * half_length apart, at the rolling height
    span = ((demo.graph.manip[:, 1, :3] - demo.graph.manip[:, 0, :3]) ** 2).sum(-1) ** 0.5
    assert abs(span.mean() - 0.3) < 0.005

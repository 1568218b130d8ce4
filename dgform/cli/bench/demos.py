"""``dgform bench demos``: how long importing a long capture takes.

What it measures: ``import_capture`` end to end (CSV parse, board frame, MCAP decode of every colour
and depth frame, downscale, graph extraction, sync, rollouts, dataset write) on a capture of
``seconds`` of 120 Hz mocap and 30 Hz bgra8 + 32FC1 RGB-D at 1280x720. The capture is synthesised
into a temp dir first (not timed) with fast analytic frames instead of the simulator: a head-camera
view of the board, an elliptical dough slab that thins over time, and the pin drawn as a thick
line, rolled in rollouts separated by lifts. The baseline is real time: ``realtime_factor`` is the
capture's duration over the import time. ``import_cpu_s`` (both threads) and the 1-minute load
average are reported too: on a shared machine the wall time mostly measures the other processes.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.camera import Camera, intrinsics, look_at
from dgform.demos.capture.rosbag import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, Rosbag2Writer, camera_info_msg, image_msg
from dgform.demos.capture.synth import STAMP_EPOCH_NS, SynthConfig, mocap_streams
from dgform.demos.capture.optitrack import write_motive_csv
from dgform.core.geometry import quat_from_yaw
from dgform.core.rig import FromRig, rig_field

# Look of the analytic frames (colours as the simulator's renderer uses, so segmentation behaves alike).
BOARD_RGB, TABLE_RGB, DOUGH_RGB, PIN_RGB = (165, 180, 200), (95, 95, 100), (225, 190, 120), (120, 45, 35)


@dataclass(frozen=True)
class BenchConfig(FromRig):
    seconds: float = 60.0
    width: int = 1280
    height: int = 720
    camera_hz: float = 30.0
    mocap_hz: float = 120.0
    rollout_s: float = 5.0
    lift_s: float = 1.0
    pin_radius_m: float = rig_field(lambda rig: rig.pin_radius_m)
    pin_half_length_m: float = rig_field(lambda rig: rig.pin_half_length_m)
    board_size_m: tuple[float, float] = rig_field(lambda rig: rig.board_size_m)
    dough_volume_m3: float = rig_field(lambda rig: rig.dough_volume_m3)


def pin_trajectory(t: np.ndarray, cfg: BenchConfig) -> np.ndarray:
    """Handle poses [T,2,7]: back-and-forth strokes, a lift and a new yaw between rollouts."""
    period = cfg.rollout_s + cfg.lift_s
    k, phase = np.divmod(t, period)
    yaw = 0.6 * np.sin(1.3 * k)
    rolling = phase < cfg.rollout_s
    stroke = 0.1 * np.sin(2 * np.pi * np.minimum(phase, cfg.rollout_s) / 2.5)
    lift = np.where(rolling, 0.0, 0.04 * np.sin(np.pi * (phase - cfg.rollout_s) / cfg.lift_s))
    height = 0.05 + 0.04 * np.exp(-t / 30.0)
    centre = np.stack([-np.sin(yaw) * stroke, np.cos(yaw) * stroke, height + cfg.pin_radius_m + lift], axis=-1)
    axis = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    q = quat_from_yaw(yaw)
    return np.stack([np.concatenate([centre - cfg.pin_half_length_m * axis, q], -1),
                     np.concatenate([centre + cfg.pin_half_length_m * axis, q], -1)], axis=1)


class FastFrames:
    """Analytic RGB-D frames of the scene from a fixed head camera (a few ms each at 720p)."""

    def __init__(self, cfg: BenchConfig):
        self.cfg = cfg
        K = intrinsics(cfg.width, cfg.height, 44.0)
        self.camera = Camera(K, look_at(np.array([0.0, -0.75, 0.65]), np.zeros(3)), cfg.width, cfg.height)
        v, u = np.mgrid[0:cfg.height, 0:cfg.width].astype(np.float32)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        A = rays @ self.camera.T_board_camera[:3, :3].T.astype(np.float32)
        self.o = self.camera.T_board_camera[:3, 3].astype(np.float32)
        self.inv_az = (1.0 / A[..., 2]).astype(np.float32)  # z-depth of the plane z = h is (h - o_z) / A_z
        d0 = -self.o[2] * self.inv_az
        x, y = self.o[0] + A[..., 0] * d0, self.o[1] + A[..., 1] * d0
        on_board = (np.abs(x) < cfg.board_size_m[0] / 2) & (np.abs(y) < cfg.board_size_m[1] / 2)
        self.bg = np.where(on_board[..., None], BOARD_RGB, TABLE_RGB).astype(np.uint8)
        self.bg_depth = np.where(d0 > 0, d0, np.nan).astype(np.float32)

    def render(self, t: float, handles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import cv2

        h = 0.05 + 0.04 * np.exp(-t / 30.0)
        r = np.sqrt(self.cfg.dough_volume_m3 / (np.pi * h))
        a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        outline = np.stack([1.15 * r * np.cos(a), 0.87 * r * np.sin(a), np.full_like(a, h)], axis=-1)
        poly = np.round(self.camera.project(outline)[0]).astype(np.int32)
        rgb = self.bg.copy()
        cv2.fillPoly(rgb, [poly], DOUGH_RGB)
        mask = np.zeros(rgb.shape[:2], np.uint8)
        cv2.fillPoly(mask, [poly], 1)
        depth = self.bg_depth.copy()
        np.copyto(depth, (h - self.o[2]) * self.inv_az, where=mask.astype(bool))
        uv, z = self.camera.project(handles[:, :3])
        thick = max(2, int(2 * self.cfg.pin_radius_m * self.camera.K[0, 0] / z.mean()))
        p0, p1 = tuple(int(v) for v in uv[0]), tuple(int(v) for v in uv[1])
        cv2.line(rgb, p0, p1, PIN_RGB, thick)
        cv2.line(depth, p0, p1, float(z.mean() - self.cfg.pin_radius_m), thick)
        return rgb, depth


def write_bench_capture(directory: Path, cfg: BenchConfig) -> tuple[Path, Path, Path]:
    synth = SynthConfig(mocap_hz=cfg.mocap_hz, clock_offset_s=0.25, gap_rate_hz=0.2, board_size_m=cfg.board_size_m)
    rng = np.random.default_rng(0)
    frames = FastFrames(cfg)
    t_steps = np.arange(0.0, cfg.seconds, 1.0 / cfg.camera_hz)
    handles = pin_trajectory(t_steps, cfg)
    t_mo, streams = mocap_streams(synth, t_steps, handles, frames.camera.T_board_camera, rng)
    csv = write_motive_csv(directory / "optitrack.csv", t_mo, streams, rate_hz=cfg.mocap_hz)
    alpha = np.full((cfg.height, cfg.width, 1), 255, np.uint8)
    with Rosbag2Writer(directory / "zed") as bag:
        for k, t in enumerate(t_steps):
            stamp = STAMP_EPOCH_NS + int(round(t * 1e9))
            if k % 30 == 0:
                bag.write(INFO_TOPIC, "sensor_msgs/msg/CameraInfo",
                          camera_info_msg(stamp, frames.camera.K, cfg.width, cfg.height), stamp)
            rgb, depth = frames.render(t, handles[k])
            bag.write(COLOR_TOPIC, "sensor_msgs/msg/Image",
                      image_msg(stamp, np.concatenate([rgb[..., ::-1], alpha], axis=2), "bgra8"), stamp)
            bag.write(DEPTH_TOPIC, "sensor_msgs/msg/Image", image_msg(stamp, depth, "32FC1"), stamp)
    calib = frames.camera.save(directory / "camera_calib.json")
    return csv, directory / "zed", calib


def bench_import(cfg: BenchConfig) -> dict:
    from dgform.demos.capture.importer import import_capture

    with tempfile.TemporaryDirectory(prefix="dgform-bench-demos-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        csv, bag, calib = write_bench_capture(tmp, cfg)
        synth_s = time.perf_counter() - t0
        bag_bytes = sum(f.stat().st_size for f in bag.iterdir())
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        r = import_capture(csv, bag, tmp / "out" / "bench", calib)
        import_s, import_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    return {"import_s": import_s, "import_cpu_s": import_cpu_s, "load_average": load, "mocap_frames": int(round(cfg.seconds * cfg.mocap_hz)),
            "rgbd_frames": int(round(cfg.seconds * cfg.camera_hz)), "resolution": f"{cfg.width}x{cfg.height}",
            "realtime_factor": cfg.seconds / import_s, "capture_s": cfg.seconds, "imported_frames": r.frames,
            "rollouts": r.rollouts, "sync_offset_ms": r.sync_offset_ms, "true_offset_ms": 250.0,
            "bag_mb": bag_bytes / 1e6, "synthesis_s": synth_s}


@dataclass
class BenchDemos(Command):
    """Time the import of a long capture (synthesised quickly into a temp dir first)."""

    seconds: float = BenchConfig.seconds
    width: int = BenchConfig.width
    height: int = BenchConfig.height
    camera_hz: float = BenchConfig.camera_hz
    mocap_hz: float = BenchConfig.mocap_hz

    def run(self) -> CommandResult:
        data = bench_import(BenchConfig(self.seconds, self.width, self.height, self.camera_hz, self.mocap_hz))
        return CommandResult(data, summary_lines("demonstration import benchmark", data))

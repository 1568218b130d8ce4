"""Synthetic captures: what the real devices would record of a scripted, human-like rolling.

The simulator rolls the dough in a few rollouts (the scripted back-and-forth stroke, then the pin is
lifted and set down again, as a person does). From the handle trajectory this writes a Motive CSV
(120 Hz, y-up, wrist markers or rigid bodies, four board-corner markers, marker noise, occlusion gaps,
an unlabelled stray marker), a ZED-style rosbag2 MCAP from the head camera (bgra8 + 32FC1 +
CameraInfo, stamps offset from the mocap clock) and a camera calibration JSON. ``import_capture``
reads them back like real ones; the known clock offset checks the automatic sync.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.optitrack import MocapStream, write_motive_csv
from dgform.demos.capture.rosbag import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, Rosbag2Writer, camera_info_msg, image_msg
from dgform.core.geometry import (
    invert_transform,
    make_transform,
    matrix_to_quat,
    pose_to_transform,
    quat_from_yaw,
    transform_points,
)
from dgform.core.progress import Progress, silent
from dgform.core.rig import FromRig, rig_field

# Motive world (y-up) from the board frame: board x -> Motive x, board z (up) -> Motive y.
R_MOTIVE_BOARD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# Wrist marker cluster in the wrist frame: centroid at the origin, first->second along x, normal +z.
WRIST_MARKERS = np.array([[-0.03, -0.01, -0.005], [0.03, -0.01, -0.005], [0.0, 0.03, -0.005], [0.0, -0.01, 0.015]])
STAMP_EPOCH_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z


@dataclass(frozen=True)
class SynthConfig(FromRig):
    name: str = "sample"
    seed: int = 0
    preset: str = "paper"
    rollouts: int = 3
    roll_steps: int = 28
    """Scripted rolling steps per rollout (one back-and-forth stroke at the default period)."""
    stroke_m: float = 0.1
    """Half the stroke length (the scripted policy's amplitude)."""
    lift_steps: int = 18
    """Steps to lift the pin (and as many to set it down)."""
    lift_m_per_step: float = 0.001
    """How far the pin rises (and comes back down) per step between rollouts: a slow lift, as the
    shipped samples were recorded (PlasticineLab's 1 mm, below the task's 5 mm limit)."""
    step_s: float = 1.0 / 30.0
    """Demonstrator time per simulator action step."""
    camera_every: int = 2
    """Render every k-th step: 15 Hz at the default step time."""
    width: int = 320
    height: int = 180
    mocap_hz: float = 120.0
    clock_offset_s: float = 0.35
    """True offset: mocap time = camera time + this (the camera started later)."""
    marker_noise_m: float = 0.0004
    depth_noise_m: float = 0.001
    gap_rate_hz: float = 0.6
    """Occlusion gaps per wrist marker per second (each 30-150 ms)."""
    wrists_as: str = "rigid_body"
    """"rigid_body" (with their markers) or "markers" (clusters only)."""
    camera_body: bool = False
    """Track the camera with a rigid body (``ZED``) instead of shipping a calibration file."""
    csv_version: str = "1.24"
    units: str = "Millimeters"
    board_size_m: tuple[float, float] = rig_field(lambda rig: rig.board_size_m)
    motive_origin_m: tuple[float, float, float] = (0.4, 0.92, -0.3)
    """Board centre in Motive's world (its origin is on the floor, y up)."""
    motive_yaw: float = 0.3
    """Rotation of the board about Motive's vertical axis."""


SAMPLES: tuple[SynthConfig, ...] = (
    SynthConfig(name="rolling_a", seed=1),
    SynthConfig(name="rolling_b", seed=2, wrists_as="markers", csv_version="1.23", clock_offset_s=-0.2,
                motive_yaw=-0.5),
    SynthConfig(name="rolling_c", seed=3, camera_body=True, csv_version="1.21", units="Centimeters",
                clock_offset_s=0.6, rollouts=2),
)


@dataclass
class SynthCapture:
    directory: Path
    optitrack: Path
    zed: Path
    camera_calib: Path | None
    clock_offset_s: float
    frames: int
    mocap_frames: int


def plan_and_simulate(cfg: SynthConfig, progress: Progress):
    """Run the human-like rolling; returns step times, handle poses [S,2,7] and rendered frames."""
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.sim.render.config import HeadCameraConfig
    from dgform.sim.render.rgbd import head_camera, render_rgbd
    from dgform.sim.scripted import RollingScript, scripted_rolling_targets

    sim_cfg = SimConfig.preset(cfg.preset)
    env = DoughEnv(sim_cfg, 1, seed=cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    camera = head_camera(HeadCameraConfig(width=cfg.width, height=cfg.height), rng)
    script = RollingScript(amplitude_m=cfg.stroke_m)
    phases = []
    for k in range(cfg.rollouts):
        phases += ["roll"] * cfg.roll_steps
        if k < cfg.rollouts - 1:
            phases += ["up"] * cfg.lift_steps + ["down"] * cfg.lift_steps
    poses, frames = [env.handle_poses()[0]], []
    roll_step = 0
    for s, phase in enumerate(phases):
        if s % cfg.camera_every == 0:
            frames.append(render_rgbd(env.particles()[0], camera, pin_ends=env.handle_poses()[0, :, :3],
                                      pin_radius=env.pin_radius))
        h = env.handle_poses()
        if phase == "roll":
            target = scripted_rolling_targets(h, roll_step, env.pin_radius, script=script)
            roll_step += 1
        else:
            target = h[..., :3].copy()
            target[..., 2] += cfg.lift_m_per_step * (1.0 if phase == "up" else -1.0)
        env.step(target)
        poses.append(env.handle_poses()[0])
        progress.update(s + 1, len(phases) + 1, f"simulating step {s + 1}/{len(phases)}")
    times = np.arange(len(poses)) * cfg.step_s
    return times, np.array(poses), frames, camera


def motive_from_board(cfg: SynthConfig) -> np.ndarray:
    yaw = np.array([[np.cos(cfg.motive_yaw), 0.0, np.sin(cfg.motive_yaw)], [0.0, 1.0, 0.0],
                    [-np.sin(cfg.motive_yaw), 0.0, np.cos(cfg.motive_yaw)]])
    return make_transform(yaw @ R_MOTIVE_BOARD, np.asarray(cfg.motive_origin_m))


def mocap_streams(cfg: SynthConfig, times: np.ndarray, handles: np.ndarray, camera_T: np.ndarray,
                  rng: np.random.Generator) -> tuple[np.ndarray, list[MocapStream]]:
    """Motive-frame streams at mocap rate: wrists (from the handles), board corners, a stray marker."""
    from scipy.interpolate import CubicSpline
    from scipy.ndimage import gaussian_filter1d

    wcfg = ImportConfig().wrists
    # Mocap starts clock_offset_s before the camera's first frame and stops 0.2 s after its last.
    t_cam = np.arange(-cfg.clock_offset_s, times[-1] + 0.2, 1.0 / cfg.mocap_hz)
    n = len(t_cam)
    tc = np.clip(t_cam, times[0], times[-1])
    pos = CubicSpline(times, handles[:, :, :3], axis=0)(tc)
    yaw = np.interp(tc, times, np.unwrap(2.0 * np.arctan2(handles[:, 0, 6], handles[:, 0, 3])))
    tremor = gaussian_filter1d(rng.normal(0, 2e-3, (n, 2, 3)), sigma=6.0, axis=0)
    T_mb = motive_from_board(cfg)
    streams = []
    for side, (name, offset) in enumerate(((wcfg.left_name, wcfg.left_to_handle),
                                           (wcfg.right_name, wcfg.right_to_handle))):
        q = quat_from_yaw(yaw)
        T_board_handle = pose_to_transform(np.concatenate([pos[:, side] + tremor[:, side], q], axis=1))
        T_motive_wrist = T_mb @ T_board_handle @ invert_transform(pose_to_transform(np.asarray(offset)))
        markers = np.einsum("tij,kj->tki", T_motive_wrist[:, :3, :3], WRIST_MARKERS) + T_motive_wrist[:, None, :3, 3]
        marker_valid = _gaps(n, len(WRIST_MARKERS), cfg, rng)
        body_valid = marker_valid.sum(axis=1) >= 3  # Motive tracks a rigid body while 3 markers show
        if cfg.wrists_as == "rigid_body":
            streams.append(MocapStream(name, "Rigid Body", T_motive_wrist[:, :3, 3], body_valid,
                                       matrix_to_quat(T_motive_wrist[:, :3, :3]),
                                       np.full(n, cfg.marker_noise_m)))
        kind = "Rigid Body Marker" if cfg.wrists_as == "rigid_body" else "Marker"
        for k in range(len(WRIST_MARKERS)):
            noisy = markers[:, k] + rng.normal(0, cfg.marker_noise_m, (n, 3))
            streams.append(MocapStream(f"{name}:Marker{k + 1}", kind, noisy, marker_valid[:, k]))
    L, W = cfg.board_size_m
    corners = np.array([[-L / 2, -W / 2, 0], [L / 2, -W / 2, 0], [L / 2, W / 2, 0], [-L / 2, W / 2, 0]])
    for k, c in enumerate(transform_points(T_mb, corners)):
        streams.append(MocapStream(f"Board:Corner{k + 1}", "Marker",
                                   c + rng.normal(0, cfg.marker_noise_m * 0.5, (n, 3)),
                                   np.ones(n, bool)))
    if cfg.camera_body:
        T_cam = T_mb @ camera_T
        streams.append(MocapStream("ZED", "Rigid Body", np.repeat(T_cam[None, :3, 3], n, 0),
                                   np.ones(n, bool), np.repeat(matrix_to_quat(T_cam[:3, :3])[None], n, 0),
                                   np.full(n, cfg.marker_noise_m)))
    stray = np.zeros(n, bool)
    a = rng.integers(0, max(1, n - 30))
    stray[a:a + 30] = True
    streams.append(MocapStream("Unlabeled 1001", "Marker", np.repeat(transform_points(T_mb, [[0.3, 0.25, 0.4]]),
                                                                      n, 0), stray))
    return t_cam + cfg.clock_offset_s, streams


def _gaps(n: int, k: int, cfg: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """Marker visibility [n,k] with random occlusion gaps of 30-150 ms."""
    valid = np.ones((n, k), bool)
    duration = n / cfg.mocap_hz
    for j in range(k):
        for _ in range(rng.poisson(cfg.gap_rate_hz * duration)):
            a = int(rng.integers(0, n))
            valid[a:a + int(rng.uniform(0.03, 0.15) * cfg.mocap_hz), j] = False
    return valid


def write_capture(cfg: SynthConfig, out_dir: str | Path, progress: Progress | None = None) -> SynthCapture:
    """Simulate and write ``out_dir/{optitrack.csv, zed/, camera_calib.json}`` (replaced atomically)."""
    progress = progress or silent()
    out_dir = Path(out_dir)
    rng = np.random.default_rng(cfg.seed + 1000)
    times, handles, frames, camera = plan_and_simulate(cfg, progress)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        t_mo, streams = mocap_streams(cfg, times, handles, camera.T_board_camera, rng)
        write_motive_csv(tmp / "optitrack.csv", t_mo, streams, version=cfg.csv_version, units=cfg.units,
                         rate_hz=cfg.mocap_hz, timecode=cfg.csv_version >= "1.23", take_name=cfg.name)
        frame_times = times[::cfg.camera_every][:len(frames)]
        with Rosbag2Writer(tmp / "zed") as bag:
            for k, (t, f) in enumerate(zip(frame_times, frames)):
                stamp = STAMP_EPOCH_NS + int(round(t * 1e9))
                if k % 5 == 0:
                    bag.write(INFO_TOPIC, "sensor_msgs/msg/CameraInfo",
                              camera_info_msg(stamp, camera.K, cfg.width, cfg.height), stamp)
                bgra = np.concatenate([f.rgb[..., ::-1], np.full(f.rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)
                depth = f.depth + rng.normal(0, cfg.depth_noise_m, f.depth.shape).astype(np.float32)
                depth = np.round(depth * 1000.0) / 1000.0  # millimetre steps, as ZED depth at this range
                bag.write(COLOR_TOPIC, "sensor_msgs/msg/Image", image_msg(stamp, bgra, "bgra8"), stamp)
                bag.write(DEPTH_TOPIC, "sensor_msgs/msg/Image", image_msg(stamp, depth.astype(np.float32), "32FC1"), stamp)
        calib = None
        if not cfg.camera_body:
            calib = tmp / "camera_calib.json"
            camera.save(calib)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return SynthCapture(out_dir, out_dir / "optitrack.csv", out_dir / "zed",
                        out_dir / "camera_calib.json" if calib else None, cfg.clock_offset_s, len(frames),
                        len(t_mo))

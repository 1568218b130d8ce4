"""Capture -> demonstration: mocap + RGB-D, synchronised and abstracted into a graph sequence on disk.

Steps: read the Motive CSV, find the board frame, turn the wrists into handle poses; stream the RGB-D
frames (downscaled) for the pin-passage signal; estimate the clock offset; sample the handles at the
frame times; stream the frames again for the object graphs, each seeing the pin and the hands where
the synced pose puts them, and thumbnails; split rollouts; write ``NAME.mcap`` +
``NAME.curation.json``. Nothing is written when any step fails.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dgform import __version__
from dgform.core import atomic
from dgform.core.camera import Camera
from dgform.demos.capture.board import camera_from_body, find_board, handle_poses
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.frame_processor import FrameProcessor
from dgform.demos.capture.optitrack import read_motive_csv
from dgform.demos.capture.rollouts import split_rollouts
from dgform.demos.capture.sync import estimate_offset, mocap_signal, rolling_axis, sample_handles
from dgform.demos.capture.zed import RGBDSource, inside, open_rgbd
from dgform.demos.dataset import FORMAT, Curation, DemoRecord, demo_paths, load_curation, read_info, write_demo
from dgform.core.errors import InputError
from dgform.core.npio import read_json
from dgform.core.progress import Progress, silent

DIGEST_SAMPLE_BYTES = 1 << 20


@dataclass
class ImportResult:
    path: str
    frames: int
    rollouts: int
    duration_s: float
    sync_offset_ms: float
    sync_residual_ms: float | None
    dropped_frames: int
    unchanged: bool = False
    """True when the same capture was imported before: nothing was rewritten."""
    warnings: list[str] = field(default_factory=list)


def capture_digest(paths: list[Path], cfg: ImportConfig) -> str:
    """Identity of a capture + config + dataset format: whole small files, size + head + tail of
    large ones (hashing a multi-GB recording would cost more than importing it)."""
    h = hashlib.sha256(json.dumps([FORMAT, __version__, asdict(cfg)], sort_keys=True, default=str).encode())
    files = sorted(f for p in paths for f in _capture_files(p) if f.is_file())
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.name}:{size}".encode())
        with open(f, "rb") as fh:
            h.update(fh.read(DIGEST_SAMPLE_BYTES))
            if size > 2 * DIGEST_SAMPLE_BYTES:
                fh.seek(size - DIGEST_SAMPLE_BYTES)
                h.update(fh.read())
    return h.hexdigest()


def _capture_files(path: Path) -> list[Path]:
    """A file, or every file under a folder, each inside it (a symlink out of it is refused)."""
    return [path] if path.is_file() else [inside(path, f) for f in path.rglob("*")]


def import_capture(optitrack: str | Path, zed: str | Path, out: str | Path, camera_calib: str | Path | None = None,
                   cfg: ImportConfig | None = None, overwrite: bool = False,
                   progress: Progress | None = None) -> ImportResult:
    """Import one capture; re-importing the same capture returns the stored result (``unchanged``),
    and a dataset from another capture (or from this one with another configuration or version of the
    importer) is only replaced with ``overwrite``."""
    cfg = cfg or ImportConfig()
    progress = progress or silent()
    optitrack, zed = Path(optitrack), Path(zed)
    mcap_path, cur_path = demo_paths(out)
    inputs = [optitrack, zed] + ([Path(camera_calib)] if camera_calib else [])
    for p in inputs:
        if not p.exists():
            raise InputError(p, "", "not found")
    digest = capture_digest(inputs, cfg)
    if mcap_path.exists() and not overwrite:
        return _existing(mcap_path, digest)

    progress.update(0, 1, "reading mocap")
    take = read_motive_csv(optitrack)
    board = find_board(take, cfg.board)
    handles, hvalid = handle_poses(take, board, cfg.wrists)
    source = open_rgbd(zed, cfg.rgbd.pair_tolerance_s)
    T_board_camera = _camera_pose(take, board, source, camera_calib, cfg)

    axis = rolling_axis(handles, hvalid)
    proc = FrameProcessor(source.K, source.width, source.height, T_board_camera, axis, cfg)
    frame_t, signal, signal_ok = proc.scan(source, progress)
    if len(frame_t) == 0:
        raise InputError(zed, "frames", "no RGB-D frames")

    mo_t, mo_s = mocap_signal(take.times, handles, hvalid, axis)
    sync = estimate_offset(frame_t, signal, signal_ok, mo_t, mo_s, cfg.sync)
    frame_handles, have = sample_handles(take.times, handles, hvalid, frame_t + sync.offset_s)
    if not have.any():
        raise InputError(zed, "timestamps", f"camera frames span {frame_t[0]:.2f}-{frame_t[-1]:.2f} s "
                         f"and mocap {take.times[0]:.2f}-{take.times[-1]:.2f} s; with offset "
                         f"{sync.offset_s:+.3f} s they do not overlap (expected a common time range)")
    keep = np.flatnonzero(have)
    proc.run(source, progress, {int(k): frame_handles[k, :, :3] for k in keep})
    if len(proc.ok) != len(keep):  # the same frames are read twice: only a file changing in between differs
        raise InputError(zed, "frames", f"{len(keep)} frames with handle poses in the first pass, {len(proc.ok)} "
                         "in the second; the recording changed while it was imported")
    times = frame_t[keep] - frame_t[keep[0]]
    kept_handles = frame_handles[keep]
    rollouts = split_rollouts(times, kept_handles, cfg.rollouts)
    warnings = list(take.warnings)
    if len(rollouts) > cfg.rollouts.max_rollouts:
        warnings.append(f"{len(rollouts)} rollouts found; the protocol allows {cfg.rollouts.max_rollouts}")
    if not sync.automatic and cfg.sync.auto:
        warnings.append(f"pin seen in only {sync.matched_frames} frames; kept the manual offset")
    if (doubt := proc.pose_trusted.count(False)) > 0.1 * len(keep):
        warnings.append(f"in {doubt} of {len(keep)} frames nothing stands high where the synced pin pose puts the "
                        "pin (check the wrist-to-handle offsets and the camera pose); those frames take "
                        "whatever stands high for the pin or hands")
    remap = -np.ones(len(frame_t), int)
    remap[keep] = np.arange(len(keep))
    thumbs = {int(remap[k]): v for k, v in proc.thumbnails.items()}
    camera = Camera(proc.K_full, T_board_camera, source.width, source.height)
    dropped = int(source.unpaired + len(frame_t) - len(keep))
    result = ImportResult(str(mcap_path), len(keep), len(rollouts), float(times[-1]) if len(times) else 0.0,
                          sync.offset_s * 1e3, None if sync.residual_s is None else sync.residual_s * 1e3,
                          dropped, False, warnings)
    info = {"name": mcap_path.stem, "digest": digest, "duration_s": result.duration_s,
            "sources": {"optitrack": str(optitrack), "zed": str(zed), "camera_calib": str(camera_calib or "")},
            "sync": {"offset_ms": result.sync_offset_ms, "residual_ms": result.sync_residual_ms,
                     "automatic": sync.automatic},
            "dropped_frames": dropped, "camera": camera.to_json(), "board_markers": board.markers,
            "board_size_m": list(board.size_m), "mocap_rate_hz": take.rate_hz, "warnings": warnings}
    rec = DemoRecord(times, proc.obj, proc.nodes, proc.ok, proc.reasons, proc.area, kept_handles, rollouts, thumbs,
                     info)
    progress.update(1, 1, "writing dataset")
    write_demo(mcap_path, rec)
    atomic.write_json(cur_path, Curation().to_json())
    return result


def _existing(mcap_path: Path, digest: str) -> ImportResult:
    """The stored result when ``mcap_path`` came from this very capture; else refuse to replace it."""
    try:
        info = read_info(mcap_path)
    except InputError:
        info = {}
    if info.get("digest") != digest:
        state = "curated " if load_curation(mcap_path).curated else ""
        raise InputError(mcap_path, "", f"a {state}dataset from another capture, or from this one imported with "
                         "another configuration or version, exists here; pass --overwrite to replace it "
                         "(its curation is reset)")
    sync = info.get("sync", {})
    return ImportResult(str(mcap_path), int(info["frames"]), len(info.get("rollouts", [])),
                        float(info.get("duration_s", 0.0)), float(sync.get("offset_ms", 0.0)),
                        sync.get("residual_ms"), int(info.get("dropped_frames", 0)), True,
                        list(info.get("warnings", [])))


def calibrated_pose(source: RGBDSource, camera_calib: str | Path | None) -> np.ndarray | None:
    """T_board_camera from a calibration file, else the frame folder's own; None when neither has one."""
    if camera_calib:
        path = Path(camera_calib)
        obj = read_json(path, "a camera calibration JSON (T_board_camera)")
        if isinstance(obj, dict) and "K" not in obj:  # extrinsics-only file: intrinsics come from the recording
            obj = {**obj, "K": np.eye(3).tolist()}
        return Camera.from_json(obj, path, width=source.width, height=source.height).T_board_camera
    return source.T_board_camera


def _camera_pose(take, board, source: RGBDSource, camera_calib, cfg: ImportConfig) -> np.ndarray:
    """T_board_camera: calibration file, else the frame folder's own, else a rigid body on the camera."""
    T = calibrated_pose(source, camera_calib)
    if T is not None:
        return T
    body = cfg.rgbd.camera_body or next(
        (n for n in take.names("Rigid Body") if "zed" in n.lower() or "camera" in n.lower()), "")
    if body:
        return camera_from_body(take, board, body, cfg.rgbd.body_to_optical)
    raise InputError(source.path, "camera pose", "no camera calibration: pass --camera-calib FILE "
                     "(JSON with T_board_camera) or track the camera with a rigid body")

"""One pass over the RGB-D frames: object graph, thumbnail and pin-passage signal per frame.

Frames are downscaled by an integer stride to at most ``RGBDConfig.graph_width`` (the graph needs
only the dough's outline). Pixels well above the dough (the pin, hands) are excluded from the graph,
unless the pin's pose is known (simulated frames: then only its projection is); the highest of them
give the camera side of the sync signal: their centroid along the rolling axis.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from dgform.camera import Camera
from dgform.capture.config import ImportConfig
from dgform.capture.zed import RGBDFrame, RGBDSource
from dgform.progress import Progress

DOUGH_MIN_HEIGHT_M = 0.003
MAX_HEIGHT_M = 1.0
HEIGHT_BIN_M = 0.002
MAX_IN_FLIGHT = 4
"""Frames decoded ahead of the analysis (bounds memory)."""


@dataclass
class FrameResult:
    index: int
    t: float
    signal: float
    signal_ok: bool
    graph: Any  # dgform.graph.abstraction.ObjectGraph
    thumbnail: bytes | None


class FrameProcessor:
    """Per-frame analysis of one camera's frames; ``run`` streams a recording through it, and a live
    source (the simulator's head camera in deployment and teleoperation) calls ``analyse`` and
    ``collect`` frame by frame, at graph resolution (``camera``)."""

    def __init__(self, K: np.ndarray, width: int, height: int, T_board_camera: np.ndarray, axis: np.ndarray,
                 cfg: ImportConfig):
        from dgform.graph.config import GraphConfig

        self.cfg, self.axis = cfg, np.asarray(axis, float)
        self.stride = max(1, math.ceil(width / cfg.rgbd.graph_width))
        s = self.stride
        self.K_full = np.asarray(K, float)
        K = self.K_full.copy()
        K[:2] /= s
        w, h = math.ceil(width / s), math.ceil(height / s)
        self.camera = Camera(K, T_board_camera, w, h)
        # A pin lying across the dough splits its outline in two unless the graph's bridging spans the
        # pin's width in pixels (head-camera views see the pin much thicker than the sim's top view).
        pin_px = 2 * cfg.pin_radius_m * K[0, 0] / max(float(np.linalg.norm(T_board_camera[:3, 3])), 1e-3)
        base = GraphConfig(mode=cfg.rgbd.graph_mode)
        self.graph_cfg = dataclasses.replace(base, bridge_px=max(base.bridge_px, math.ceil(pin_px)))
        v, u = np.mgrid[0:h, 0:w].astype(float)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
        self._A = (rays @ T_board_camera[:3, :3].T).astype(np.float32)  # p_board = A * depth + t
        self._t = T_board_camera[:3, 3].astype(np.float32)
        self.times: list[float] | np.ndarray = []
        self.signal: list[float] | np.ndarray = []
        self.signal_ok: list[bool] | np.ndarray = []
        self.obj, self.nodes, self.ok, self.area, self.reasons = [], [], [], [], []
        self.thumbnails: dict[int, bytes] = {}

    @property
    def count(self) -> int:
        return len(self.times)

    def run(self, source: RGBDSource, progress: Progress) -> None:
        """Decode frames on this thread while a worker analyses the previous ones (2 cores)."""
        total = max(source.expected_frames, 1)
        pending: deque[Future] = deque()
        with ThreadPoolExecutor(max_workers=1) as pool:
            for frame in source.frames(self.stride):
                pending.append(pool.submit(self.analyse, frame))
                while len(pending) > MAX_IN_FLIGHT or (pending and pending[0].done()):
                    self.collect(pending.popleft().result())
                progress.update(frame.index + 1, total, f"frame {frame.index + 1}/{total}")
            while pending:
                self.collect(pending.popleft().result())
        self.finish()

    def finish(self) -> None:
        """Turn the collected per-frame lists into arrays (after the last ``collect``)."""
        self.times = np.asarray(self.times, float)
        self.signal = np.asarray(self.signal, float)
        self.signal_ok = np.asarray(self.signal_ok, bool)
        for name in ("obj", "nodes", "ok", "area"):
            setattr(self, name, np.asarray(getattr(self, name)))

    def pin_signal(self, depth: np.ndarray) -> tuple[np.ndarray, int, float]:
        """Pixels well above the dough's top (the pin, hands) [H,W], how many of them stand over the
        dough region, and where the pin is along the rolling axis (the sync's camera signal; 0 with
        none over the region). The top is the most common height over the region (the dough's upper
        face outnumbers its sides, the pin and the hands). Board x, y are computed only for the pixels
        standing above the board: the rest of the frame (most of it) never needs them."""
        r = self.cfg.rgbd
        with np.errstate(invalid="ignore"):
            z = self._A[..., 2] * depth + self._t[2]
            z = np.where((depth > 0) & (depth < np.inf), z, np.float32(np.nan))  # unknown depth: 0, NaN, inf
            up = np.flatnonzero(z > DOUGH_MIN_HEIGHT_M)  # NaN compares False
        z_up = z.reshape(-1)[up]
        xy = self._A.reshape(-1, 3)[up, :2] * depth.reshape(-1)[up, None] + self._t[:2]
        region = (np.abs(xy[:, 0]) < r.region_half_m) & (np.abs(xy[:, 1]) < r.region_half_m)
        above = z_up[region & (z_up < MAX_HEIGHT_M)]
        top = (np.argmax(np.bincount((above / HEIGHT_BIN_M).astype(np.int64))) + 0.5) * HEIGHT_BIN_M \
            if above.size else 0.0
        with np.errstate(invalid="ignore"):
            raised = z > top + r.pin_margin_m
        over = region & (z_up > top + r.pin_margin_m)
        n = int(np.count_nonzero(over))
        return raised, n, self._passage(z_up[over], xy[over]) if n else 0.0

    def _passage(self, z: np.ndarray, xy: np.ndarray) -> float:
        """Where the pin is along the rolling axis, from the raised pixels over the dough (heights
        [n], board x, y [n,2]): the centroid of the highest of them (the pin's top, or the hands on
        it). Lower raised pixels (dough pushed up, uneven dough) would shift it toward the motion and
        bias the clock offset by a good part of a frame. Every pixel as high as the k-th highest
        counts, so a flat top (many pixels at one height) gives its centroid, not an arbitrary k of them."""
        k = min(len(z), self.cfg.rgbd.pin_top_pixels)
        top = z >= np.partition(z, -k)[-k]
        return float(xy[top].mean(axis=0) @ self.axis)

    def analyse(self, f: RGBDFrame, pin: tuple[np.ndarray, float] | None = None) -> FrameResult:
        """Everything one frame gives; pure, so it can run on a worker thread.

        ``pin``: the pin's ends [2,3] (board frame) and radius where its pose is known and nothing else
        stands in view (the simulator's pin, no hands). Then only what stands high where the pin
        projects is the pin, and a part of the dough the pin has not rolled yet, standing centimetres
        above the rolled part, stays dough. Without it (real captures: the pose is synced only after
        this pass, and the hands are not tracked) whatever stands well above the dough's top is left out."""
        from dgform.camera import capsule_mask
        from dgform.graph.abstraction import extract_object_graph

        raised, n, signal = self.pin_signal(f.depth)
        if pin is None:
            graph = extract_object_graph(f.rgb, f.depth, self.camera, self.graph_cfg, exclude_mask=raised)
        else:
            graph = extract_object_graph(f.rgb, f.depth, self.camera, self.graph_cfg,
                                         occluders=capsule_mask(self.camera, pin[0], pin[1]))
        thumb = self._thumbnail(f.rgb) if f.index % self.cfg.rgbd.thumbnail_every == 0 else None
        return FrameResult(f.index, f.t, signal, n >= self.cfg.rgbd.min_pin_pixels, graph, thumb)

    def collect(self, r: FrameResult) -> None:
        g = r.graph
        self.times.append(r.t)
        self.signal.append(r.signal)
        self.signal_ok.append(r.signal_ok)
        self.obj.append(np.asarray(g.features, float))
        self.nodes.append(np.asarray(g.nodes, float))
        self.ok.append(bool(g.ok))
        self.reasons.append("" if g.ok else str(g.reason))
        self.area.append(float(g.area_m2) if g.ok else 0.0)
        if r.thumbnail is not None:
            self.thumbnails[r.index] = r.thumbnail

    def _thumbnail(self, rgb: np.ndarray) -> bytes:
        import cv2

        r = self.cfg.rgbd
        h, w = rgb.shape[:2]
        tw = min(r.thumbnail_width, w)
        small = cv2.resize(rgb, (tw, max(1, round(h * tw / w))), interpolation=cv2.INTER_AREA)
        _, buf = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, r.thumbnail_quality])
        return buf.tobytes()

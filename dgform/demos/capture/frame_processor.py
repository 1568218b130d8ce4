"""Per-frame analysis of RGB-D frames: object graph, thumbnail and pin-passage signal.

Frames are downscaled by an integer stride to at most ``RGBDConfig.graph_width`` (the graph needs
only the dough's outline). What stands well above the dough's top is the pin or a hand only where
the pin's pose says they can be (``occluders``); without a pose, anywhere. The highest raised pixels
give the camera side of the sync signal: their centroid along the rolling axis.

A recording is read twice (``scan``, then ``run``): the sync needs every frame's signal before the
handle poses are known at the frames' times, and the graphs need those poses. Live sources (the
simulator's head camera) know the pose already and call ``analyse`` and ``collect`` frame by frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from dgform.core.camera import Camera, capsule_mask
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.zed import RGBDFrame, RGBDSource
from dgform.core.progress import Progress

DOUGH_MIN_HEIGHT_M = 0.003
MAX_HEIGHT_M = 1.0
HEIGHT_BIN_M = 0.002
MAX_IN_FLIGHT = 4
"""Frames decoded ahead of the analysis (bounds memory)."""


@dataclass
class FrameResult:
    index: int
    graph: Any  # dgform.graph.abstraction.ObjectGraph
    thumbnail: bytes | None
    pose_trusted: bool | None = None
    """Whether the frame saw its pin where the synced mocap pose put it (None: no pose to check)."""


class RaisedView(NamedTuple):
    """What stands well above the dough's top in a frame (``FrameProcessor.raised``)."""

    mask: np.ndarray
    """bool [H,W]: pixels ``pin_margin_m`` above the dough's top (the pin, hands)."""
    top: float
    """Board height of the dough's top face (0 with no dough)."""
    over_dough: int
    """How many of those pixels lie over the dough's region of the board."""
    signal: float
    """Where the pin is along the rolling axis (the sync's camera signal; 0 when ``over_dough`` is 0)."""


class FrameProcessor:
    """Per-frame analysis of one camera's frames at graph resolution (``camera``)."""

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
        self.obj, self.nodes, self.ok, self.area, self.reasons = [], [], [], [], []
        self.thumbnails: dict[int, bytes] = {}
        self.pose_trusted: list[bool | None] = []

    def scan(self, source: RGBDSource, progress: Progress) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A recording's first pass: every frame's time, its sync signal and whether it saw the pin."""
        total = max(source.expected_frames, 1)
        times, signal, seen = [], [], []
        for frame in source.frames(self.stride, colour=False):
            view = self.raised(frame.depth)
            times.append(frame.t)
            signal.append(view.signal)
            seen.append(view.over_dough >= self.cfg.rgbd.min_pin_pixels)
            progress.update(frame.index + 1, 2 * total, f"scanning frame {frame.index + 1}/{total}")
        return np.asarray(times, float), np.asarray(signal, float), np.asarray(seen, bool)

    def run(self, source: RGBDSource, progress: Progress, handles: dict[int, np.ndarray]) -> None:
        """A recording's second pass: the frames in ``handles`` (frame index -> the synced handle
        positions [2,3]), each seeing its pin there and the hands holding it. Frames are decoded on
        this thread while a worker analyses the previous ones (2 cores)."""
        total = max(source.expected_frames, 1)
        pending: deque[Future] = deque()
        with ThreadPoolExecutor(max_workers=1) as pool:
            for frame in source.frames(self.stride):
                if frame.index in handles:
                    pin = (handles[frame.index], self.cfg.pin_radius_m)
                    pending.append(pool.submit(self.analyse, frame, pin, True))
                while len(pending) > MAX_IN_FLIGHT or (pending and pending[0].done()):
                    self.collect(pending.popleft().result())
                progress.update(total + frame.index + 1, 2 * total, f"frame {frame.index + 1}/{total}")
            while pending:
                self.collect(pending.popleft().result())
        self.finish()

    def finish(self) -> None:
        """Turn the collected per-frame lists into arrays (after the last ``collect``)."""
        for name in ("obj", "nodes", "ok", "area"):
            setattr(self, name, np.asarray(getattr(self, name)))

    def raised(self, depth: np.ndarray) -> RaisedView:
        """What stands well above the dough's top, and the sync signal it gives. The top is the most
        common height over the region (the dough's upper face outnumbers its sides, the pin and the
        hands). Board x, y are computed only for the pixels standing above the board: the rest of the
        frame (most of it) never needs them."""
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
        return RaisedView(raised, float(top), n, self._passage(z_up[over], xy[over]) if n else 0.0)

    def _passage(self, z: np.ndarray, xy: np.ndarray) -> float:
        """Where the pin is along the rolling axis, from the raised pixels over the dough (heights
        [n], board x, y [n,2]): the centroid of the highest of them (the pin's top, or the hands on
        it). Lower raised pixels (dough pushed up, uneven dough) would shift it toward the motion and
        bias the clock offset by a good part of a frame. Every pixel as high as the k-th highest
        counts, so a flat top (many pixels at one height) gives its centroid, not an arbitrary k of them."""
        k = min(len(z), self.cfg.rgbd.pin_top_pixels)
        top = z >= np.partition(z, -k)[-k]
        return float(xy[top].mean(axis=0) @ self.axis)

    def occluders(self, ends: np.ndarray, radius: float, hands: bool) -> np.ndarray:
        """bool [H,W]: where the pin (``ends`` [2,3], board frame) can be in a frame, and with ``hands``
        the hands holding its handles and their forearms (``RGBDConfig.hand_radius_m``)."""
        mask = capsule_mask(self.camera, ends, radius)
        if hands:
            r = self.cfg.rgbd
            for end in np.asarray(ends, float):
                arm = np.stack([end, end + (0.0, 0.0, r.hand_reach_m)])
                mask |= capsule_mask(self.camera, arm, r.hand_radius_m)
        return mask

    def _pin_seen(self, view: RaisedView, ends: np.ndarray, radius: float) -> bool | None:
        """Whether the frame shows something standing high where the pin projects; None where it
        need not: the pin's axis is not ``pin_margin_m`` above the dough's top (pressed into a thick
        dough, its top stands lower than that), or it projects nowhere in the frame."""
        if float(np.min(np.asarray(ends)[:, 2])) <= view.top + self.cfg.rgbd.pin_margin_m:
            return None
        pin = capsule_mask(self.camera, ends, radius, margin_px=0)
        n = np.count_nonzero(pin)
        if n == 0:
            return None
        return bool(np.count_nonzero(view.mask & pin) >= self.cfg.rgbd.min_pin_seen * n)

    def analyse(self, f: RGBDFrame, pin: tuple[np.ndarray, float] | None = None, mocap: bool = False) -> FrameResult:
        """Everything one frame gives; pure, so it can run on a worker thread.

        ``pin``: the pin's ends [2,3] (board frame) and radius where its pose is known. Then only what
        stands high where the pin projects is the pin, and a part of the dough the pin has not rolled
        yet, standing centimetres above the rolled part, stays dough. ``mocap``: the pose is a synced
        mocap one (an imported capture): hands hold the pin (``occluders``), what stands
        ``pin_margin_m`` high there is excluded as without a pose, and a frame that does not show the
        pin where the pose puts it is read as without one (``FrameResult.pose_trusted``). Without a
        pin pose, whatever stands well above the dough's top is left out."""
        from dgform.graph.abstraction import extract_object_graph

        view = self.raised(f.depth) if pin is None or mocap else None
        trusted = self._pin_seen(view, *pin) if pin is not None and mocap else None
        if pin is None or trusted is False:
            graph = extract_object_graph(f.rgb, f.depth, self.camera, self.graph_cfg, exclude_mask=view.mask)
        else:
            occluders = self.occluders(pin[0], pin[1], hands=mocap)
            graph = extract_object_graph(f.rgb, f.depth, self.camera, self.graph_cfg, occluders=occluders,
                                         exclude_mask=view.mask & occluders if mocap else None)
        thumb = self._thumbnail(f.rgb) if f.index % self.cfg.rgbd.thumbnail_every == 0 else None
        return FrameResult(f.index, graph, thumb, trusted)

    def collect(self, r: FrameResult) -> None:
        g = r.graph
        self.obj.append(np.asarray(g.features, float))
        self.nodes.append(np.asarray(g.nodes, float))
        self.ok.append(bool(g.ok))
        self.reasons.append("" if g.ok else str(g.reason))
        self.area.append(float(g.area_m2) if g.ok else 0.0)
        if r.thumbnail is not None:
            self.thumbnails[r.index] = r.thumbnail
        self.pose_trusted.append(r.pose_trusted)

    def _thumbnail(self, rgb: np.ndarray) -> bytes:
        import cv2

        r = self.cfg.rgbd
        h, w = rgb.shape[:2]
        tw = min(r.thumbnail_width, w)
        small = cv2.resize(rgb, (tw, max(1, round(h * tw / w))), interpolation=cv2.INTER_AREA)
        _, buf = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, r.thumbnail_quality])
        return buf.tobytes()

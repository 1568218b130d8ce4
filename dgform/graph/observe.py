"""Simulator state -> graph observation, the way the paper observes it: render the top-down RGB-D
frame, then run the same graph abstraction as on real frames (never read the particles directly),
so sim and real observations go through one code path."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dgform.camera import Camera
from dgform.graph.abstraction import GraphConfig, ObjectGraph, extract_object_graph, extract_object_graphs
from dgform.graph.hetero import HeteroGraph
from dgform.sim.render import RenderConfig, render_rgbd, topdown_camera


def goal_graph(goal_particles: np.ndarray, camera: Camera | None = None, cfg: GraphConfig = GraphConfig(),
               render_cfg: RenderConfig = RenderConfig()) -> ObjectGraph:
    """The 9-node graph of a goal shape's target particles [N,3], seen by the top-down camera."""
    cam = camera or topdown_camera()
    frame = render_rgbd(goal_particles, cam, cfg=render_cfg)
    return extract_object_graph(frame.rgb, frame.depth, cam, cfg)


def observe(particles: np.ndarray, handle_poses: np.ndarray, cameras: Camera | Sequence[Camera] | None = None,
            goal: np.ndarray | None = None, cfg: GraphConfig = GraphConfig(),
            render_cfg: RenderConfig = RenderConfig()) -> tuple[HeteroGraph, np.ndarray]:
    """Batched observation: particles [B,N,3], handle poses [B,2,7], goal features [9,4] or [B,9,4].

    The pin is hidden in the render (as in the paper's rollouts, where the pin is reset away from
    the dough before each observation); its poses are the manipulator nodes. Returns the graph
    batch and ok [B] (frames whose abstraction failed hold zero object features).
    """
    cams = cameras if cameras is not None else topdown_camera()
    frames = render_rgbd(particles, cams, cfg=render_cfg)
    feats, ok, _ = extract_object_graphs(frames.rgb, frames.depth, frames.camera, cfg)
    return HeteroGraph.build(feats, handle_poses, None if goal is None else np.asarray(goal, np.float32)), ok

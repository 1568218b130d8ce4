"""Scene layers drawn in the board frame: board, dough, pin, goal outline and graph overlays.

Each layer owns its viser nodes and exposes one ``update`` taking plain numpy arrays, so the panels
never touch viser node names directly.
"""

from __future__ import annotations

import numpy as np
import viser

from dgform.core.geometry import quat_from_yaw
from dgform.core.rig import RIG

HEIGHT_COLOURS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)


def height_colours(z: np.ndarray, z_max: float = 0.12) -> np.ndarray:
    """Viridis-like colour per point by height above the board (uint8 [N, 3])."""
    t = np.clip(np.asarray(z) / z_max, 0.0, 1.0) * (len(HEIGHT_COLOURS) - 1)
    stops = np.arange(len(HEIGHT_COLOURS))
    rgb = np.stack([np.interp(t, stops, HEIGHT_COLOURS[:, c]) for c in range(3)], axis=-1)
    return rgb.astype(np.uint8)


def segment_pose(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, wxyz and length of a z-axis primitive spanning the segment a -> b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    z = d / max(length, 1e-9)
    axis = np.cross([0.0, 0.0, 1.0], z)
    s, c = np.linalg.norm(axis), z[2]
    if s < 1e-9:
        wxyz = np.array([1.0, 0, 0, 0]) if c > 0 else np.array([0.0, 1.0, 0, 0])
    else:
        angle = np.arctan2(s, c)
        wxyz = np.concatenate([[np.cos(angle / 2)], axis / s * np.sin(angle / 2)])
    return (a + b) / 2, wxyz, length


class BoardLayer:
    def __init__(self, scene: viser.SceneApi):
        w, h = RIG.board_size_m
        scene.add_box("/world/table", dimensions=(1.6, 1.2, 0.04), color=(120, 96, 72), position=(0, 0, -0.032))
        scene.add_box("/world/board", dimensions=(w, h, 0.012), color=(196, 206, 220), position=(0, 0, -0.006))
        scene.add_frame("/world/board_frame", axes_length=0.08, axes_radius=0.003, position=(-w / 2 + 0.02, -h / 2 + 0.02, 0.001))


class DoughLayer:
    def __init__(self, scene: viser.SceneApi, name: str = "/world/dough", point_size: float = 0.006):
        self._scene = scene
        self._name = name
        self._point_size = point_size
        self._handle: viser.PointCloudHandle | None = None

    def update(self, particles: np.ndarray) -> None:
        points = np.asarray(particles, np.float32)
        colours = height_colours(points[:, 2])
        if self._handle is None or len(self._handle.points) != len(points):
            self._handle = self._scene.add_point_cloud(self._name, points, colours, point_size=self._point_size,
                                                       point_shape="circle", precision="float16")
        else:
            self._handle.points = points
            self._handle.colors = colours


class PinLayer:
    """The rolling pin as a cylinder between its two handles, with a handle sphere at each end."""

    def __init__(self, scene: viser.SceneApi, radius: float, name: str = "/world/pin"):
        self._cyl = scene.add_cylinder(f"{name}/roller", radius=radius, height=1.0, color=(150, 70, 40))
        self._ends = [scene.add_icosphere(f"{name}/{side}", radius=radius * 0.6, color=c)
                      for side, c in (("left", (220, 60, 60)), ("right", (60, 90, 220)))]

    def update(self, handles: np.ndarray) -> None:
        """handles: [2, 7] or [2, 3] left/right handle positions (first three columns used)."""
        left, right = np.asarray(handles)[0, :3], np.asarray(handles)[1, :3]
        centre, wxyz, length = segment_pose(left, right)
        self._cyl.position, self._cyl.wxyz = centre, wxyz
        self._cyl.scale = (1.0, 1.0, length)
        for end, p in zip(self._ends, (left, right)):
            end.position = p

    @property
    def visible(self) -> bool:
        return self._cyl.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._cyl.visible = value
        for end in self._ends:
            end.visible = value


def ellipse_outline(centre, radii, yaw, n: int = 96, z: float = 0.002) -> np.ndarray:
    """Closed outline of an ellipse on the board as line segments [n, 2, 3]."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    local = np.stack([radii[0] * np.cos(t), radii[1] * np.sin(t)], axis=-1)
    c, s = np.cos(yaw), np.sin(yaw)
    pts = local @ np.array([[c, s], [-s, c]]) + np.asarray(centre)
    pts3 = np.concatenate([pts, np.full((len(pts), 1), z)], axis=-1)
    return np.stack([pts3[:-1], pts3[1:]], axis=1)


class GoalLayer:
    def __init__(self, scene: viser.SceneApi, name: str = "/world/goal"):
        self._scene = scene
        self._name = name

    def update(self, centre, radii, yaw) -> None:
        self._scene.add_line_segments(self._name, ellipse_outline(centre, radii, yaw), colors=(30, 200, 90),
                                      thickness=3.0, thickness_units="screen")
        self._scene.add_frame(f"{self._name}_centre", axes_length=0.03, axes_radius=0.002, show_axes=True,
                              position=(*centre, 0.002), wxyz=quat_from_yaw(yaw))


class GraphLayer:
    """The 9-node object graph (centre black, boundary red, as in the paper's figures) and its edges."""

    def __init__(self, scene: viser.SceneApi, edges: np.ndarray, name: str = "/world/graph",
                 colour=(220, 40, 40), lift: float = 0.004):
        self._scene = scene
        self._name = name
        self._edges = np.asarray(edges)
        self._colour = colour
        self._lift = lift
        self._handles: list = []

    def update(self, nodes: np.ndarray | None) -> None:
        """Draw the graph; ``None`` (no valid graph this frame) hides it."""
        if nodes is None:
            for h in self._handles:
                h.visible = False
            return
        p = np.asarray(nodes, np.float32)[:, :3].copy()
        p[:, 2] += self._lift
        if self._handles and len(self._handles[0].points) == len(p):  # moved in place, not re-created
            nodes_h, edges_h = self._handles
            nodes_h.points, edges_h.points = p, p[self._edges]
            if not nodes_h.visible:
                nodes_h.visible = edges_h.visible = True
            return
        colours = np.tile(np.array(self._colour, np.uint8), (len(p), 1))
        colours[0] = (20, 20, 20)
        self._handles = [
            self._scene.add_point_cloud(f"{self._name}/nodes", p, colours, point_size=0.014, point_shape="circle"),
            self._scene.add_line_segments(f"{self._name}/edges", p[self._edges], colors=self._colour, thickness=2.0, thickness_units="screen"),
        ]


def ray_hits_board(origin, direction, board=RIG.board_size_m) -> np.ndarray | None:
    """Where a click ray meets the board plane z = 0, or None if it misses the board."""
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    if o.shape != (3,) or d.shape != (3,) or not (np.isfinite(o).all() and np.isfinite(d).all()):
        return None  # a crafted click: no ray
    if abs(d[2]) < 1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    p = o + t * d
    if abs(p[0]) > board[0] / 2 or abs(p[1]) > board[1] / 2:
        return None
    return p[:2]

"""CURI drawn from its MuJoCo geoms (boxes, capsules, cylinders), posed from a joint state."""

from __future__ import annotations

import numpy as np
import viser

SKIPPED = ("floor", "table", "board")  # the board layer draws these in the board frame already


class RobotLayer:
    def __init__(self, scene: viser.SceneApi, curi, name: str = "/robot"):
        self._curi = curi
        poses = curi.geom_poses()
        self._keep = [i for i, n in enumerate(poses.names) if n not in SKIPPED and poses.types[i] != "plane"]
        self._handles = []
        for i in self._keep:
            kind, size = poses.types[i], poses.sizes[i]
            colour = tuple(int(c) for c in np.clip(poses.rgba[i, :3] * 255, 0, 255))
            path = f"{name}/{poses.names[i]}"
            if kind == "box":
                h = scene.add_box(path, dimensions=tuple(2 * size), color=colour)
            elif kind == "sphere":
                h = scene.add_icosphere(path, radius=float(size[0]), color=colour)
            else:  # cylinder or capsule (a capsule's caps add its radius at each end)
                extra = size[0] if kind == "capsule" else 0.0
                h = scene.add_cylinder(path, radius=float(size[0]), height=float(2 * (size[1] + extra)), color=colour)
            self._handles.append(h)
        self.update()

    def update(self, qpos: np.ndarray | None = None) -> None:
        """Pose every geom for the MuJoCo state ``qpos`` (None: the scene's current state)."""
        curi = self._curi
        if qpos is not None:
            curi.set_qpos(qpos)
        poses = curi.geom_poses()
        for h, i in zip(self._handles, self._keep):
            h.position = poses.positions[i]
            h.wxyz = poses.quats[i]

    @property
    def visible(self) -> bool:
        return bool(self._handles) and self._handles[0].visible

    @visible.setter
    def visible(self, value: bool) -> None:
        for h in self._handles:
            h.visible = value

"""The studio: one viser server, the shared state, the scene layers and the panels."""

from __future__ import annotations

import viser

from app.jobs import JobRunner
from app.scene import BoardLayer
from app.state import StudioState


class Studio:
    def __init__(self, server: viser.ViserServer, arch: str = "cpu"):
        self.server = server
        self.state = StudioState(arch=arch)
        server.gui.configure_theme(control_width="large", dark_mode=False)
        server.scene.set_up_direction("+z")
        server.initial_camera.position = (0.0, -0.95, 0.75)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        BoardLayer(server.scene)
        self.jobs = JobRunner(server)

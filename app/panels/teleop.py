"""Teleoperation: drag a gizmo and the simulated pin rolls after it, step by step.

The gizmo gives a desired pin centre and yaw; they become left/right handle targets (the same action
the policy emits), and a teleoperation job steps the simulator toward them until they are reached.
With Record on, the steps go through a ``dgform.demos.teleop.TeleopRecorder`` and the session becomes a
demonstration (``source: teleop``) in the demonstrations folder when Record is turned off.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from app.context import StudioContext
from dgform.core.geometry import quat_from_yaw, quat_to_matrix

REACHED_M = 0.002
STUCK_M = 1e-4


def handle_targets(centre: np.ndarray, wxyz: np.ndarray, half_length: float) -> np.ndarray:
    """Left/right handle positions [2, 3] of a pin centred at ``centre`` with the gizmo's yaw."""
    x_axis = quat_to_matrix(np.asarray(wxyz))[:, 0]
    yaw = np.arctan2(x_axis[1], x_axis[0])
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return np.stack([centre - half_length * axis, centre + half_length * axis])


class TeleopPanel:
    def __init__(self, ctx: StudioContext):
        self.ctx = ctx
        gui = ctx.server.gui
        self._target: np.ndarray | None = None
        self._target_lock = threading.Lock()
        self._gizmo = None
        with gui.add_folder("Teleoperation", order=30, expand_by_default=False):
            self.enabled = gui.add_checkbox("Drag the pin", initial_value=False)
            self.record = gui.add_checkbox("Record a demonstration", initial_value=False,
                                           hint="off again: saved under the demonstrations folder as teleop_<time>")
            gui.add_markdown("Drag the gizmo: the pin rolls toward it within the per-step limits.")
        self.enabled.on_update(lambda _: self._toggle())
        self.record.on_update(lambda _: self.set_recording(self.record.value))
        self.recorder = None
        self._t0 = 0.0

    def _toggle(self) -> None:
        if self.enabled.value:
            if self.ctx.jobs.start("Teleoperation", self._teleop_job):
                self._show_gizmo()
            else:
                self.enabled.value = False
        elif self._gizmo is not None:
            self._gizmo.remove()
            self._gizmo = None

    def _show_gizmo(self) -> None:
        with self.ctx.state.lock:
            handles = self.ctx.state.env.handle_poses()[0]
        centre = handles[:, :3].mean(axis=0)
        d = handles[1, :3] - handles[0, :3]
        yaw = float(np.arctan2(d[1], d[0]))
        self._gizmo = self.ctx.server.scene.add_transform_controls(
            "/world/teleop", scale=0.15, position=centre, wxyz=quat_from_yaw(yaw), active_axes=(True, True, True))

        @self._gizmo.on_update
        def _(event) -> None:
            target = handle_targets(np.asarray(event.target.position), np.asarray(event.target.wxyz),
                                    self.ctx.state.env.pin_half_length)
            if not np.isfinite(target).all():
                return  # a crafted gizmo pose: keep the last target
            with self._target_lock:
                self._target = target

    def set_recording(self, on: bool) -> str | None:
        """Start recording the session, or stop and save it; returns the saved dataset's path."""
        from dgform.demos.teleop import TeleopConfig, TeleopRecorder

        with self.ctx.state.lock:
            if on and self.recorder is None:
                cfg = TeleopConfig()
                camera = self.ctx.curi.head_camera(cfg.camera_width, cfg.camera_height)
                self.recorder, self._t0 = TeleopRecorder(self.ctx.state.env, camera, cfg), time.monotonic()
                return None
            recorder, self.recorder = self.recorder, None
        if on or recorder is None:
            return None
        name = time.strftime("teleop_%Y%m%d_%H%M%S")
        path = recorder.save(self.ctx.paths.demos / name)
        self.ctx.demos_changed.emit()
        return str(path)

    def step_to(self, target: np.ndarray) -> None:
        """One action step toward handle targets [2, 3], recorded when Record is on (caller holds the lock)."""
        if self.recorder is not None:
            self.recorder.step(target, time.monotonic() - self._t0)
        else:
            self.ctx.state.env.step(target[None])

    def _teleop_job(self, progress) -> str:
        state = self.ctx.state
        steps = 0
        while self.enabled.value:
            progress.update(0, 1, f"teleoperating: {steps} steps")
            with self._target_lock:
                target = self._target
            if target is None:
                time.sleep(0.05)
                continue
            with state.lock:
                env = state.env
                before = env.handle_poses()[0, :, :3]
                if np.abs(before - target).max() > REACHED_M:
                    self.step_to(target)
                particles, handles = env.particles()[0], env.handle_poses()[0]
            moved = np.abs(handles[:, :3] - before).max()
            if moved < STUCK_M:  # reached, or as close as the pin's limits allow
                with self._target_lock:
                    if self._target is target:
                        self._target = None
                continue
            steps += 1
            self.ctx.sim.show_frame(particles, handles)
        return f"teleoperation ended after {steps} steps"

"""Goal panel: a disc or ellipse of the dough's volume, placed by clicking on the board."""

from __future__ import annotations

import numpy as np

from app.context import StudioContext
from app.jobs import notify_all
from app.scene_layers import ray_hits_board
from app.state import GOALS
from dgform.core.errors import InputError


def _radius_range() -> tuple[float, float]:
    """Slider range: every radius the training goal distribution can produce."""
    radii = GOALS.disc_radius_m + GOALS.ellipse_major_m + GOALS.ellipse_minor_m
    return float(min(radii)), float(max(radii))


class GoalPanel:
    def __init__(self, ctx: StudioContext):
        self.ctx = ctx
        gui = ctx.server.gui
        shape = ctx.state.goal_shape
        with gui.add_folder("Goal shape", order=20):
            self.kind = gui.add_dropdown("Kind", ("disc", "ellipse"), initial_value=shape.kind)
            lo, hi = _radius_range()
            self.radius_x = gui.add_slider("Radius x (m)", min=lo, max=hi, step=0.005, initial_value=shape.radii[0])
            self.radius_y = gui.add_slider("Radius y (m)", min=lo, max=hi, step=0.005, initial_value=shape.radii[1],
                                           disabled=shape.kind == "disc")
            self.yaw = gui.add_slider("Yaw (deg)", min=-90, max=90, step=1, initial_value=np.degrees(shape.yaw))
            self.click_to_place = gui.add_checkbox("Click on the board places the goal", initial_value=True)
            self.info = gui.add_markdown(self._describe(shape))
        for handle in (self.kind, self.radius_x, self.radius_y, self.yaw):
            handle.on_update(lambda _: self.apply(None))

        @ctx.server.scene.on_click()
        def _(event) -> None:
            if not self.click_to_place.value:
                return
            hit = ray_hits_board(event.ray_origin, event.ray_direction)
            if hit is not None:
                self.apply(tuple(float(v) for v in hit))

    def apply(self, centre: tuple[float, float] | None) -> bool:
        """Rebuild the goal from the widgets (and a new centre when the board was clicked).

        A goal that does not fit the simulator's domain is refused with a notification; the old goal
        stays."""
        from dgform.sim.goals import GoalShape

        state = self.ctx.state
        disc = self.kind.value == "disc"
        self.radius_y.disabled = disc
        rx = float(self.radius_x.value)
        ry = rx if disc else float(self.radius_y.value)
        try:
            shape = GoalShape(kind=self.kind.value, centre=centre or tuple(state.goal_shape.centre),
                              radii=(rx, ry), yaw=float(np.radians(self.yaw.value)))
            self.ctx.sim.set_goal(shape)
        except InputError as e:
            notify_all(self.ctx.server, "Goal not changed", str(e), "yellow")
            return False
        self.info.content = self._describe(shape)
        return True

    @staticmethod
    def _describe(shape) -> str:
        cx, cy = shape.centre
        return f"{shape.kind} at ({cx:+.3f}, {cy:+.3f}) m, radii {shape.radii[0]:.3f} x {shape.radii[1]:.3f} m"

"""The studio: one viser server, its context (``app.context``) and the panels built on it."""

from __future__ import annotations

from pathlib import Path

import viser

from app.context import Paths, StudioContext
from app.handshake import Access
from app.jobs import JobRunner
from app.live import LiveView
from app.panels.demos import DemosPanel
from app.panels.goal import GoalPanel
from app.panels.learn import LearnPanel
from app.panels.robot import RobotPanel
from app.panels.sim import SimPanel
from app.panels.teleop import TeleopPanel
from app.sim_view import SimView
from app.state import StudioState
from dgform.sim.goals import GoalShape
from dgform.task.planners.sampling import SamplingPlanner

START_GOAL = GoalShape(kind="disc", centre=(0.0, 0.0), radii=(0.23, 0.23), yaw=0.0)


class Studio:
    """All connected browsers share this one studio (a lab tool): one state, one job at a time.

    ``server``, ``state`` and ``jobs`` are the context's, for whoever holds the studio."""

    def __init__(self, server: viser.ViserServer, arch: str = "cpu", preset: str = "quick",
                 demos_root: Path = Path("demos"), runs_root: Path = Path("runs"),
                 import_roots: tuple[Path, ...] = (), access: Access | None = None):
        from dgform.robot.curi import CuriScene

        self.server = server
        self.access = access
        """How clients are admitted (``app.handshake``); its token, if any, is in the printed URL."""
        self.state = StudioState(preset=preset, arch=arch)
        server.gui.configure_theme(control_width="large", dark_mode=False)
        self.clients = server.gui.add_markdown("", order=-1)
        server.on_client_connect(lambda _: self._show_clients())
        server.on_client_disconnect(lambda _: self._show_clients())
        self._show_clients()
        server.scene.set_up_direction("+z")
        # from the far side of the board, over the dough and the pin: CURI stands at -y, behind them
        server.initial_camera.position = (0.55, 0.75, 0.75)
        server.initial_camera.look_at = (0.0, 0.0, 0.05)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        sim = SimView(server.scene, self.state)
        planners = {name: SamplingPlanner() for name in sim.envs}
        for name, planner in planners.items():
            planner.prepare(sim.envs[name])  # its candidates' envs, allocated on the main thread too
        self.jobs = JobRunner(server)
        self.context = ctx = StudioContext(
            server, self.state, self.jobs, Paths(demos_root, runs_root, import_roots), sim,
            LiveView(server, sim.show_frame), CuriScene(), planners)
        sim.make_env()
        sim.set_goal(START_GOAL)
        self.sim_panel = SimPanel(ctx)
        self.goal_panel = GoalPanel(ctx)
        self.teleop_panel = TeleopPanel(ctx)
        self.demos_panel = DemosPanel(ctx)
        self.robot_panel = RobotPanel(ctx)
        self.learn_panel = LearnPanel(ctx)
        sim.refresh()

    def _show_clients(self) -> None:
        n = len(self.server.get_clients())
        self.clients.content = (f"**{n} client{'s' if n != 1 else ''} connected**: all share this studio "
                                "(goal, simulator, jobs).")

    def shutdown(self, timeout_s: float = 60.0) -> None:
        """Cancel the running job (a training child is stopped, its run folder resumable), then stop."""
        self.jobs.cancel()
        self.jobs.wait(timeout_s)
        self.server.stop()

"""The studio: one viser server, the shared state, the scene layers and the panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import viser

from app.handshake import Access
from app.jobs import JobRunner
from app.live import LiveView
from app.panels.demos import DemosPanel
from app.panels.goal import GoalPanel
from app.panels.learn import LearnPanel
from app.panels.robot import RobotPanel
from app.panels.sim import SimPanel
from app.panels.teleop import TeleopPanel
from app.scene_layers import BoardLayer, DoughLayer, GoalLayer, GraphLayer, PinLayer
from app.state import GOALS, PRESETS, StudioState
from dgform.graph.abstraction import EDGES_OO
from dgform.sim.config import SimConfig
from dgform.sim.goals import Goal, GoalShape
from dgform.task.planners.sampling import SamplingPlanner


def checkpoints(demos_root: Path, runs_root: Path) -> list[Path]:
    """Shipped checkpoints first (demos/checkpoints), then the user's training runs, newest first."""
    shipped = sorted((demos_root / "checkpoints").glob("*.pt"))
    runs = sorted(runs_root.glob("*/checkpoint.pt"), key=lambda p: p.stat().st_mtime, reverse=True)
    return shipped + runs


class Studio:
    """All connected browsers share this one studio (a lab tool): one state, one job at a time."""

    def __init__(self, server: viser.ViserServer, arch: str = "cpu", preset: str = "quick",
                 demos_root: Path = Path("demos"), runs_root: Path = Path("runs"),
                 import_roots: tuple[Path, ...] = (), access: Access | None = None):
        self.server = server
        self.access = access
        """How clients are admitted (``app.handshake``); its token, if any, is in the printed URL."""
        self.import_roots = import_roots
        self.state = StudioState(preset=preset, arch=arch)
        self.envs: dict[str, object] = {}
        self.planners: dict[str, object] = {}
        """Per preset, the sampling planner of the Inference panel (privileged: the true state)."""
        self._compiled: set[str] = set()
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
        BoardLayer(server.scene)
        self.dough = DoughLayer(server.scene)
        self.goal_layer = GoalLayer(server.scene)
        self.graph_layer = GraphLayer(server.scene, np.asarray(EDGES_OO))
        self.pin = PinLayer(server.scene, SimConfig.preset(preset).pin.radius_m)
        self.jobs = JobRunner(server)
        self.live = LiveView(self)
        self.make_env()
        self.set_goal(GoalShape(kind="disc", centre=(0.0, 0.0), radii=(0.23, 0.23), yaw=0.0))
        self.sim_panel = SimPanel(self)
        self.goal_panel = GoalPanel(self)
        self.teleop_panel = TeleopPanel(self)
        self.demos_panel = DemosPanel(self, demos_root)
        self.robot_panel = RobotPanel(self)
        self.learn_panel = LearnPanel(self, checkpoints(demos_root, runs_root), runs_root)
        self.refresh()

    def _show_clients(self) -> None:
        n = len(self.server.get_clients())
        self.clients.content = (f"**{n} client{'s' if n != 1 else ''} connected**: all share this studio "
                                "(goal, simulator, jobs).")

    def shutdown(self, timeout_s: float = 60.0) -> None:
        """Cancel the running job (a training child is stopped, its run folder resumable), then stop."""
        self.jobs.cancel()
        self.jobs.wait(timeout_s)
        self.server.stop()

    # -- state changes shared by panels -------------------------------------------------------
    def make_env(self, preset: str | None = None, seed: int | None = None) -> None:
        """Switch to a preset's one-env simulator (default: the current one) and reset it to a seed.

        Taichi allocates fields only on the main thread, so both presets' envs are built at start-up
        (on the main thread) and jobs only reset and step them.
        """
        from dgform.sim.env import DoughEnv

        state = self.state
        with state.lock:
            if not self.envs:
                for name in PRESETS:
                    self.envs[name] = DoughEnv(SimConfig.preset(name).replace(arch=state.arch), n_envs=1,
                                               seed=state.seed)
                    self.planners[name] = SamplingPlanner()  # its candidates' envs, allocated here too
                    self.planners[name].prepare(self.envs[name])
            preset = state.preset if preset is None else preset
            seed = state.seed if seed is None else int(seed)
            env = self.envs[preset]
            # The goal's grids depend on the preset: build it first, so a goal that does not fit the
            # new preset's board leaves everything as it was.
            goal = None if state.goal_shape is None else Goal.from_shape(state.goal_shape, env.cfg)
            env.reset(seeds=[seed])
            if preset not in self._compiled:  # the step kernel compiles now, not in the first episode's view
                env.solver.advance(0)
                self._compiled.add(preset)
            state.env, state.goal, state.episode = env, goal, None
            state.preset, state.seed = preset, seed
        self.refresh()

    def set_goal(self, shape) -> None:
        """Make ``shape`` the goal; raises InputError (and keeps the old goal) if it does not fit the
        board or lies outside the goals the policies were trained for."""
        GOALS.check(shape)
        with self.state.lock:
            goal = Goal.from_shape(shape, self.state.env.cfg)
            self.state.goal_shape, self.state.goal = shape, goal
        self.goal_layer.update(shape.centre, shape.radii, shape.yaw)

    def refresh(self) -> None:
        with self.state.lock:
            particles = self.state.env.particles()[0]
            handles = self.state.env.handle_poses()[0]
        self.show_frame(particles, handles)

    def show_frame(self, particles: np.ndarray, handles: np.ndarray) -> None:
        """Draw one simulator frame: dough coloured by height, the pin, and the graph seen by the camera."""
        self.dough.update(particles)
        self.pin.update(handles)
        self.graph_layer.update(self.observe_graph(particles) if self.state.show_graph else None)

    def observe_graph(self, particles: np.ndarray) -> np.ndarray | None:
        """The object graph the policy would see: top-down RGB-D render (pin hidden, so nothing in it
        is taken for the pin) -> 9 nodes."""
        from dgform.graph.abstraction import extract_object_graph
        from dgform.sim.render.rgbd import render_rgbd, topdown_camera
        from dgform.task.world import UNOCCLUDED_GRAPH

        frame = render_rgbd(particles, topdown_camera())
        graph = extract_object_graph(frame.rgb, frame.depth, frame.camera, UNOCCLUDED_GRAPH)
        return graph.nodes if graph.ok else None

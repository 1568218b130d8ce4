"""The studio's simulator and what the scene shows of it: one env per preset, the goal, and the layers
that draw the dough, the pin, the goal outline and the graph the camera sees."""

from __future__ import annotations

import numpy as np
import viser

from app.scene_layers import BoardLayer, DoughLayer, GoalLayer, GraphLayer, PinLayer
from app.state import GOALS, PRESETS, StudioState
from dgform.graph.abstraction import EDGES_OO
from dgform.sim.config import SimConfig
from dgform.sim.goals import Goal, GoalShape


class SimView:
    def __init__(self, scene: viser.SceneApi, state: StudioState):
        """Build every preset's one-env simulator now: Taichi allocates fields only on the main thread,
        so they are built at start-up and jobs only reset and step them."""
        from dgform.sim.env import DoughEnv

        self.state = state
        self.envs = {name: DoughEnv(SimConfig.preset(name).replace(arch=state.arch), n_envs=1, seed=state.seed)
                     for name in PRESETS}
        self._compiled: set[str] = set()
        BoardLayer(scene)
        self.dough = DoughLayer(scene)
        self.goal_layer = GoalLayer(scene)
        self.graph_layer = GraphLayer(scene, np.asarray(EDGES_OO))
        self.pin = PinLayer(scene, SimConfig.preset(state.preset).pin.radius_m)

    def make_env(self, preset: str | None = None, seed: int | None = None) -> None:
        """Switch to a preset's simulator (default: the current one) and reset it to a seed."""
        state = self.state
        with state.lock:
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

    def set_goal(self, shape: GoalShape) -> None:
        """Make ``shape`` the goal; raises InputError (and keeps the old goal) if it does not fit the
        board or lies outside the goals the policies were trained for."""
        GOALS.check(shape)
        with self.state.lock:
            goal = Goal.from_shape(shape, self.state.env.cfg)
            self.state.goal_shape, self.state.goal = shape, goal
        self.goal_layer.update(shape.centre, shape.radii, shape.yaw)

    def refresh(self) -> None:
        """Draw the simulator as it is now."""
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

"""Simulator panel: preset and seed, reset, and a stand-in demonstrator's rolling episode played live
(the scripted stroke, or the graph-reading expert that records demonstrations imitation can learn)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from app.state import PRESETS, Episode
from dgform.task.controllers import DEMONSTRATORS

if TYPE_CHECKING:
    from app.studio import Studio


class SimPanel:
    def __init__(self, studio: "Studio"):
        self.studio = studio
        gui = studio.server.gui
        with gui.add_folder("Simulator", order=10):
            self.preset = gui.add_dropdown("Preset", PRESETS, initial_value=studio.state.preset)
            self.seed = gui.add_number("Scene seed", initial_value=studio.state.seed, min=0, step=1)
            self.steps = gui.add_slider("Steps", min=10, max=200, step=10, initial_value=50)
            self.demonstrator = gui.add_dropdown("Demonstrator", tuple(DEMONSTRATORS), initial_value="stroke")
            self.reset_button = gui.add_button("Reset dough", icon=None)
            self.run_button = gui.add_button("Run scripted rolling", color="green")
            self.metrics = gui.add_markdown("No episode yet.")
        self.reset_button.on_click(lambda _: studio.jobs.start("Reset", self._reset_job))
        self.run_button.on_click(lambda _: studio.jobs.start("Scripted rolling", self._rolling_job))

    def _reset_job(self, progress) -> str:
        state = self.studio.state
        self.studio.make_env(self.preset.value, int(self.seed.value))
        return f"fresh {state.preset} scene, seed {state.seed}"

    def _rolling_job(self, progress) -> str:
        from dgform.sim.metrics.scores import evaluate
        from dgform.task.world import World

        studio, state = self.studio, self.studio.state
        if state.preset != self.preset.value:
            self._reset_job(progress)
        with state.lock:
            env, goal = state.env, state.goal
            env.reset_pin()
            start = evaluate(env, goal)
            world = World(env, state.goal_shape, "hetero")  # the expert reads what the task's camera sees
            controller, rng = DEMONSTRATORS[self.demonstrator.value], np.random.default_rng(0)
        steps = int(self.steps.value)
        handles = []
        live = studio.live  # draws the dough between and at the end of steps, at a fixed frame rate
        t0, frames0 = time.monotonic(), live.frames
        for t in range(steps):
            with state.lock:
                env.step(controller(world, t, rng), on_substep=live.hook(env))
                handles.append(env.handle_poses()[0])
            progress.update(t + 1, steps, f"step {t + 1}/{steps}")
        with state.lock:
            live.finish(env)
            wall_s, frames = time.monotonic() - t0, live.frames - frames0
            end = evaluate(env, goal)
        metrics = {k: float(np.asarray(end[k])[0]) for k in ("shape_iou", "iou", "binary_iou", "sdf", "density",
                                                            "max_height_m", "area_m2")}
        l0, l1 = float(np.asarray(start["loss"])[0]), float(np.asarray(end["loss"])[0])
        metrics["reward"] = 100.0 * (l0 - l1) / l0  # percent of the initial loss removed, as the task's return
        with state.lock:
            state.episode = Episode(np.stack(handles), metrics, rollout_steps=steps)
        self.metrics.content = "\n".join(f"- **{k}**: {v:.4g}" for k, v in metrics.items())
        return (f"rolled {steps} steps in {wall_s:.2f} s, shown live in {frames} frames; "
                f"shape IoU {metrics['shape_iou']:.3f} (binary IoU on the grid {metrics['binary_iou']:.3f}), reward {metrics['reward']:.1f} (% of the initial loss removed)")

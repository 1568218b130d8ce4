"""Simulator panel: preset and seed, reset, and a stand-in demonstrator's rolling episode played live
(the scripted stroke, or the graph-reading expert that records demonstrations imitation can learn).

The episode is the task's own (``dgform.task.episode.run_episode``, one horizon of Steps steps), so
its reward is the task's return: the percentage of the initial loss removed."""

from __future__ import annotations

import time

from app.context import StudioContext
from app.live import LiveEnv
from app.state import PRESETS, Episode
from dgform.task.controllers import DEMONSTRATORS

METRICS = ("shape_iou", "iou", "binary_iou", "sdf", "density", "max_height_m", "area_m2")
"""The end-of-episode metrics shown (and kept with the episode), before its reward."""


class SimPanel:
    def __init__(self, ctx: StudioContext):
        self.ctx = ctx
        gui = ctx.server.gui
        with gui.add_folder("Simulator", order=10):
            self.preset = gui.add_dropdown("Preset", PRESETS, initial_value=ctx.state.preset)
            self.seed = gui.add_number("Scene seed", initial_value=ctx.state.seed, min=0, step=1)
            self.steps = gui.add_slider("Steps", min=10, max=200, step=10, initial_value=50)
            self.demonstrator = gui.add_dropdown("Demonstrator", tuple(DEMONSTRATORS), initial_value="scripted")
            self.reset_button = gui.add_button("Reset dough", icon=None)
            self.run_button = gui.add_button("Run scripted rolling", color="green")
            self.metrics = gui.add_markdown("No episode yet.")
        self.reset_button.on_click(lambda _: ctx.jobs.start("Reset", self._reset_job))
        self.run_button.on_click(lambda _: ctx.jobs.start("Scripted rolling", self._rolling_job))

    def _reset_job(self, progress) -> str:
        state = self.ctx.state
        self.ctx.sim.make_env(self.preset.value, int(self.seed.value))
        return f"fresh {state.preset} scene, seed {state.seed}"

    def _rolling_job(self, progress) -> str:
        from dgform.task.controllers import controller_policy
        from dgform.task.episode import run_episode
        from dgform.task.world import World

        state, live = self.ctx.state, self.ctx.live
        if state.preset != self.preset.value:
            self._reset_job(progress)
        with state.lock:
            env = state.env
            env.reset_pin()
            # the expert reads what the task's camera sees; the dough is drawn between and at the end of
            # steps, at a fixed frame rate
            world = World(LiveEnv(env, live, state.lock), state.goal_shape, "hetero")
        policy = controller_policy(self.demonstrator.value, table=DEMONSTRATORS)
        steps = int(self.steps.value)
        t0, frames0 = time.monotonic(), live.frames
        result = run_episode(world, policy, horizons=1, horizon=steps,
                             on_step=lambda done, n: progress.update(done, n, f"step {done}/{n}"),
                             on_horizon=lambda k, outcome: live.finish(env))  # before the pin's reset
        wall_s, frames = time.monotonic() - t0, live.frames - frames0
        metrics = {k: float(result.end[k][0]) for k in METRICS}
        metrics["reward"] = float(result.returns[0])
        with state.lock:
            state.episode = Episode(result.executed[0, :, 0], metrics, rollout_steps=steps)
        self.metrics.content = "\n".join(f"- **{k}**: {v:.4g}" for k, v in metrics.items())
        return (f"rolled {steps} steps in {wall_s:.2f} s, shown live in {frames} frames; "
                f"shape IoU {metrics['shape_iou']:.3f} (binary IoU on the grid {metrics['binary_iou']:.3f}), "
                f"reward {metrics['reward']:.1f} (% of the initial loss removed)")

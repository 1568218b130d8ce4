"""The Inference panel's planner action: the privileged planner on the current scene and goal, drawn
live, its score per rollout beside the learned policy's, the timeline ending on the final state."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import free_port


@pytest.fixture(scope="module")
def studio(taichi_cpu):
    from app.main import build

    s = build(port=free_port())
    yield s
    s.server.stop()


@pytest.mark.slow
def test_the_planner_runs_live_beside_the_policy(studio, monkeypatch):
    panel = studio.learn_panel
    panel.rollouts.value = 1
    assert studio.jobs.start("Inference", panel._infer_job)
    studio.jobs.wait(600)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    frames = []
    sim = studio.context.sim
    show = sim.show_frame
    monkeypatch.setattr(sim, "show_frame", lambda p, h: (frames.append(p.copy()), show(p, h)))
    assert studio.jobs.start("Planner", panel._planner_job)
    studio.jobs.wait(900)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    result = panel.inference
    H = studio.state.env.cfg.horizon
    assert "planner (privileged)" in result.algo and len(result.rollouts) == 1
    assert len(frames) >= H and not np.array_equal(frames[0], frames[-1])  # drawn after every step
    text = studio.jobs.last_result
    assert "shape IoU per rollout" in text and "the learned policy's last run" in text
    assert panel.step.value == H - 1  # the timeline ends on the final state
    assert studio.state.episode.handles.shape == (H, 2, 7)  # the robot panel can plan it

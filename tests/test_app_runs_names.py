"""The app's checkpoint dropdown names runs relative to ``runs/`` and ``demos/`` (no absolute path of
the server's checkout reaches a browser), those names still find the files, and after inference the
timeline stands on the last step: the state the dough is shown in."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from dgform.core.errors import InputError
from tests.conftest import free_port

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "demos" / "checkpoints" / "dgform-il-quick.pt"
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not SHIPPED.exists(), reason="shipped checkpoint not built")]


@pytest.fixture(scope="module")
def studio(taichi_cpu, tmp_path_factory):
    from app.main import build

    runs = tmp_path_factory.mktemp("elsewhere") / "runs"
    (runs / "my-run").mkdir(parents=True)
    shutil.copy(SHIPPED, runs / "my-run" / "checkpoint.pt")
    s = build(port=free_port(), demos=REPO / "demos", runs=runs)
    yield s
    s.server.stop()


def test_the_dropdown_names_checkpoints_relative_to_their_folders(studio):
    panel = studio.learn_panel
    options = panel.checkpoint.options
    assert "runs/my-run/checkpoint.pt" in options and "demos/checkpoints/dgform-il-quick.pt" in options
    runs = studio.context.paths.runs
    for o in options:
        assert not Path(o).is_absolute() and str(REPO) not in o and str(runs) not in o, o
    panel.checkpoint.value = "runs/my-run/checkpoint.pt"
    assert panel.checkpoint_path() == runs / "my-run" / "checkpoint.pt"
    assert studio.state.checkpoint == panel.checkpoint_path()  # what the robot panel deploys
    panel.checkpoint.value = "demos/checkpoints/dgform-il-quick.pt"
    assert panel.checkpoint_path().resolve() == SHIPPED.resolve()
    assert studio.state.checkpoint == panel.checkpoint_path()


def test_a_name_not_listed_is_refused(studio):
    panel = studio.learn_panel
    before = panel.checkpoint.value
    panel.checkpoints.pop("runs/gone/checkpoint.pt", None)
    panel.checkpoint.options = (*panel.checkpoint.options, "runs/gone/checkpoint.pt")
    panel.checkpoint.value = "runs/gone/checkpoint.pt"
    try:
        assert panel.checkpoint_path() is None and studio.state.checkpoint is None
        with pytest.raises(InputError, match="not a listed checkpoint"):
            panel._infer_job(None)
    finally:
        panel.checkpoint.options = tuple(o for o in panel.checkpoint.options if o != "runs/gone/checkpoint.pt")
        panel.checkpoint.value = before


def test_after_inference_the_timeline_ends_on_the_final_state(studio):
    panel = studio.learn_panel
    panel.checkpoint.value = "runs/my-run/checkpoint.pt"
    panel.rollouts.value = 2
    assert studio.jobs.start("Inference", panel._infer_job)
    studio.jobs.wait(600)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    K, H = len(panel.inference.rollouts), len(panel.inference.rollouts[0].waypoints)
    assert K == 2
    assert panel.step.value == panel.step.max == K * H - 1 and not panel.step.disabled
    assert f"rollout {K}/{K}, step {H}/{H}" in panel.infer_info.content
    last = panel.inference.rollouts[-1]
    assert panel.waypoint_pin.visible
    assert "runs/my-run/checkpoint.pt" in panel.checkpoint.value and last.metrics["binary_iou"] >= 0

"""``dgform infer --scene reference`` is the app's default inference, headless: the same scene, goal
and result, so a number quoted for the app can be reproduced from the CLI."""

from __future__ import annotations

import json

from app.state import StudioState
from app.studio import START_GOAL
from dgform.cli.main import main


def test_infer_on_the_reference_scene_equals_the_apps_default_inference(taichi_cpu, capsys):
    from dgform.learn.checkpoint import load_policy
    from dgform.learn.evaluate import run_inference
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv

    checkpoint = "demos/checkpoints/dgform-il-quick.pt"
    assert main(["infer", "--checkpoint", checkpoint, "--scene", "reference", "--goal", "disc:0.23",
                 "--rollouts", "1", "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    state = StudioState()  # the app's env, built as app/sim_view.py builds it, and its start goal
    env = DoughEnv(SimConfig.preset(state.preset).replace(arch=state.arch), n_envs=1, seed=state.seed)
    app = run_inference(load_policy(checkpoint), env, START_GOAL, 1).rollouts[-1].metrics
    assert cli["scene"] == "reference"
    assert cli["shape_iou"] == app["shape_iou"] and cli["footprint_iou"] == app["footprint_iou"]
    assert main(["infer", "--checkpoint", checkpoint, "--rollouts", "1", "--json"]) == 0  # a random test scene
    assert json.loads(capsys.readouterr().out)["shape_iou"] != cli["shape_iou"]

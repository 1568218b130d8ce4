"""Teleoperated demonstrations: a scripted session recorded in the imported captures' format, then trained on."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dgform.cli.main import main

STROKE = 12  # action steps per stroke


def _script(path, h0: np.ndarray) -> list:
    """Roll away from the robot while pressing down, reset the pin, roll back."""
    away = [(h0 + [0.0, 0.01 * k, -0.002 * k]).tolist() for k in range(1, STROKE + 1)]
    back = [(h0 + [0.0, -0.01 * k, -0.002 * k]).tolist() for k in range(1, STROKE + 1)]
    steps = away + ["reset"] + back
    path.write_text(json.dumps({"steps": steps}))
    return steps


@pytest.mark.slow
def test_a_scripted_session_reads_back_as_a_dataset_and_trains_dgform_il(tmp_path, capsys, taichi_cpu):
    from dgform.demos.dataset import list_demos, load_demo
    from dgform.learn.config import PPOConfig, TrainConfig
    from dgform.task.config import TaskConfig
    from dgform.learn.train import train
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv

    h0 = DoughEnv(SimConfig.preset("quick"), 1, seed=0).handle_poses()[0, :, :3]
    steps = _script(tmp_path / "script.json", h0)
    root = tmp_path / "demos"
    rc = main(["demos", "record", "--script", str(tmp_path / "script.json"), "--out", str(root / "teleop_a"),
               "--preset", "quick", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["frames"] == len(steps) + 1  # the start, then one frame per step or reset
    assert data["graph_ok_fraction"] > 0.9

    demo = load_demo(root / "teleop_a")
    assert demo.frames == len(steps) + 1 and demo.info["source"] == "teleop"
    assert demo.rollouts == [(0, STROKE + 1), (STROKE + 1, 2 * STROKE + 2)]  # split where the pin was reset
    manip = np.asarray(demo.graph.manip)
    assert manip[STROKE, 0, 1] > manip[0, 0, 1] + 0.05 and manip[-1, 0, 1] < manip[STROKE + 1, 0, 1] - 0.05
    assert demo.thumbnails and np.asarray(demo.graph.obj)[np.asarray(demo.graph.ok)].std() > 0
    [info] = list_demos(root)
    assert info.source == "teleop" and info.frames == demo.frames and info.status == "pending"

    main(["demos", "list", "--root", str(root)])
    assert "teleop_a: 26 frames, 2 rollouts" in capsys.readouterr().out

    cfg = TrainConfig(algo="dgform-il", iterations=1, envs=2, demos=str(root), ppo=PPOConfig(episodes_per_update=1), task=TaskConfig(horizon=4, horizons=1))
    assert train(cfg).iterations == 1


def test_a_bad_script_names_the_step(tmp_path):
    from dgform.core.errors import InputError
    from dgform.demos.teleop import load_script

    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"steps": [[[0, 0, 0.1], [0.3, 0, 0.1]], [[0, 0, "x"]]]}))
    with pytest.raises(InputError, match="step 1"):
        load_script(path)
    np.save(tmp_path / "ok.npy", np.zeros((3, 2, 3)))
    assert len(load_script(tmp_path / "ok.npy")) == 3


def test_the_apps_record_toggle_saves_the_dragged_session(tmp_path, taichi_cpu):
    from app.main import build
    from dgform.demos.dataset import list_demos, load_demo
    from tests.conftest import free_port

    studio = build(port=free_port())
    try:
        studio.context.paths.demos = tmp_path
        panel = studio.teleop_panel
        panel.set_recording(True)
        with studio.state.lock:
            h0 = studio.state.env.handle_poses()[0, :, :3]
            for k in range(1, 6):
                panel.step_to(h0 + [0.0, 0.01 * k, -0.002 * k])
        path = panel.set_recording(False)
    finally:
        studio.server.stop()
    demo = load_demo(path)
    assert demo.frames == 6 and demo.info["source"] == "teleop"
    assert [d.source for d in list_demos(tmp_path)] == ["teleop"]


@pytest.mark.slow
def test_the_scripted_stroke_records_as_a_demonstration_that_gains_on_its_goal(tmp_path, capsys, taichi_cpu):
    """``--scripted-goal``: the task's scripted stroke as a demonstrator; the recorded handles are the
    executed ones, one rollout per horizon, and the dough ends closer to the goal than it started."""
    from dgform.demos.dataset import load_demo
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.sim.goals import Goal
    from dgform.sim.metrics.scores import evaluate
    from dgform.task.goal_distribution import parse_goal
    from dgform.demos.teleop import RESET, scripted_demonstration

    sim = SimConfig.preset("quick")
    steps = scripted_demonstration(sim, 2, parse_goal("disc:0.23"), horizons=2)
    assert len(steps) == 2 * (sim.horizon + 1) and steps[sim.horizon] == RESET == steps[-1]
    env = DoughEnv(sim, 1, seed=2)
    goal = Goal.from_shape(parse_goal("disc:0.23"), sim)
    before = evaluate(env, goal)["binary_iou"][0]
    for s in steps:
        env.reset_pin() if isinstance(s, str) else env.step(s[None])
    assert evaluate(env, goal)["binary_iou"][0] > before + 0.05

    out = tmp_path / "demos" / "stroke"
    assert main(["demos", "record", "--scripted-goal", "disc:0.23", "--horizons", "1", "--preset", "quick",
                 "--seed", "2", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["rollouts"] == 1 and data["frames"] == sim.horizon + 2
    assert load_demo(out).info["script"] == "scripted:disc:0.23"


@pytest.mark.parametrize("args", [[], ["--script", "s.json", "--scripted-goal", "disc:0.23"],
                                  ["--scripted-goal", "disc:0.23", "--horizons", "0"],
                                  ["--scripted-goal", "disc:0.23", "--demonstrator", "human"],
                                  ["--script", "s.json", "--demonstrator", "expert"]])
def test_record_needs_one_source_of_steps(tmp_path, capsys, args):
    assert main(["demos", "record", "--out", str(tmp_path / "x"), *args]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_the_shipped_expert_demonstrations_are_what_the_recording_command_makes(tmp_path, capsys, taichi_cpu):
    """demos/expert/README.md's first command, one horizon: the same handle poses as the shipped dataset's
    first rollout (a change to the expert, the simulator or the recorder shows up here)."""
    from pathlib import Path

    from dgform.demos.dataset import load_demo

    root = Path(__file__).resolve().parents[1] / "demos" / "expert"
    command = next(line.split()[1:] for line in (root / "README.md").read_text().splitlines()
                   if line.strip().startswith("dgform demos record"))
    out = tmp_path / "expert_0"
    command[command.index("--out") + 1] = str(out)
    assert main([*command, "--horizons", "1", "--json"]) == 0
    capsys.readouterr()
    made, shipped = load_demo(out), load_demo(root / "expert_0")
    n = len(made.graph.manip)
    assert made.info["script"].startswith("expert:") and n > 20
    np.testing.assert_allclose(made.graph.manip, shipped.graph.manip[:n], atol=1e-9)


def test_the_recorder_sees_a_half_rolled_dough_under_its_pin(taichi_cpu):
    """The recorder knows its simulated pin's pose, so only what stands high where the pin projects
    is the pin: a dough whose unrolled half stands 9 cm above its rolled half keeps that half, with
    its height at the nodes there. The importer's pass for real captures, which knows no pose, leaves
    out everything that high."""
    import dataclasses
    import math

    from dgform.demos.capture.zed import RGBDFrame
    from dgform.graph.abstraction import extract_object_graph
    from dgform.robot.curi import CuriScene
    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.sim.goals import Goal, GoalShape
    from dgform.sim.render.rgbd import render_rgbd
    from dgform.demos.teleop import TeleopConfig, TeleopRecorder

    cfg = SimConfig.preset("quick")
    rng = np.random.default_rng(0)
    disc = Goal.from_shape(GoalShape("disc", radii=(0.2, 0.2)), cfg).particles
    block = rng.uniform([0.1, -0.15, 0.0], [0.17, 0.15, 0.16], (4 * cfg.n_particles, 3))
    block = block[np.hypot(block[:, 0], block[:, 1]) < 0.19]
    dough = np.concatenate([disc[disc[:, 0] < 0.1], block])
    env = DoughEnv(cfg, 1, seed=0)
    env.set_state(dough[rng.choice(len(dough), cfg.n_particles, replace=False)][None])
    env.pin.set(np.arange(1), np.array([[-0.08, 0.0, disc[:, 2].max() + env.pin_radius - 0.01]]),
                np.full(1, math.pi / 2))
    t = TeleopConfig()
    rec = TeleopRecorder(env, CuriScene().head_camera(t.camera_width, t.camera_height), t)
    assert rec.proc.ok[-1], rec.proc.reasons[-1]
    nodes = rec.proc.nodes[-1]
    assert nodes[1, 2] > 0.12 and nodes[5, 2] < 0.1  # node 1 (+x) on the unrolled half, node 5 rolled
    free = render_rgbd(env.particles()[0], rec.proc.camera)  # the pin-free view agrees
    pin_free = extract_object_graph(free.rgb, free.depth, rec.proc.camera,
                                    dataclasses.replace(rec.proc.graph_cfg, above_top_m=math.inf))
    assert pin_free.ok, pin_free.reason
    np.testing.assert_allclose(nodes[1:, 2], pin_free.nodes[1:, 2], atol=0.015)
    h = env.handle_poses()[0, :, :3]
    seen = render_rgbd(env.particles()[0], rec.proc.camera, pin_ends=h, pin_radius=env.pin_radius)
    blind = rec.proc.analyse(RGBDFrame(2, 0.0, seen.rgb, seen.depth)).graph
    high = [1, 2, 8]  # the nodes on the unrolled half: too low, or no graph at all
    assert not blind.ok or np.abs(blind.nodes[high, 2] - pin_free.nodes[high, 2]).max() > 0.03

"""The app's behaviour without a browser: jobs, goal placement, the scripted episode, teleoperation."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dgform.core.errors import InputError
from tests.conftest import free_port


@pytest.fixture(scope="module")
def studio(taichi_cpu):
    from app.main import build

    s = build(port=free_port())
    yield s
    s.server.stop()


def elsewhere(studio, demos: Path, *imports: Path):
    """The studio's context with another demonstrations folder (and more import roots), for a second panel."""
    ctx = studio.context
    return replace(ctx, paths=replace(ctx.paths, demos=demos, imports=(*ctx.paths.imports, *imports)))


def test_click_ray_hits_board_plane():
    from app.scene_layers import ray_hits_board

    hit = ray_hits_board((0.1, -1.0, 1.0), (0.0, 1.0, -1.0) / np.sqrt(2))
    assert hit == pytest.approx((0.1, 0.0))
    assert ray_hits_board((0, 0, 1.0), (0, 0, 1.0)) is None  # pointing away
    assert ray_hits_board((5.0, 0, 1.0), (0, 0, -1.0)) is None  # off the board


def test_failing_job_reports_and_server_keeps_working(studio):
    def bad(progress):
        raise InputError("capture.csv", "line 7", "expected a number")

    assert studio.jobs.start("Import", bad)
    studio.jobs.wait(10)
    assert studio.jobs.last_error == "capture.csv: line 7: expected a number"
    assert studio.jobs.start("Next", lambda p: "fine")
    studio.jobs.wait(10)
    assert studio.jobs.last_result == "fine"


def test_only_one_job_at_a_time_and_cancel(studio):
    def slow(progress):
        for i in range(200):
            progress.update(i, 200, "working")
            time.sleep(0.02)
        return "finished"

    assert studio.jobs.start("Slow", slow)
    assert not studio.jobs.start("Other", lambda p: "x")
    studio.jobs.cancel()
    studio.jobs.wait(10)
    assert not studio.jobs.busy
    assert studio.jobs.last_result != "finished"


def test_clicking_the_board_moves_the_goal(studio):
    studio.goal_panel.apply((0.05, -0.03))
    shape = studio.state.goal_shape
    assert shape.centre == pytest.approx((0.05, -0.03))
    assert np.asarray(studio.state.goal.particles)[:, :2].mean(axis=0) == pytest.approx((0.05, -0.03), abs=5e-3)
    studio.goal_panel.apply((0.0, 0.0))


def test_a_goal_that_does_not_fit_is_refused(studio):
    before = studio.state.goal_shape
    assert not studio.goal_panel.apply((0.0, 0.35))  # a 0.23 m disc there leaves the trained range
    assert studio.state.goal_shape == before
    assert studio.goal_panel.apply((0.0, 0.0))


def test_scripted_rolling_flattens_dough_and_records_episode(studio):
    studio.sim_panel.steps.value = 40
    assert studio.jobs.start("Scripted rolling", studio.sim_panel._rolling_job)
    studio.jobs.wait(300)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    episode = studio.state.episode
    assert episode is not None and episode.handles.shape == (40, 2, 7)
    assert episode.metrics["reward"] > 0
    assert np.isfinite(list(episode.metrics.values())).all()


def test_the_expert_demonstrator_rolls_in_the_app_and_turns_back(studio):
    panel = studio.sim_panel
    panel.steps.value, panel.demonstrator.value = 20, "expert"
    studio.sim_panel._reset_job(None)
    try:
        assert studio.jobs.start("Scripted rolling", panel._rolling_job)
        studio.jobs.wait(300)
    finally:
        panel.demonstrator.value = "scripted"
    assert studio.jobs.last_error is None, studio.jobs.last_error
    episode = studio.state.episode
    assert episode.handles.shape == (20, 2, 7) and episode.metrics["reward"] > 0
    moves = np.diff(episode.handles[:, :, 1].mean(axis=1))
    assert (moves > 1e-4).any() and (moves < -1e-4).any()  # a back-and-forth stroke, not a drift


def test_robot_plans_and_tracks_the_last_episode(studio):
    assert studio.state.episode is not None  # from the scripted rolling test above
    panel = studio.robot_panel
    before = panel.head_image.image.copy()
    assert before.std() > 10  # the head camera shows the board and the dough from the start
    panel.points.value = 2000
    assert studio.jobs.start("Plan + execute", panel._plan_job)
    studio.jobs.wait(300)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert np.abs(panel.head_image.image.astype(int) - before).max() > 50  # the rolled dough, not the first view
    stats = panel.tracking.stats
    assert stats["steps"] == 2000 and stats["tracking_rms_mm"] < 5.0 and stats["joint_limit_violations"] == 0
    panel.seek(0.0)
    start = studio.context.curi.handle_poses().copy()
    panel.seek(1.9)
    assert np.abs(studio.context.curi.handle_poses() - start).max() > 1e-3  # the replay moves the hands


def test_teleop_target_moves_the_pin(studio):
    from app.panels.teleop import handle_targets

    env = studio.state.env
    env.reset_pin()
    start = env.handle_poses()[0, :, :3].copy()
    centre = start.mean(axis=0) + np.array([0.0, 0.03, 0.0])
    target = handle_targets(centre, np.array([1.0, 0, 0, 0]), env.pin_half_length)
    assert np.linalg.norm(target[1] - target[0]) == pytest.approx(2 * env.pin_half_length)
    studio.teleop_panel.enabled.value = True  # the checkbox starts the teleoperation job
    deadline = time.monotonic() + 120
    while not studio.jobs.busy and time.monotonic() < deadline:
        time.sleep(0.05)
    assert studio.jobs.busy
    studio.teleop_panel._target = target
    while studio.teleop_panel._target is not None and time.monotonic() < deadline:
        time.sleep(0.1)
    studio.teleop_panel.enabled.value = False
    studio.jobs.wait(30)
    moved = env.handle_poses()[0, :, 1].mean() - start[:, 1].mean()
    assert moved == pytest.approx(0.03, abs=0.004)


def test_demos_panel_plays_and_curates_a_copy(studio, tmp_path):
    import shutil

    from app.panels.demos import DemosPanel
    from dgform.demos.dataset import load_curation

    shipped = sorted(studio.context.paths.demos.glob("*.mcap"))
    assert shipped, "the app ships sample demonstrations"
    for p in shipped[:1]:
        shutil.copy(p, tmp_path / p.name)
    panel = DemosPanel(elsewhere(studio, tmp_path))
    name = shipped[0].stem
    assert panel.choice.options == ("(none)", name) and panel.demo is None
    panel.load(name)
    assert panel.demo is not None
    frames = panel.demo.frames
    panel.frame.value = frames // 2
    panel.show(frames // 2)
    assert f"frame {frames // 2 + 1}/{frames}" in panel.info.content
    panel.curate(status="accepted")
    panel.curate(trim=(2, frames - 2))
    panel.curate(note="good rollout")
    cur = load_curation(tmp_path / f"{name}.mcap")
    assert (cur.status, cur.trim, cur.notes) == ("accepted", (2, frames - 2), ["good rollout"])
    panel.curate(trim=(5, 10 ** 6))  # out of range: refused, nothing written
    assert load_curation(tmp_path / f"{name}.mcap").trim == (2, frames - 2)


def test_inference_timeline_and_robot_execute_the_shipped_checkpoint(studio):
    panel = studio.learn_panel
    assert panel.checkpoint.value.endswith(".pt"), "the app ships a checkpoint to infer with"
    panel.rollouts.value = 2
    assert studio.jobs.start("Inference", panel._infer_job)
    studio.jobs.wait(600)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    result = panel.inference
    K, H = len(result.rollouts), len(result.rollouts[0].waypoints)
    assert K == 2 and studio.state.episode.handles.shape == (K * H, 2, 7)
    panel.step.value = K * H - 1
    panel.show_step(K * H - 1)
    assert f"rollout {K}/{K}, step {H}/{H}" in panel.infer_info.content
    studio.robot_panel.points.value = 1000
    assert studio.jobs.start("Plan + execute", studio.robot_panel._plan_job)
    studio.jobs.wait(300)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert studio.robot_panel.tracking.stats["steps"] == 1000


def test_training_from_the_app_draws_curves(studio):
    panel = studio.learn_panel
    panel.algo.value = "ppo-he"
    panel.iterations.value = 2
    panel.envs.value = 2
    folders = panel.demos.options
    assert folders[0] == str(studio.context.paths.demos) and len(folders) == len(set(folders))
    panel.demos.value = folders[-1]  # a folder of datasets inside the demos root, where there is one
    assert studio.jobs.start("Train", panel._train_job)
    studio.jobs.wait(600)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert [r["iteration"] for r in panel.history] == [0, 1]
    assert len(panel.curves.data[0]) == 2
    assert panel.checkpoint.value.endswith("checkpoint.pt")
    config = json.loads((Path(panel.checkpoint.value).parent / "config.json").read_text())
    assert config["demos"] == folders[-1]


def test_switching_preset_in_a_job_keeps_working(studio):
    panel = studio.sim_panel
    panel.preset.value = "paper"
    assert studio.jobs.start("Reset", panel._reset_job)
    studio.jobs.wait(120)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert studio.state.env.particles().shape[1] == 10_000
    panel.preset.value = "quick"
    assert studio.jobs.start("Reset", panel._reset_job)
    studio.jobs.wait(120)
    assert studio.state.env.particles().shape[1] < 10_000


def test_bi_rp_model_comes_from_the_demonstrations(studio):
    model = studio.robot_panel.relative_model()
    assert model is not None and len(model.weights) == 4
    mean, _ = model.predict(np.linspace(0, 1, 5))
    # the demonstrators hold the pin: the hands stay about one pin length apart
    assert np.linalg.norm(mean, axis=1) == pytest.approx(0.30, abs=0.03)


def test_plan_cli_on_the_demos_folder_uses_the_apps_bi_rp_model(studio, tmp_path, capsys):
    import json

    from dgform.cli.main import main
    from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual
    from dgform.robot.planning.synthetic import rolling_handles

    waypoints = rolling_handles(np.linspace(0.0, 10.0, 50))
    np.save(tmp_path / "w.npy", waypoints)
    root = studio.context.paths.demos
    assert main(["plan", "--waypoints", str(tmp_path / "w.npy"), "--demos", str(root), "--points", "1000",
                 "--rate", "100", "--out", str(tmp_path / "t.npz"), "--json"]) == 0
    name = json.loads(capsys.readouterr().out)["relative_model"]
    assert name.startswith("Bi-RP from ") and name.endswith(f"demonstrated rollouts in {root}")
    app_plan = plan_bimanual(waypoints, PlanConfig(points=1000, rate_hz=100.0), studio.robot_panel.relative_model())
    with np.load(tmp_path / "t.npz") as cli_plan:
        np.testing.assert_array_equal(cli_plan["poses"], app_plan.poses)


def test_dragging_the_held_pin_moves_both_hands_by_ik_or_refuses(studio):
    panel, curi = studio.robot_panel, studio.context.curi
    curi.reset()
    start = curi.handle_poses().copy()
    centre = np.concatenate([start[:, :3].mean(axis=0) + (0.0, 0.04, 0.02), start[0, 3:]])
    assert panel.move_pin(centre)
    now = curi.handle_poses()
    assert np.abs(now[:, :3] - (start[:, :3] + (0.0, 0.04, 0.02))).max() < 1e-3  # both hands moved together
    before = curi.joint_positions()
    far = centre.copy()
    far[:3] = (0.0, 2.0, 0.1)  # two metres away: out of reach
    assert not panel.move_pin(far)
    assert np.allclose(curi.joint_positions(), before)  # CURI stays as it was
    assert "cannot reach" in panel.info.content


def test_importing_a_capture_from_the_app(studio, tmp_path, monkeypatch):
    from app.panels.demos import DemosPanel

    capture = studio.context.paths.demos / "captures" / "rolling_b"
    panel = DemosPanel(elsewhere(studio, tmp_path, tmp_path))
    panel.mocap_path.value = str(capture / "optitrack.csv")
    panel.zed_path.value = str(capture / "zed")
    panel.calib_path.value = str(capture / "camera_calib.json")
    panel.import_name.value = "mine"
    assert studio.jobs.start("Import capture", panel._import_job)
    studio.jobs.wait(300)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert (tmp_path / "mine.mcap").exists() and panel.demo is not None and panel.demo.name == "mine"
    assert studio.jobs.last_result.startswith("imported mine: 73 frames, 3 rollouts"), studio.jobs.last_result
    # what the import warns of reaches the user (a pose the frames contradict, a short take, ...)
    from dgform.demos.capture import importer

    real = importer.import_capture
    monkeypatch.setattr(importer, "import_capture",
                        lambda *a, **k: replace(real(*a, **k), warnings=["the synced pin pose looks off"]))
    panel.import_name.value = "again"
    assert studio.jobs.start("Import capture", panel._import_job)
    studio.jobs.wait(300)
    assert "warning: the synced pin pose looks off" in studio.jobs.last_result, studio.jobs.last_result
    monkeypatch.setattr(importer, "import_capture", real)
    panel.mocap_path.value = str(tmp_path / "missing.csv")  # bad input: an error naming the file, nothing written
    panel.import_name.value = "other"
    assert studio.jobs.start("Import capture", panel._import_job)
    studio.jobs.wait(60)
    assert "missing.csv" in studio.jobs.last_error and not (tmp_path / "other.mcap").exists()


def test_the_panel_shows_how_many_clients_share_the_studio(studio):
    import msgspec
    import viser
    from viser import _messages
    from websockets.sync.client import connect

    def count_reads(n: int) -> bool:
        deadline = time.time() + 10
        while f"{n} client" not in studio.clients.content and time.time() < deadline:
            time.sleep(0.05)
        return f"{n} client" in studio.clients.content

    assert count_reads(0)
    camera = _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                           (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    with connect(f"ws://127.0.0.1:{studio.server.get_port()}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))  # viser counts a client from its camera
        assert count_reads(1) and "share" in studio.clients.content
    assert count_reads(0)


def test_the_live_view_draws_only_new_simulator_states(studio, monkeypatch):
    """Every frame the scripted episode draws is a state the simulator passed through (between or at the
    end of steps), none twice, the last one the episode's end; the result line counts them."""
    from dgform.sim.scripted import goal_script, scripted_rolling_targets

    panel, steps = studio.sim_panel, 20
    panel.steps.value = steps
    sim = studio.context.sim
    sim.make_env("quick", 3)
    drawn = []
    update = sim.dough.update
    monkeypatch.setattr(sim.dough, "update", lambda p: (drawn.append(np.array(p)), update(p))[1])
    assert studio.jobs.start("Scripted rolling", panel._rolling_job)
    studio.jobs.wait(300)
    assert studio.jobs.last_error is None, studio.jobs.last_error
    assert f"shown live in {len(drawn)} frames" in studio.jobs.last_result
    monkeypatch.undo()
    sim.make_env("quick", 3)  # the same episode again, every substep recorded
    env, centre = studio.state.env, studio.state.goal_shape.centre
    env.reset_pin()
    script = goal_script(env.cfg.pin, [studio.state.goal])
    states = []
    for t in range(steps):
        env.step(scripted_rolling_targets(env.handle_poses(), t, env.pin_radius, centre, script),
                 on_substep=lambda done, n: states.append(env.particles()[0].tobytes()))
    assert len(drawn) >= 2 and all(f.tobytes() in states for f in drawn)
    assert len({f.tobytes() for f in drawn}) == len(drawn)
    assert drawn[-1].tobytes() == states[-1]


def test_a_saved_recording_refreshes_the_panels_that_list_demonstrations(studio, tmp_path, monkeypatch):
    """Teleoperation knows no other panel: it saves into the context's demonstrations folder and emits
    ``demos_changed``, and the demonstrations and training panels list that folder again."""
    monkeypatch.setattr(studio.context.paths, "demos", tmp_path)
    panel = studio.teleop_panel
    try:
        panel.set_recording(True)
        with studio.state.lock:
            h0 = studio.state.env.handle_poses()[0, :, :3]
            panel.step_to(h0 + [0.0, 0.01, -0.002])
        path = Path(panel.set_recording(False))
        assert path.parent == tmp_path
        assert studio.demos_panel.choice.options == ("(none)", path.stem)
        assert studio.learn_panel.demos.options == (str(tmp_path),)
    finally:
        monkeypatch.undo()
        studio.context.demos_changed.emit()
    assert studio.learn_panel.demos.options[0] == str(studio.context.paths.demos)

"""``dgform solve``: its keys, the files plan and deploy read, and bad input refused with nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dgform.cli.main import main


@pytest.mark.parametrize("args,where", [
    (["--method", "magic"], "--method"),
    (["--horizons", "0"], "--horizons"),
    (["--goal", "disc:0.1"], "radius"),
    (["--goal", "disc:0.23:0.3:0.3"], "centre"),
    (["--pin-max-yaw", "0"], "--pin-max-yaw"),
    (["--pin-max-roll", "-1"], "--pin-max-roll"),
    (["--pin-max-dz", "0"], "--pin-max-dz"),
    (["--release-steps", "-1"], "--release-steps"),
    (["--outside-weight", "-0.5"], "--outside-weight"),
    (["--restarts", "0"], "--restarts"),
    (["--method", "adam", "--restarts", "2"], "--restarts"),
    (["--beam", "0"], "--beam"),
    (["--method", "adam", "--beam", "2"], "--beam"),
    (["--start-yaws", "0"], "--start-yaws"),
    (["--start-yaws", "3", "--beam", "2"], "--start-yaws"),
    (["--keep", "0"], "--keep"),
    (["--keep", "3", "--beam", "2"], "--keep"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, where):
    out = tmp_path / "solve"
    assert main(["solve", "--scenes", "1", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and where in err, err
    assert not out.exists()


def test_an_unwritable_out_is_refused_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["solve", "--scenes", "1", "--out", str(blocker / "solve")]) == 2
    assert "file" in capsys.readouterr().err


def test_solve_writes_waypoints_for_plan(taichi_cpu, tmp_path, capsys):
    out = tmp_path / "solve"
    assert main(["solve", "--scenes", "1", "--horizons", "2", "--candidates", "2", "--rounds", "1", "--lookahead", "1",
                 "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("method", "scenes", "horizons", "iou_per_horizon", "normalized_iou", "footprint_iou", "sim_steps",
                "wall_s", "actions", "shape_iou_released", "normalized_iou_released", "footprint_iou_released"):
        assert key in data
    assert data["privileged"] is True and len(data["iou_per_horizon"]) == 2
    assert np.allclose(np.mean(data["per_scene_iou_per_horizon"], axis=0), data["iou_per_horizon"])
    assert len(data["actions"]) == 1 and len(data["actions"][0]) == 2  # scenes x rollouts
    wp = np.load(data["actions"][0][1])
    assert wp.shape == (25, 2, 7)
    assert main(["plan", "--waypoints", data["actions"][0][1], "--points", "500", "--out", str(tmp_path / "t.npz"),
                 "--json"]) == 0


def test_restarts_keep_per_scene_the_best_whole_episode(taichi_cpu, tmp_path, capsys):
    """Each scene ends in the episode of the restart that left it closest to its goal's shape (pin
    lifted off), with that episode's executed rollouts, so the kept plan replays to the same score."""
    from dgform.sim.config import SimConfig
    from dgform.task.episode import RELEASE_STEPS, best_per_env, run_episode
    from dgform.task.planners.registry import make_planner
    from dgform.task.splits import draw_split

    sim = SimConfig.preset("quick")
    draw = draw_split("all", 3, 0)
    world = draw.world(sim)
    runs = []
    for seed in (0, 1):
        draw.reset(world)
        runs.append(run_episode(world, make_planner("cem", seed, candidates=2, rounds=1), 1, sim.horizon,
                                release_steps=RELEASE_STEPS))
    best, pick = best_per_env(runs)
    released = np.stack([r.released["shape_iou"] for r in runs])
    assert np.array_equal(best.released["shape_iou"], released.max(axis=0))
    for e, r in enumerate(pick):
        assert np.array_equal(best.executed[:, :, e], runs[r].executed[:, :, e])
        assert best.per_horizon[-1]["shape_iou"][e] == runs[r].per_horizon[-1]["shape_iou"][e]

    assert main(["solve", "--scenes", "3", "--horizons", "1", "--candidates", "2", "--rounds", "1", "--lookahead", "1",
                 "--restarts", "2", "--out", str(tmp_path / "solve"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["restarts"] == 2 and data["per_scene_restart"] == pick.tolist()
    assert np.allclose(data["per_scene_shape_iou"], best.per_horizon[-1]["shape_iou"])
    assert data["shape_iou_released"] == pytest.approx(best.released["shape_iou"].mean())


def _replay_kept_path(result, kept, start_yaws=None) -> None:
    """Execute the kept path's pin actions rollout by rollout from the scenes' start, with the task's
    pin reset (and, with ``start_yaws``, each rollout's pin turned to its kept copy's start yaw), and
    check that the task gives the path's scores after every rollout bit for bit."""
    from dgform.sim.config import SimConfig
    from dgform.task.planners.beam import turn_pins
    from dgform.task.splits import draw_split

    sim = SimConfig.preset("quick")
    world = draw_split("all", kept.shape[1], 0).world(sim)
    for k, outcome in enumerate(result.horizons):
        if start_yaws is not None:
            turn_pins(world, start_yaws[kept[k] % len(start_yaws)])
        for command in outcome.commands:
            _, metrics = world.step_pin(command)
        assert np.array_equal(metrics["shape_iou"], result.per_horizon[k]["shape_iou"])
        assert np.array_equal(world.env.handle_poses(), outcome.executed[-1])
        world.reset_pin()
    assert np.array_equal(result.returns, sum(o.rewards.sum(axis=0) for o in result.horizons))


def _beam(start_yaws=None, width=2, horizons=2, keep=1):
    from dgform.sim.config import SimConfig
    from dgform.task.planners.beam import run_beam_episode, widen
    from dgform.task.planners.registry import make_planner
    from dgform.task.splits import draw_split

    sim = SimConfig.preset("quick")
    wide = widen(draw_split("all", 2, 0), width).world(sim)
    # 3 candidates: the mean, the lift, and one random draw, so the copies' searches differ
    result, kept = run_beam_episode(wide, make_planner("cem", 0, candidates=3, rounds=1), width, horizons,
                                    sim.horizon, start_yaws=start_yaws, keep=keep)
    assert kept.shape == (horizons, 2) and kept.min() >= 0 and kept.max() < width
    return result, kept


def test_beam_keeps_a_path_that_replays_in_the_task(taichi_cpu, tmp_path, capsys):
    """The beam's kept path is a real episode: its pin actions, executed rollout by rollout from the
    scenes' start with the task's pin reset, give its scores after every rollout bit for bit (each
    rollout continued the state the last one kept, the pin and the episode's bookkeeping included)."""
    result, kept = _beam()
    assert kept.any()  # with these seeds a second copy wins somewhere: the path is not the first copy's episode
    _replay_kept_path(result, kept)

    assert main(["solve", "--scenes", "2", "--horizons", "1", "--candidates", "2", "--rounds", "1",
                 "--beam", "2", "--out", str(tmp_path / "solve"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["beam"] == 2 and np.shape(data["beam_kept_copy"]) == (1, 2)
    assert len(data["actions"]) == 2 and np.load(data["actions"][1][0]).shape == (25, 2, 7)


def test_beam_with_start_yaws_replays_with_each_kept_copy_s_start_yaw(taichi_cpu, tmp_path, capsys):
    """``--start-yaws``: copy w of a scene starts every rollout at its own yaw, and the kept path is the
    episode that starts each rollout at its kept copy's yaw (the relaxed task's reset) and executes
    its actions; the copies' yaws are what the executed handle poses show at each rollout's start."""
    yaws = np.array([0.0, np.pi / 2])
    result, kept = _beam(yaws)
    assert kept.any()
    _replay_kept_path(result, kept, yaws)
    first_yaw = [2 * np.arctan2(o.executed[0, :, 0, 6], o.executed[0, :, 0, 3]) for o in result.horizons]
    for k in range(len(result.horizons)):  # one step turns the pin by at most max_yaw (0.0667 rad)
        assert np.all(np.abs(first_yaw[k] - yaws[kept[k]]) < 0.07), (first_yaw[k], kept[k])

    assert main(["solve", "--scenes", "1", "--horizons", "1", "--candidates", "2", "--rounds", "1",
                 "--beam", "2", "--start-yaws", "2", "--out", str(tmp_path / "solve"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["start_yaws_deg"] == [0.0, 90.0] and np.shape(data["beam_kept_copy"]) == (1, 1)


def test_a_beam_keeping_two_lineages_replays_the_best_final_copy_s_lineage(taichi_cpu, tmp_path, capsys):
    """``--keep 2``: the two best copies of each scene go on after every rollout; the path traced
    back from the copy that ends best is a real episode of the task (replayed bit for bit)."""
    result, kept = _beam(width=3, horizons=3, keep=2)
    _replay_kept_path(result, kept)

    assert main(["solve", "--scenes", "1", "--horizons", "2", "--candidates", "2", "--rounds", "1",
                 "--beam", "2", "--keep", "2", "--out", str(tmp_path / "solve"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["keep"] == 2 and np.shape(data["beam_kept_copy"]) == (2, 1)


def test_lineages_stay_in_place_and_cover_every_start_yaw():
    """The copies that go on keep their own states (a device copy may not read an env it writes),
    every other copy continues one of them, and with a beam of keep x yaws each lineage holds one
    copy of every start yaw."""
    from dgform.task.planners.beam import lineage_parents

    rng = np.random.default_rng(0)
    for width, keep, classes in [(4, 2, 1), (8, 2, 4), (6, 3, 2), (5, 2, 1), (4, 1, 4)]:
        best_first = np.stack([rng.permutation(width)[:keep] for _ in range(6)])
        parent = lineage_parents(best_first, width, classes)
        for b in range(6):
            assert np.array_equal(parent[b, best_first[b]], best_first[b])
            assert set(parent[b]) == set(best_first[b])
            if width == keep * classes:
                for lineage in best_first[b]:
                    assert sorted(np.flatnonzero(parent[b] == lineage) % classes) == list(range(classes))


def test_goals_moved_onto_the_dough_keep_their_shape_and_sit_on_its_start_centroid(taichi_cpu):
    """``SplitDraw.goals_on_dough``: each goal's centre is the centroid of its scene's dough as a reset
    DoughEnv holds it; kind, radii and yaw stay; the distance moved is reported."""
    from dataclasses import replace

    from dgform.sim.config import SimConfig
    from dgform.sim.env import DoughEnv
    from dgform.task.splits import draw_split

    sim = SimConfig.preset("quick")
    draw = draw_split("all", 3, 0)
    moved_draw, moved = draw.goals_on_dough(sim)
    env = DoughEnv(draw.sim_config(sim), draw.scenes)
    env.reset(seeds=draw.scene_seeds)
    centres = env.particles()[..., :2].mean(axis=1)
    for before, after, c, m in zip(draw.goals, moved_draw.goals, centres, moved):
        assert after == replace(before, centre=(float(c[0]), float(c[1])))
        assert m == pytest.approx(np.hypot(*(np.asarray(before.centre) - c)))
    assert moved.min() > 0.01 and moved_draw.scene_seeds is draw.scene_seeds


def test_solve_with_goals_on_the_dough_starts_closer_to_them(taichi_cpu, tmp_path, capsys):
    """``--goal-on-dough`` (a relaxed task): the JSON says so and how far each goal moved, and a goal
    of the dough's volume centred on it overlaps the start more than the split's goal does."""
    args = ["solve", "--scenes", "2", "--horizons", "1", "--candidates", "1", "--rounds", "1", "--json"]
    assert main([*args, "--out", str(tmp_path / "task")]) == 0
    task = json.loads(capsys.readouterr().out)
    assert main([*args, "--goal-on-dough", "--out", str(tmp_path / "relaxed")]) == 0
    relaxed = json.loads(capsys.readouterr().out)
    assert task["goal_on_dough"] is False and task["goal_moved_m"] is None
    assert relaxed["goal_on_dough"] is True and len(relaxed["goal_moved_m"]) == 2
    assert relaxed["start_shape_iou"] > task["start_shape_iou"]

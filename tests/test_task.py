"""The goal-conditioned task: one action semantics for sim and model, seeded goals, per-env goals and rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dgform.core.errors import InputError
from dgform.learn.networks import make_agent
from dgform.learn.config import FeatureNorm
from dgform.task.actions import ActionConfig
from dgform.learn.registry import policy_config
from dgform.learn.rollout import next_handles
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.pin import executed_handle_poses
from dgform.task.goal_distribution import GoalDistribution, goal_seeds, parse_goal
from dgform.task.world import World, goal_graph, goal_graphs


@pytest.fixture(scope="module")
def env(taichi_cpu):
    return DoughEnv(SimConfig.preset("quick"), 3, seed=5)


def test_simulator_executes_exactly_the_shared_executed_poses(env):
    """Commands far beyond the per-step limits, sideways and twisting: the function the model-based
    rollout calls predicts the simulator's handle poses to the last bit."""
    env.reset(seeds=np.arange(3))
    rng = np.random.default_rng(0)
    pin = env.cfg.pin
    for _ in range(8):
        now = env.handle_poses()
        targets = now[..., :3] + rng.normal(0.0, 0.05, (3, 2, 3))
        predicted = executed_handle_poses(now, targets, pin)
        env.step(targets)
        assert np.array_equal(predicted, env.handle_poses())
    # the limits were hit, so the projection did real work
    assert np.abs(predicted[..., :3] - targets).max() > 0.01


def test_imagined_poses_are_the_executed_ones(env):
    env.reset(seeds=np.arange(3))
    a = ActionConfig()
    agent = make_agent(policy_config("dgform"), env.cfg.n_particles, FeatureNorm(), a)
    manip = torch.as_tensor(env.handle_poses())  # float64: the exact state
    action = torch.randn(3, 6, dtype=torch.float64) * 3
    imagined = next_handles(manip, action, agent, env.cfg.pin)
    commanded = manip[..., :3] + action.reshape(3, 2, 3) * manip.new_tensor([a.step_xy_m, a.step_xy_m, a.step_z_m])
    env.step(commanded.numpy())
    assert torch.equal(imagined, torch.as_tensor(env.handle_poses()))


def test_goal_sampler_is_seeded_split_and_fits_the_board():
    dist = GoalDistribution()
    cfg = SimConfig.preset("quick")
    train, again = dist.sample_split("train", 40), dist.sample_split("train", 40)
    assert train == again
    assert set(goal_seeds("train", 1000).tolist()).isdisjoint(goal_seeds("test", 1000).tolist())
    test = dist.sample_split("test", 40)
    assert not set(train) & set(test)
    assert {g.kind for g in train} == {"disc", "ellipse"}
    for shape in train + test:
        dist.check(shape)
        assert math.hypot(*shape.centre) + max(shape.radii) <= dist.max_reach_m < cfg.domain_half_m
        goal = Goal.from_shape(shape, cfg)
        area = math.pi * shape.radii[0] * shape.radii[1]
        assert area * shape.height(goal.volume_m3) == pytest.approx(cfg.scene.volume_m3)
        assert goal.grid_mass.sum() == pytest.approx(cfg.material.density * cfg.scene.volume_m3, rel=1e-6)


def test_an_episodes_goals_made_together_are_each_goals_own():
    """World makes an episode's new goals as one batch: the same targets and graphs as one by one."""
    cfg = SimConfig.preset("quick")
    shapes = GoalDistribution().sample_split("train", 3)
    for (goal, graph), shape in zip(goal_graphs(shapes, cfg), shapes):
        alone, alone_graph = goal_graph(shape, cfg)
        np.testing.assert_array_equal(graph, alone_graph)
        np.testing.assert_array_equal(goal.particles, alone.particles)
    with pytest.raises(InputError, match="goal: disc: the goal shape's graph could not be extracted"):
        goal_graphs([shapes[0], GoalShape("disc", radii=(0.01, 0.01))], cfg)


def test_goal_specs_parse_and_bad_ones_name_the_option():
    assert parse_goal("disc:0.22") == GoalShape("disc", radii=(0.22, 0.22))
    e = parse_goal("ellipse:0.28:0.18:90:0.02:-0.01")
    assert e.radii == (0.28, 0.18) and e.centre == (0.02, -0.01) and e.yaw == pytest.approx(math.pi / 2)
    for bad in ("disc", "disc:x", "square:0.2", "ellipse:0.3:0.2", "disc:nan", "disc:0.2:0.1"):
        with pytest.raises(InputError, match="--goal"):
            parse_goal(bad)
    with pytest.raises(InputError, match="trained range"):
        GoalDistribution().check(parse_goal("disc:0.1"))
    with pytest.raises(InputError, match="reach"):
        GoalDistribution().check(parse_goal("disc:0.25:0.2:0.0"))


def test_each_env_is_scored_against_its_own_goal(env):
    env.reset(seeds=np.zeros(3, np.int64))  # the same dough three times
    shapes = [GoalShape("disc", radii=(0.2, 0.2)), GoalShape("disc", radii=(0.26, 0.26)),
              GoalShape("disc", radii=(0.2, 0.2))]
    world = World(env, shapes, "hetero")
    with pytest.raises(InputError, match="World: cameras: need one camera per env"):
        World(env, shapes, "hetero", cameras=world.cameras[:2])
    m = world.metrics()
    assert m["loss"][0] == pytest.approx(m["loss"][2]) and m["loss"][0] != pytest.approx(m["loss"][1])
    assert world.goal_obj[1, 1:, 0].abs().max() > world.goal_obj[0, 1:, 0].abs().max()  # the wider goal's graph
    start = m["loss"].copy()
    total = np.zeros(3)
    for _ in range(6):
        h = env.handle_poses()[..., :3]
        h[..., 2] -= 0.01
        h[..., 1] += 0.02
        r, m = world.step(h)
        total += r
    # per-step improvements telescope to the share of the initial loss removed, in percent
    assert total == pytest.approx(100 * (start - m["loss"]) / start, rel=1e-9, abs=1e-9)


def test_half_rolled_dough_is_seen_with_the_pin_on_it_and_without(env):
    """The pin view takes only what stands high where the pin is for the pin (its pose is known);
    the pin-free view, the dynamics target, takes nothing for it. Both see a dough whose unrolled
    half stands 9 cm above its rolled half, with its own height at the nodes on that side."""
    from dgform.graph.abstraction import extract_object_graphs
    from dgform.sim.render.rgbd import render_env
    from dgform.task.world import TASK_GRAPH

    cfg = env.cfg
    rng = np.random.default_rng(0)
    disc = Goal.from_shape(GoalShape("disc", radii=(0.2, 0.2)), cfg).particles
    block = rng.uniform([0.1, -0.15, 0.0], [0.17, 0.15, 0.16], (4 * cfg.n_particles, 3))
    block = block[np.hypot(block[:, 0], block[:, 1]) < 0.19]
    dough = np.concatenate([disc[disc[:, 0] < 0.1], block])
    dough = dough[rng.choice(len(dough), cfg.n_particles, replace=False)]
    env.set_state(np.repeat(dough[None], 3, axis=0))
    # the pin lies along y across the rolled half, a centimetre into it
    env.pin.set(np.arange(3), np.array([[-0.08, 0.0, disc[:, 2].max() + env.pin_radius - 0.01]] * 3),
                np.full(3, math.pi / 2))
    world = World(env, GoalShape("disc", radii=(0.22, 0.22)), "hetero")
    _, _, target, target_ok = world.observe_with_target()
    assert target_ok.all()
    obs, ok = world.observe()  # a pin view of its own: each env has a graph to hold now
    assert ok.all()
    obj = obs.obj.numpy()
    assert obj[:, 1, 2].min() > 0.12 and obj[:, 5, 2].max() < 0.1  # node 1 (+x) unrolled, node 5 rolled
    np.testing.assert_allclose(obj[:, 1:, 2], target[:, 1:, 2], atol=0.015)
    # without the pin's pose the unrolled half is taken for the pin, and the graphs fail
    both = render_env(env, world.cameras, pin="both")
    assert not extract_object_graphs(both.with_pin.rgb, both.with_pin.depth, world.cameras, TASK_GRAPH)[1].any()


def test_the_pin_lying_on_a_domed_dough_is_the_pin_not_dough(taichi_cpu):
    """At a horizon's start the pin lies across the dough. On a domed dough its flat top outnumbers
    the dough's own heights, so the dough's top is no guide to what stands high: the pin is what
    stands over the dough it lies on. The observation (pin in view, its pose known) then gives nearly
    the dough's own graph (pin-free), not one stretched along the pin to its ends and raised to its top."""
    from dgform.sim.config import SceneConfig
    from dgform.sim.initial_dough import scene_seeds
    from dgform.task.world import cameras_for

    B = 8
    sim = SimConfig.preset("quick").replace(scene=SceneConfig.random())
    goals = GoalDistribution().sample_split("test", B)
    world = World(DoughEnv(sim, B, seed=0), goals, "hetero", occlusion=True)
    world.reset(scene_seeds("test", B), cameras_for(B, True, np.random.default_rng(0)), goals)
    obs, ok, dough, dough_ok = world.observe_with_target()
    assert ok.all() and dough_ok.all()
    seen = obs.obj.numpy()
    xy = np.linalg.norm(seen[..., :2] - dough[..., :2], axis=-1)
    assert xy.max() < 0.02  # before: 4-5 cm at the two nodes along the pin in half the scenes
    assert np.abs(seen[..., 2] - dough[..., 2]).mean() < 0.008  # before: 17 mm (the pin's top read as the dough's)


def test_bench_observation_measures_the_pin_view_against_the_pin_free_graph(taichi_cpu, capsys):
    """``dgform bench observation``: while the scripted stroke rolls, how often the pin view fails and
    how far its nodes lie from the pin-free graph's. Before the pin was told from the dough it lies on,
    these 8 scenes gave 95th percentiles of 40 mm (x-y) and 66 mm (height)."""
    import json

    from dgform.cli.main import main

    assert main(["bench", "observation", "--scenes", "8", "--horizons", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["frames"] == 8 * 25 and 0 <= data["failed_fraction"] < 0.1
    assert 0 < data["node_xy_mean_mm"] <= data["node_xy_p95_mm"] < 25
    assert 0 < data["node_height_mean_mm"] <= data["node_height_p95_mm"] < 30
    assert main(["bench", "observation", "--scenes", "0"]) == 2
    assert "--scenes" in capsys.readouterr().err


def test_with_its_pose_known_the_pin_may_border_more_of_the_outline(env):
    """A pin lying across a small dough near its far edge borders 31% of the outline. Without its
    pose that is more than a quarter and the graph fails (the pin could hide anything); with it only
    the pin's footprint is excluded, and the graph holds, within 2 cm of the pin-free one."""
    from dgform.core.camera import capsule_mask
    from dgform.graph.abstraction import extract_object_graphs
    from dgform.sim.render.rgbd import render_env
    from dgform.task.world import TASK_GRAPH, UNOCCLUDED_GRAPH

    dough = Goal.from_shape(GoalShape("disc", radii=(0.16, 0.16)), env.cfg).particles
    env.set_state(np.repeat(dough[None], 3, axis=0))
    env.pin.set(np.arange(3), np.array([[0.0, 0.11, dough[:, 2].max() + env.pin_radius - 0.005]] * 3), np.zeros(3))
    world = World(env, GoalShape("disc", radii=(0.22, 0.22)), "hetero")
    both = render_env(env, world.cameras, pin="both")
    rgb, depth = both.with_pin.rgb, both.with_pin.depth
    occluders = np.stack([capsule_mask(c, e, env.pin_radius) for c, e in zip(world.cameras, env.handle_poses()[:, :, :3])])
    _, ok, graphs = extract_object_graphs(rgb, depth, world.cameras, TASK_GRAPH)
    assert not ok.any() and all("occluded: 3" in g.reason for g in graphs)
    seen, ok, _ = extract_object_graphs(rgb, depth, world.cameras, TASK_GRAPH, occluders=occluders)
    dough_graph, dough_ok, _ = extract_object_graphs(both.no_pin.rgb, both.no_pin.depth, world.cameras, UNOCCLUDED_GRAPH)
    assert ok.all() and dough_ok.all()
    assert np.abs(seen[..., :2] - dough_graph[..., :2]).max() < 0.02

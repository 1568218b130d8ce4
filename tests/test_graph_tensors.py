"""The batched graph type (``Obs``), its fixed adjacency, and dynamic graph sequences."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dgform.core.errors import InputError
from dgform.graph.abstraction import EDGES_OO, extract_object_graphs
from dgform.graph.dynamic import DynamicGraph
from dgform.graph.batch import Obs, manipulator_adjacency, object_adjacency
from dgform.sim.render.rgbd import render_rgbd, topdown_camera


def frames(T, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(T, 9, 4)), rng.normal(size=(T, 2, 7))


def test_object_adjacency_is_the_papers_graph():
    a = object_adjacency()
    assert a.shape == (9, 9) and torch.equal(a, a.T) and a.diagonal().sum() == 0
    assert a[0, 1:].sum() == 8  # centre to every boundary node
    ring = a[1:, 1:]
    assert torch.all(ring.sum(1) == 2)  # each boundary node: its two ring neighbours
    assert a[1, 2] == 1 and a[1, 8] == 1 and a[1, 5] == 0
    assert int(a.sum()) == 2 * len(EDGES_OO)


def test_manipulators_connect_to_every_object_node():
    a = manipulator_adjacency()
    assert a.shape == (2, 9) and torch.all(a == 1)


def test_obs_slices_stacks_and_moves_every_field_it_has():
    obj, manip = (torch.as_tensor(a, dtype=torch.float32) for a in frames(5))
    goal = torch.ones(5, 9, 4)
    parts = torch.randn(5, 7, 6)
    o = Obs(obj=obj, manip=manip, goal=goal, particles=parts)
    assert len(o) == 5 and len(o[1:3]) == 2 and torch.equal(o[3].manip, manip[3])
    assert torch.equal(o[[0, 4]].particles, parts[[0, 4]]) and o[1:3].rgbd is None
    both = Obs.stack([o[:2], o[2:]])  # time-major concatenation
    for name in ("obj", "manip", "goal", "particles"):
        assert torch.equal(getattr(both, name), getattr(o, name))
    assert both.rgbd is None and both.goal_rgbd is None
    moved = o.with_graph(obj + 1, manip)
    assert torch.equal(moved.obj, obj + 1) and moved.goal is goal and moved.particles is parts
    assert o.to("cpu").obj.device.type == "cpu"


def test_batch_of_sim_frames_becomes_one_tensor():
    rng = np.random.default_rng(0)
    r = 0.18 * np.sqrt(rng.uniform(0, 1, (4, 5000)))
    a = rng.uniform(0, 2 * np.pi, (4, 5000))
    parts = np.stack([r * np.cos(a), 0.8 * r * np.sin(a), rng.uniform(0, 0.04, (4, 5000))], axis=-1)
    parts[3] += [0.5, 0.0, 0.0]  # off the image: that frame must fail, not poison the batch
    cams = [topdown_camera(rng=rng) for _ in range(4)]
    f = render_rgbd(parts, cams)
    feats, ok, graphs = extract_object_graphs(f.rgb, f.depth, f.camera)
    assert feats.shape == (4, 9, 4) and ok.tolist() == [True, True, True, False]
    assert np.all(np.isfinite(feats))
    g = DynamicGraph(np.arange(4) * 0.1, feats, np.zeros((4, 2, 7)), ok, goal=feats[0]).batch()
    assert g.obj.shape == g.goal.shape == (4, 9, 4) and g.manip.shape == (4, 2, 7)
    np.testing.assert_allclose(g.obj[0].numpy(), graphs[0].features, rtol=1e-6)


def test_dynamic_graph_time_access_slicing_and_round_trip():
    obj, manip = frames(6)
    times = np.array([0.0, 0.1, 0.2, 0.2, 0.5, 0.9])
    ok = np.array([1, 1, 0, 1, 1, 1], bool)
    dg = DynamicGraph(times, obj, manip, ok, goal=np.zeros((9, 4)))
    assert len(dg) == 6 and dg.duration == pytest.approx(0.9)
    f = dg.at(0.45)
    assert f.time == pytest.approx(0.2) and np.allclose(f.obj, obj[3]) and f.ok
    assert dg.at(-1.0).time == 0.0 and dg.at(10.0).time == pytest.approx(0.9)
    part = dg[1:4]
    assert len(part) == 3 and np.allclose(part.times, times[1:4]) and part.goal is not None
    assert len(dg.between(0.1, 0.5)) == 4
    longer = dg.append(1.0, obj[0], manip[0], True)
    assert len(longer) == 7 and len(dg) == 6
    back = DynamicGraph.from_dict({k: v.copy() for k, v in dg.to_dict().items()})
    for k in ("times", "obj", "manip", "ok", "goal"):
        np.testing.assert_array_equal(getattr(back, k), getattr(dg, k))
    b = dg.batch()
    assert b.obj.shape == b.goal.shape == (6, 9, 4) and b.manip.shape == (6, 2, 7) and b.obj.dtype == torch.float32
    np.testing.assert_allclose(b.obj.numpy(), obj, rtol=1e-6)
    np.testing.assert_allclose(b.manip[2].numpy(), manip[2], rtol=1e-6)
    assert torch.all(b.goal == 0) and b.particles is None and b.rgbd is None
    towards = dg[2:4].batch(goal=np.ones((9, 4)))  # another goal (imitation relabels with the final shape)
    assert len(towards) == 2 and torch.all(towards.goal == 1) and torch.equal(towards.obj, b.obj[2:4])
    with pytest.raises(ValueError):
        DynamicGraph(times, obj, manip, ok).batch()  # no goal to condition on
    with pytest.raises(InputError):
        DynamicGraph(times[::-1], obj, manip, ok)


def test_dynamic_graph_npz_round_trip(tmp_path):
    from dgform.core import atomic

    obj, manip = frames(3)
    dg = DynamicGraph([0.0, 0.5, 1.0], obj, manip, [True, False, True])
    path = atomic.save_npz(tmp_path / "g.npz", **dg.to_dict())
    with np.load(path) as z:
        back = DynamicGraph.from_dict(z, source=str(path))
    assert back.goal is None and back.ok.tolist() == [True, False, True]


@pytest.mark.parametrize("bad, where", [
    ({"times": [0.0], "obj": np.zeros((1, 9, 4)), "manip": np.zeros((1, 2, 7))}, "ok"),
    ({"times": [0.0, 1.0], "obj": np.zeros((1, 9, 4)), "manip": np.zeros((2, 2, 7)), "ok": [1, 1]}, "obj"),
    ({"times": [1.0, 0.0], "obj": np.zeros((2, 9, 4)), "manip": np.zeros((2, 2, 7)), "ok": [1, 1]}, "times"),
    ({"times": [0.0], "obj": np.full((1, 9, 4), np.nan), "manip": np.zeros((1, 2, 7)), "ok": [1]}, "obj"),
])
def test_dynamic_graph_rejects_malformed_data(bad, where):
    with pytest.raises(InputError) as e:
        DynamicGraph.from_dict(bad, source="demo.npz")
    assert e.value.where == where and "demo.npz" in str(e.value)

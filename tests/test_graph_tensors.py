"""Batched heterogeneous / homogeneous graph tensors and dynamic graph sequences."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dgform.errors import InputError
from dgform.graph.abstraction import EDGES_OO, extract_object_graphs
from dgform.graph.dynamic import DynamicGraph
from dgform.graph.hetero import HeteroGraph, object_adjacency
from dgform.sim.render import render_rgbd, topdown_camera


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


def test_hetero_build_stack_slice_and_homogeneous():
    obj, manip = frames(5)
    goal = np.ones((9, 4))
    g = HeteroGraph.build(obj, manip, goal[None])
    assert g.obj.shape == (5, 9, 4) and g.manip.shape == (5, 2, 7) and g.goal.shape == (5, 9, 4)
    assert g.obj.dtype == torch.float32
    assert g.adj_mo.shape == (2, 9) and g.adj_om.shape == (9, 2) and torch.all(g.adj_mo == 1)
    np.testing.assert_allclose(g.obj.numpy(), obj, rtol=1e-6)
    both = HeteroGraph.stack([g[:2], g[2:]])
    assert torch.equal(both.obj, g.obj) and torch.equal(both.goal, g.goal)
    assert len(g[3]) == 1 and torch.equal(g[3].manip[0], g.manip[3])
    single = HeteroGraph(obj[0], manip[0])
    assert single.batch_size == 1 and single.goal is None
    homo = g.homogeneous()
    assert homo.x is g.obj and torch.equal(homo.adj, g.adj_oo) and homo.goal is g.goal
    assert g.edge_index("oo").shape == (2, 32) and g.edge_index("mo").shape == (2, 18)
    assert g.to("cpu").obj.device.type == "cpu"
    with pytest.raises(ValueError):
        HeteroGraph.build(obj, manip[:3])
    with pytest.raises(ValueError):
        HeteroGraph.build(obj[:, :8], manip)
    with pytest.raises(ValueError):
        HeteroGraph.stack([g, HeteroGraph.build(obj, manip)])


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
    g = HeteroGraph.build(feats, np.zeros((4, 2, 7)))
    assert g.obj.shape == (4, 9, 4)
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
    h = dg.hetero()
    assert h.obj.shape == (6, 9, 4) and h.goal.shape == (6, 9, 4)
    with pytest.raises(ValueError):
        DynamicGraph(times[::-1], obj, manip, ok)


def test_dynamic_graph_npz_round_trip(tmp_path):
    from dgform import atomic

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

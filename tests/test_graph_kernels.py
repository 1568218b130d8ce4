"""Graph extraction in Taichi kernels (``dgform.graph.kernels``) against the OpenCV/NumPy reference
(``abstraction.extract_object_graphs``): the same frames pass and fail, with the same reasons; the
nodes agree within 0.1 px and the masks pixel for pixel, on rendered sim frames (goals, rolled
dough, jittered cameras, the pin on and off the dough, the simulator's own envs) and on failing ones."""

import numpy as np
import pytest

from dgform.core.camera import capsule_mask
from dgform.core.errors import InputError
from dgform.graph.abstraction import extract_object_graphs
from dgform.graph.config import TOPDOWN_METERS_PER_PIXEL, GraphConfig
from dgform.graph.kernels import covered, extract_object_graphs_kernel
from dgform.sim.config import SimConfig
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.render.config import CameraConfig, HeadCameraConfig
from dgform.sim.render.rgbd import head_camera, render_rgbd, topdown_camera
from dgform.task.world import TASK_GRAPH, UNOCCLUDED_GRAPH

PX_TOL = 0.1
MPP = TOPDOWN_METERS_PER_PIXEL


def rolled(rng, n=10_000, scale=1.0, offset=(0.0, 0.0)):
    """The bench's flattened, slightly elliptical dough (``dgform bench graph``)."""
    r = np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([scale * 0.2 * r * np.cos(a) + 0.01 + offset[0],
                            scale * 0.15 * r * np.sin(a) - 0.02 + offset[1], rng.uniform(0, 0.04, n)])


def half_rolled():
    """tests/test_graph_sim.py's disc rolled on one side only, and the pin lying across it."""
    disc = Goal.from_shape(GoalShape(kind="disc", centre=(0.0, 0.0), radii=(0.2, 0.2)), SimConfig.preset("paper")).particles
    rng = np.random.default_rng(0)
    block = rng.uniform([0.06, -0.15, 0.0], [0.17, 0.15, 0.16], (6000, 3))
    block = block[np.hypot(block[:, 0], block[:, 1]) < 0.19]
    top = disc[:, 2].max()
    return (np.concatenate([disc[disc[:, 0] < 0.06], block]),
            np.array([[-0.02, -0.24, top + 0.03], [0.0, 0.24, top + 0.03]]))


def compare(rgb, depth, cams, cfg, occluders=None):
    """Both paths on the same frames; asserts the agreement and returns (max node pixel difference,
    max height difference, the reference's graphs)."""
    fa, oka, ga = extract_object_graphs(rgb, depth, cams, cfg, occluders=occluders)
    fb, okb, gb = extract_object_graphs_kernel(rgb, depth, cams, cfg, occluders=occluders)
    assert oka.tolist() == okb.tolist()
    assert [g.reason for g in ga] == [g.reason for g in gb]
    assert [g.segmentation for g in ga] == [g.segmentation for g in gb]
    px = h = 0.0
    for a, b in zip(ga, gb):
        assert (a.mask is None) == (b.mask is None)
        if a.mask is not None:
            assert np.array_equal(a.mask, b.mask)
        if a.ok:
            px = max(px, float(np.abs(a.pixels - b.pixels).max()))
            h = max(h, float(np.abs(a.features[:, 2:] - b.features[:, 2:]).max()))
            assert np.abs(a.nodes[:, :2] - b.nodes[:, :2]).max() < PX_TOL * MPP * 1.2  # jittered cameras: +-10 cm
            assert a.area_m2 == pytest.approx(b.area_m2, rel=1e-6)
            assert a.centre_px == pytest.approx(b.centre_px, abs=PX_TOL)
    assert px <= PX_TOL, px
    assert h <= 1e-3, h
    np.testing.assert_allclose(fa[~oka], fb[~okb])
    assert fb.dtype == np.float32 and fb.shape == fa.shape
    return px, h, ga


@pytest.mark.parametrize("cfg", [GraphConfig(), TASK_GRAPH, UNOCCLUDED_GRAPH], ids=["best", "task", "unoccluded"])
def test_rolled_dough_from_jittered_cameras(taichi_cpu, cfg):
    rng = np.random.default_rng(0)
    cams = [topdown_camera(rng=rng) for _ in range(16)]
    P = np.stack([rolled(rng, scale=s) for s in np.linspace(0.6, 1.2, 16)])
    f = render_rgbd(P, cams)
    _, _, graphs = compare(f.rgb, f.depth, cams, cfg)
    assert all(g.ok for g in graphs)


@pytest.mark.parametrize("shape", [GoalShape("disc", radii=(0.22, 0.22)),
                                   GoalShape("ellipse", centre=(0.03, -0.02), radii=(0.25, 0.15), yaw=0.5),
                                   GoalShape("disc", centre=(-0.05, 0.04), radii=(0.12, 0.12))],
                         ids=["disc", "ellipse", "small-disc"])
def test_goal_shapes(taichi_cpu, shape):
    goal = Goal.from_shape(shape, SimConfig.preset("quick"))
    rng = np.random.default_rng(3)
    cams = [topdown_camera()] + [topdown_camera(rng=rng) for _ in range(3)]
    f = render_rgbd(np.repeat(goal.particles[None], len(cams), axis=0), cams)
    _, _, graphs = compare(f.rgb, f.depth, cams, UNOCCLUDED_GRAPH)
    assert all(g.ok for g in graphs)


def test_the_pin_on_and_off_the_dough(taichi_cpu):
    """With its pose known the pin lying across the half-rolled dough leaves the graph; without it the
    high half counts as the pin and the outline is occluded; lifted clear of the dough it changes
    nothing. The same frames pass and fail on both paths, for the same reasons."""
    particles, ends = half_rolled()
    rng = np.random.default_rng(1)
    cams = [topdown_camera(), topdown_camera(rng=rng), topdown_camera(rng=rng)]
    P = np.repeat(particles[None], 3, axis=0)
    pins = np.repeat(ends[None], 3, axis=0)
    on = render_rgbd(P, cams, pin_ends=pins, pin_radius=0.03)
    occ = np.stack([capsule_mask(c, e, 0.03) for c, e in zip(cams, pins)])
    _, _, posed = compare(on.rgb, on.depth, cams, TASK_GRAPH, occluders=occ)
    assert all(g.ok for g in posed)
    _, _, blind = compare(on.rgb, on.depth, cams, TASK_GRAPH)
    assert not any(g.ok for g in blind) and all("occluded" in g.reason for g in blind)
    lifted = render_rgbd(P, cams, pin_ends=pins + [0.0, 0.3, 0.1], pin_radius=0.03)
    compare(lifted.rgb, lifted.depth, cams, UNOCCLUDED_GRAPH)
    compare(lifted.rgb, lifted.depth, cams, TASK_GRAPH,
            occluders=np.stack([capsule_mask(c, e, 0.03) for c, e in zip(cams, pins + [0.0, 0.3, 0.1])]))


def test_failing_frames_fail_alike(taichi_cpu):
    """An empty board, a dough over the image border, a few crumbs, a crescent (its centre off
    the dough) and a dough beside them: each fails or passes on both paths, with the same reason."""
    rng = np.random.default_rng(2)
    n = 8000
    ring_r = np.sqrt(rng.uniform(0.14 ** 2, 0.2 ** 2, n))
    ring_a = rng.uniform(0.8, 2 * np.pi - 0.8, n)  # a C: its centroid lies in its bay
    crumbs = np.full((n, 3), [5.0, 5.0, 0.01])
    crumbs[:40] = rng.uniform([0.0, 0.0, 0.0], [0.02, 0.02, 0.01], (40, 3))
    scenes = [np.full((n, 3), [5.0, 5.0, 0.01]),  # nothing on the board in view
              rolled(rng, n, offset=(0.4, 0.0)),  # over the image border
              crumbs,
              np.column_stack([ring_r * np.cos(ring_a), ring_r * np.sin(ring_a), rng.uniform(0, 0.03, n)]),
              rolled(rng, n)]
    cams = [topdown_camera()] * len(scenes)
    f = render_rgbd(np.stack(scenes), cams)
    _, _, graphs = compare(f.rgb, f.depth, cams, TASK_GRAPH)
    assert [g.ok for g in graphs] == [False, False, False, False, True]
    assert "no region above the board plane" in graphs[0].reason
    assert "touches the image border" in graphs[1].reason
    assert graphs[2].reason.startswith("no ")
    assert "centre lies outside" in graphs[3].reason


def test_frames_of_the_simulators_envs(taichi_cpu):
    """The task's own frames: quick envs rolled by the scripted expert, seen with the pin (its pose
    known, as ``World._extract`` passes it) and without; and the small dough whose outline the pin
    borders by a third (tests/test_task.py), which fails without the pin's pose."""
    from dgform.sim.env import DoughEnv
    from dgform.sim.render.rgbd import render_env
    from dgform.sim.scripted import scripted_rolling_targets

    env = DoughEnv(SimConfig.preset("quick"), 3, seed=5)
    rng = np.random.default_rng(4)
    cams = [topdown_camera(), topdown_camera(rng=rng), topdown_camera(rng=rng)]
    for step in range(10):
        env.step(scripted_rolling_targets(env.handle_poses(), step, env.pin_radius))
        if step % 3 == 2:
            both = render_env(env, cams, pin="both")
            occ = np.stack([capsule_mask(c, e, env.pin_radius) for c, e in zip(cams, env.handle_poses()[:, :, :3])])
            compare(both.with_pin.rgb, both.with_pin.depth, cams, TASK_GRAPH, occluders=occ)
            compare(both.no_pin.rgb, both.no_pin.depth, cams, UNOCCLUDED_GRAPH)
    dough = Goal.from_shape(GoalShape("disc", radii=(0.16, 0.16)), env.cfg).particles
    env.set_state(np.repeat(dough[None], 3, axis=0))
    env.pin.set(np.arange(3), np.array([[0.0, 0.11, dough[:, 2].max() + env.pin_radius - 0.005]] * 3), np.zeros(3))
    both = render_env(env, cams, pin="both")
    occ = np.stack([capsule_mask(c, e, env.pin_radius) for c, e in zip(cams, env.handle_poses()[:, :, :3])])
    _, _, blind = compare(both.with_pin.rgb, both.with_pin.depth, cams, TASK_GRAPH)
    assert not any(g.ok for g in blind) and all("occluded" in g.reason for g in blind)
    _, _, posed = compare(both.with_pin.rgb, both.with_pin.depth, cams, TASK_GRAPH, occluders=occ)
    assert all(g.ok for g in posed)


def test_frames_the_kernels_do_not_cover_go_to_the_reference(taichi_cpu):
    """720p head-camera frames (the reference's coarse pass), frames without a camera and colour
    modes are the reference's: the same graphs, bit for bit."""
    rng = np.random.default_rng(5)
    P = rolled(rng)
    head = head_camera(HeadCameraConfig(width=1280, height=720))
    assert not covered((720, 1280, 3), head, TASK_GRAPH) and covered((128, 128, 3), topdown_camera(), TASK_GRAPH)
    assert not covered((128, 128, 3), None, TASK_GRAPH) and not covered((128, 128, 3), topdown_camera(), GraphConfig(mode="auto"))
    f = render_rgbd(P[None], [head])
    fa, _, ga = extract_object_graphs(f.rgb, f.depth, [head], TASK_GRAPH)
    fb, _, gb = extract_object_graphs_kernel(f.rgb, f.depth, [head], TASK_GRAPH)
    assert ga[0].ok and np.array_equal(fa, fb) and np.array_equal(ga[0].mask, gb[0].mask)
    t = render_rgbd(P[None], [topdown_camera()])
    for cams, cfg in (([None], GraphConfig()), ([topdown_camera()], GraphConfig(mode="hsv"))):
        fa, _, _ = extract_object_graphs(t.rgb, t.depth, cams, cfg)
        fb, _, _ = extract_object_graphs_kernel(t.rgb, t.depth, cams, cfg)
        assert np.array_equal(fa, fb)


def test_taichi_ndarrays_in_and_batches_of_any_size(taichi_cpu):
    import taichi as ti

    rng = np.random.default_rng(6)
    cams = [topdown_camera(rng=rng) for _ in range(5)]
    f = render_rgbd(np.stack([rolled(rng) for _ in cams]), cams)
    rgb = ti.ndarray(ti.u8, f.rgb.shape)
    rgb.from_numpy(f.rgb)
    depth = ti.ndarray(ti.f32, f.depth.shape)
    depth.from_numpy(f.depth)
    fa, oka, _ = extract_object_graphs_kernel(f.rgb, f.depth, cams, TASK_GRAPH)
    fb, okb, _ = extract_object_graphs_kernel(rgb, depth, cams, TASK_GRAPH)
    assert oka.all() and np.array_equal(fa, fb)
    _, _, first = extract_object_graphs_kernel(f.rgb, f.depth, cams, TASK_GRAPH)
    masks = [g.mask.copy() for g in first]
    extract_object_graphs_kernel(f.rgb[::-1].copy(), f.depth[::-1].copy(), cams[::-1], TASK_GRAPH)
    assert all(np.array_equal(g.mask, m) for g, m in zip(first, masks))  # the next batch leaves them alone
    one, ok1, _ = extract_object_graphs_kernel(f.rgb[2:3], f.depth[2:3], cams[2:3], TASK_GRAPH)  # another batch shape
    assert ok1.all() and np.array_equal(one[0], fa[2])
    none = extract_object_graphs_kernel(f.rgb[:0], f.depth[:0], [], TASK_GRAPH)
    assert none[0].shape == (0, 9, 4) and none[1].shape == (0,)


def test_malformed_frames_are_input_errors_naming_the_frame(taichi_cpu):
    f = render_rgbd(rolled(np.random.default_rng(7))[None], [topdown_camera()])
    rgb = np.repeat(f.rgb, 2, axis=0)
    depth = np.repeat(f.depth, 2, axis=0)
    cams = [topdown_camera()] * 2
    with pytest.raises(InputError, match="frame 1"):
        extract_object_graphs_kernel(rgb, depth, [cams[0], topdown_camera(CameraConfig(width=64, height=64))],
                                     TASK_GRAPH)
    with pytest.raises(InputError, match="batch"):
        extract_object_graphs_kernel(rgb, depth, cams[:1], TASK_GRAPH)
    with pytest.raises(InputError, match="occluders"):
        extract_object_graphs_kernel(rgb, depth, cams, TASK_GRAPH, occluders=np.zeros((2, 128, 128), np.uint8))


def test_bench_graph_reports_the_kernels_beside_the_reference(taichi_cpu):
    from dgform.cli.bench.graph import BenchGraph

    data = BenchGraph(repeats=1).run().data
    assert data["ms_per_batch64_kernel"] > 0 and data["cpu_ms_per_batch64_kernel"] > 0
    assert data["batch64_kernel_ok"] == data["batch64_ok"] == 64 and data["batch64_kernel_same_pass_fail"]
    assert data["batch64_kernel_max_node_px_difference"] <= PX_TOL


def test_the_task_uses_the_kernels_on_the_cpu_when_switched_on(taichi_cpu, monkeypatch):
    import dgform.graph.kernels as kernels

    calls = []
    monkeypatch.setattr(kernels, "extract_object_graphs_kernel", lambda *a, **k: calls.append("kernel"))
    monkeypatch.setattr(kernels.ref, "extract_object_graphs", lambda *a, **k: calls.append("reference"))
    kernels.extract_for_task(None, None, None, TASK_GRAPH)  # off by default
    monkeypatch.setattr(kernels, "USE_IN_TASK", True)
    kernels.extract_for_task(None, None, None, TASK_GRAPH)
    assert calls == ["reference", "kernel"]

"""Sim round trip: the graph of a simulated dough is the same seen from the sim's top-down camera
and from a tilted perspective (head) camera, in the board frame, to within one sim grid cell.

That agreement is what lets a policy trained on top-down sim frames act on the real head camera.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dgform.graph.abstraction import extract_object_graph
from dgform.sim.config import SimConfig
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.render.config import CameraConfig, HeadCameraConfig
from dgform.sim.render.rgbd import head_camera, render_rgbd, topdown_camera

CAMERAS = {
    "topdown-jittered": topdown_camera(rng=np.random.default_rng(1)),
    "head": head_camera(),
    "head-side": head_camera(HeadCameraConfig(eye=(0.3, -0.6, 0.7))),
}


def graph(particles, camera, pin_ends=None, pin_radius=0.03):
    frame = render_rgbd(particles, camera, pin_ends=pin_ends, pin_radius=pin_radius)
    g = extract_object_graph(frame.rgb, frame.depth, camera)
    assert g.ok, g.reason
    return g


def cell_m(cfg: SimConfig) -> float:
    return cfg.dx * cfg.m_per_unit


@pytest.mark.parametrize("shape", [GoalShape(kind="disc", centre=(0.0, 0.0), radii=(0.22, 0.22)),
                                   GoalShape(kind="ellipse", centre=(0.03, -0.02), radii=(0.25, 0.15), yaw=0.5)],
                         ids=["disc", "ellipse"])
def test_goal_graph_agrees_across_cameras(shape):
    cfg = SimConfig.preset("paper")
    goal = Goal.from_shape(shape, cfg)
    ref = graph(goal.particles, topdown_camera())
    # the top-down graph itself matches the goal's analytic outline (radius + the splat radius)
    a, b = shape.radii
    rel = ref.nodes[1:, :2] - np.asarray(shape.centre)
    c, s = np.cos(shape.yaw), np.sin(shape.yaw)
    local = rel @ np.array([[c, -s], [s, c]])
    radial = np.hypot(local[:, 0] / a, local[:, 1] / b)
    assert np.all(np.abs(radial - 1) < 0.06), radial
    assert np.abs(ref.nodes[0, :2] - shape.centre).max() < cell_m(cfg) / 2
    assert ref.nodes[0, 2] == pytest.approx(shape.height(cfg.scene.volume_m3), abs=cell_m(cfg))
    for name in ("topdown-jittered", "head"):
        g = graph(goal.particles, CAMERAS[name])
        err = np.abs(g.nodes[:, :2] - ref.nodes[:, :2]).max()
        assert err < cell_m(cfg), (name, err)


@pytest.mark.slow
def test_rolled_dough_graph_agrees_across_cameras(taichi_cpu):
    from dgform.sim.env import DoughEnv
    from dgform.sim.scripted import scripted_rolling_targets

    cfg = SimConfig.preset("quick")
    env = DoughEnv(cfg, n_envs=1, seed=0)
    before = graph(env.particles()[0], topdown_camera())
    for step in range(12):
        env.step(scripted_rolling_targets(env.handle_poses(), step, env.pin_radius))
    dough = env.particles()[0]
    ref = graph(dough, topdown_camera())
    assert ref.area_m2 > before.area_m2 * 1.03  # rolling spreads the dough
    for name, cam in CAMERAS.items():
        g = graph(dough, cam)
        err = np.abs(g.nodes[:, :2] - ref.nodes[:, :2]).max()
        assert err < cell_m(cfg), (name, err)
    # the pin, lifted clear of the dough, is in the image but does not change the graph
    ends = env.handle_poses()[0, :, :3]
    assert np.abs(graph(dough, topdown_camera(), pin_ends=ends + [0.0, 0.3, 0.1]).nodes - ref.nodes).max() < 1e-9
    # the pin where it is, lying across the dough (longer than it): the hidden dough is still dough
    on = graph(dough, topdown_camera(), pin_ends=ends, pin_radius=env.pin_radius)
    assert np.abs(on.nodes[:, :2] - ref.nodes[:, :2]).max() < cell_m(cfg)


def test_topdown_scale_matches_the_documented_meters_per_pixel():
    """Orthographic reading of a flat top-down render at CameraConfig().meters_per_pixel is right
    for dough on the board plane (the default of `dgform graph` without --camera)."""
    rng = np.random.default_rng(0)
    r = 0.15 * np.sqrt(rng.uniform(0, 1, 20000))
    a = rng.uniform(0, 2 * np.pi, 20000)
    flat = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, 0.004, 20000)])
    frame = render_rgbd(flat, topdown_camera())
    ortho = extract_object_graph(frame.rgb, frame.depth, None)
    cam = extract_object_graph(frame.rgb, frame.depth, topdown_camera())
    assert ortho.ok and cam.ok
    assert np.abs(ortho.nodes[:, :2] - cam.nodes[:, :2]).max() < 1.5 * CameraConfig().meters_per_pixel


def test_depth_holes_in_camera_mode_never_reach_the_features():
    cfg = SimConfig.preset("paper")
    goal = Goal.from_shape(GoalShape(kind="disc", centre=(0.0, 0.02), radii=(0.2, 0.2)), cfg)
    cam = CAMERAS["head"]
    frame = render_rgbd(goal.particles, cam)
    clean = extract_object_graph(frame.rgb, frame.depth, cam)
    rng = np.random.default_rng(0)
    holey = frame.depth.copy()
    holes = rng.random(holey.shape) < 0.3
    holey[holes] = rng.choice(np.array([0.0, np.nan, np.inf], np.float32), size=int(holes.sum()))
    for u, v in np.rint(clean.pixels).astype(int):
        holey[v - 1:v + 2, u - 1:u + 2] = np.nan  # every node pixel and its neighbours
    g = extract_object_graph(frame.rgb, holey, cam)
    assert g.ok and np.all(np.isfinite(g.features))
    assert np.abs(g.nodes[:, :2] - clean.nodes[:, :2]).max() < cell_m(cfg) / 2
    assert np.abs(g.features[:, 3] - clean.features[:, 3]).max() < 0.02
    blind = extract_object_graph(frame.rgb, np.full_like(frame.depth, np.nan), cam)
    assert blind.ok and np.all(np.isfinite(blind.features))
    np.testing.assert_allclose(blind.nodes[:, 2], 0.0, atol=1e-6)  # no depth at all: the board plane


@pytest.mark.parametrize("camera", ["topdown", "head"])
def test_pin_on_the_dough_interior_changes_nothing(camera):
    cfg = SimConfig.preset("paper")
    shape = GoalShape(kind="ellipse", centre=(0.0, 0.0), radii=(0.24, 0.18), yaw=0.2)
    goal = Goal.from_shape(shape, cfg)
    cam = topdown_camera() if camera == "topdown" else CAMERAS["head"]
    top = shape.height(cfg.scene.volume_m3)
    ends = np.array([[-0.1, 0.0, top + 0.04], [0.1, 0.02, top + 0.04]])  # a short bar lying on the dough
    clean = graph(goal.particles, cam)
    g = graph(goal.particles, cam, pin_ends=ends)
    assert np.abs(g.nodes[:, :2] - clean.nodes[:, :2]).max() < cell_m(cfg) / 4
    assert g.nodes[0, 2] == pytest.approx(clean.nodes[0, 2], abs=0.01)  # the dough's height, not the pin's


def test_flying_pixels_do_not_distort_the_graph():
    """Real depth has outliers at edges (mixed pixels) and glitches far away: they must neither
    stretch the board-plane grid nor grow spurs on the outline."""
    cfg = SimConfig.preset("paper")
    goal = Goal.from_shape(GoalShape(kind="disc", centre=(0.02, 0.0), radii=(0.2, 0.2)), cfg)
    cam = CAMERAS["head"]
    frame = render_rgbd(goal.particles, cam)
    clean = extract_object_graph(frame.rgb, frame.depth, cam)
    rng = np.random.default_rng(1)
    dough = clean.mask & np.isfinite(frame.depth)
    v, u = np.nonzero(dough)
    pick = rng.choice(len(v), 40, replace=False)
    noisy = frame.depth.copy()
    noisy[v[pick[:20]], u[pick[:20]]] = 25.0  # glitches far behind the board
    noisy[v[pick[20:]], u[pick[20:]]] *= rng.uniform(1.02, 1.15, 20)  # mixed-depth pixels
    g = extract_object_graph(frame.rgb, noisy, cam)
    assert g.ok and np.all(np.isfinite(g.features))
    assert np.abs(g.nodes[:, :2] - clean.nodes[:, :2]).max() < cell_m(cfg) / 2


@pytest.mark.parametrize("camera", ["topdown", "head"])
def test_auto_colour_mode_finds_the_same_dough(camera):
    """Auto mode learns the background from the frame (a table border, then the board inside it)."""
    from dgform.graph.abstraction import GraphConfig

    cfg = SimConfig.preset("paper")
    goal = Goal.from_shape(GoalShape(kind="ellipse", centre=(0.02, 0.01), radii=(0.22, 0.16), yaw=-0.4), cfg)
    cam = topdown_camera() if camera == "topdown" else CAMERAS["head"]
    frame = render_rgbd(goal.particles, cam)
    hsv = extract_object_graph(frame.rgb, frame.depth, cam, GraphConfig(mode="hsv"))
    auto = extract_object_graph(frame.rgb, frame.depth, cam, GraphConfig(mode="auto"))
    assert hsv.ok and auto.ok, auto.reason
    assert np.abs(auto.nodes - hsv.nodes).max() < 1e-3


def test_a_batch_gives_each_frames_own_graph():
    """``extract_object_graphs`` runs a batch's frames through the later stages together: every
    frame must get exactly the graph it gets alone, whatever its neighbours (failures in between,
    other cameras, a pin in view)."""
    from dgform.graph.abstraction import GraphConfig, extract_object_graphs

    cfg = SimConfig.preset("paper")
    rng = np.random.default_rng(3)
    shapes = [GoalShape(kind="ellipse", centre=(0.03, -0.02), radii=(0.24, 0.15), yaw=0.4),
              GoalShape(kind="disc", centre=(-0.02, 0.01), radii=(0.18, 0.18)),
              GoalShape(kind="ellipse", centre=(0.0, 0.04), radii=(0.3, 0.1), yaw=-1.0)]
    frames = []
    for k, shape in enumerate(shapes):
        goal = Goal.from_shape(shape, cfg)
        top = shape.height(cfg.scene.volume_m3)
        across = np.array([[-0.3, 0.02 * k, top + 0.03], [0.3, -0.02 * k, top + 0.03]])
        for pin in (None, across):
            cam = topdown_camera(rng=rng)
            frames.append(render_rgbd(goal.particles, cam, pin_ends=pin))
    frames.insert(2, render_rgbd(np.full((10, 3), 5.0), topdown_camera(rng=rng)))  # no dough in view
    rgb, depth = np.stack([f.rgb for f in frames]), np.stack([f.depth for f in frames])
    cams = [f.camera for f in frames]
    for mode in ("height", "best"):
        feats, ok, graphs = extract_object_graphs(rgb, depth, cams, GraphConfig(mode=mode))
        assert 3 <= ok.sum() < len(frames)  # failures in between
        for b, g in enumerate(graphs):
            alone = extract_object_graph(rgb[b], depth[b], cams[b], GraphConfig(mode=mode))
            assert (g.ok, g.reason) == (alone.ok, alone.reason), b
            np.testing.assert_array_equal(g.features, alone.features)
            np.testing.assert_array_equal(g.pixels, alone.pixels)
            np.testing.assert_array_equal(g.mask, alone.mask)
            np.testing.assert_array_equal(feats[b], alone.features.astype(np.float32))


def _half_rolled(cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """A disc rolled on one side only: its other side (x > 6 cm) still stands 16 cm high, 9 cm above
    the rolled top; and a pin lying across the rolled side (its ends, [2,3])."""
    disc = Goal.from_shape(GoalShape(kind="disc", centre=(0.0, 0.0), radii=(0.2, 0.2)), cfg).particles
    rng = np.random.default_rng(0)
    block = rng.uniform([0.06, -0.15, 0.0], [0.17, 0.15, 0.16], (6000, 3))
    block = block[np.hypot(block[:, 0], block[:, 1]) < 0.19]
    top = disc[:, 2].max()
    return np.concatenate([disc[disc[:, 0] < 0.06], block]), np.array([[-0.02, -0.24, top + 0.03], [0.0, 0.24, top + 0.03]])


@pytest.mark.parametrize("camera", ["topdown-jittered", "head"])
def test_the_pins_known_pose_covers_exactly_its_pixels(camera):
    """``capsule_mask`` (the pin projected from its pose) holds every pixel the rendered pin covers,
    and little else: a 2 px rim."""
    from dgform.core.camera import capsule_mask

    particles, ends = _half_rolled(SimConfig.preset("paper"))
    cam = CAMERAS[camera]
    with_pin = render_rgbd(particles, cam, pin_ends=ends, pin_radius=0.03)
    without = render_rgbd(particles, cam)
    drawn = np.nan_to_num(with_pin.depth) != np.nan_to_num(without.depth)
    mask = capsule_mask(cam, ends, 0.03)
    assert drawn.sum() > 300 and not (drawn & ~mask).any()
    rim = cv2.dilate(drawn.view(np.uint8), np.ones((7, 7), np.uint8)).view(bool)
    assert not (mask & ~rim).any()


def test_dough_standing_high_away_from_the_pin_is_dough():
    """Height segmentation takes what stands far above the dough's top for the pin or a hand. Where
    the pin's pose is known that holds only where the pin is: the unrolled half of the dough is dough,
    with its own height at its nodes (as the pin-free view, where nothing is an occluder)."""
    from dgform.core.camera import capsule_mask
    from dgform.task.world import TASK_GRAPH, UNOCCLUDED_GRAPH

    particles, ends = _half_rolled(SimConfig.preset("paper"))
    cam = CAMERAS["topdown-jittered"]
    with_pin = render_rgbd(particles, cam, pin_ends=ends, pin_radius=0.03)
    without = render_rgbd(particles, cam)
    truth = extract_object_graph(without.rgb, without.depth, cam, UNOCCLUDED_GRAPH)
    assert truth.ok, truth.reason
    assert truth.nodes[1, 2] > 0.15 and truth.nodes[5, 2] < 0.08  # node 1 on the high side (+x), node 5 rolled
    blind = extract_object_graph(with_pin.rgb, with_pin.depth, cam, TASK_GRAPH)
    assert not blind.ok and "occluded" in blind.reason  # the high half counted as the pin
    assert not extract_object_graph(without.rgb, without.depth, cam, TASK_GRAPH).ok
    g = extract_object_graph(with_pin.rgb, with_pin.depth, cam, TASK_GRAPH,
                             occluders=capsule_mask(cam, ends, 0.03))
    assert g.ok, g.reason
    np.testing.assert_allclose(g.nodes[1:, 2], truth.nodes[1:, 2], atol=0.01)
    assert np.abs(g.nodes[1:, :2] - truth.nodes[1:, :2]).max() < 0.01


def test_an_occluder_mask_of_the_wrong_shape_is_named():
    from dgform.core.errors import InputError

    cam = CAMERAS["topdown-jittered"]
    f = render_rgbd(_half_rolled(SimConfig.preset("quick"))[0], cam)
    with pytest.raises(InputError, match="frame.*occluders.*bool mask"):
        extract_object_graph(f.rgb, f.depth, cam, occluders=np.zeros((4, 4), bool))

"""The Taichi renderer against the NumPy oracle: within one grey level and 0.5 mm of depth.

Scenes: a paper-sized box of 10k particles, the quick preset's random shapes after some rolling,
each seen by the fixed top-down camera, jittered top-down cameras and the perspective head camera,
with the pin hidden and in view.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.render.config import HeadCameraConfig
from dgform.sim.render.rgbd import RGBD, head_camera, render_env, render_rgbd, topdown_camera
from dgform.sim.render.reference import render_rgbd_numpy

GREY_TOL = 1
DEPTH_TOL_M = 5e-4
PIN = np.array([[-0.2, 0.04, 0.09], [0.2, 0.06, 0.12]])  # crosses the box top: partly in front, partly buried


def assert_same_image(got: RGBD, ref: RGBD) -> None:
    assert got.rgb.shape == ref.rgb.shape and got.rgb.dtype == np.uint8
    assert got.depth.shape == ref.depth.shape and got.depth.dtype == np.float32
    grey = np.abs(got.rgb.astype(np.int16) - ref.rgb.astype(np.int16))
    assert grey.max() <= GREY_TOL, f"{(grey.max(axis=-1) > GREY_TOL).mean():.2e} of pixels off by > {GREY_TOL}"
    np.testing.assert_array_equal(np.isnan(got.depth), np.isnan(ref.depth))
    assert np.nanmax(np.abs(got.depth - ref.depth)) <= DEPTH_TOL_M


def box(n=10_000, seed=0):
    return np.random.default_rng(seed).uniform([-0.15, -0.15, 0.0], [0.15, 0.15, 0.1], (n, 3))


CAMERAS = {
    "topdown": lambda: topdown_camera(),
    "jittered": lambda: topdown_camera(rng=np.random.default_rng(7)),
    "head": lambda: head_camera(HeadCameraConfig(width=320, height=180), np.random.default_rng(1)),
}


@pytest.mark.parametrize("camera", sorted(CAMERAS))
@pytest.mark.parametrize("pin", [False, True])
def test_particles_render_as_the_numpy_oracle(taichi_cpu, camera, pin):
    cam = CAMERAS[camera]()
    pins = dict(pin_ends=PIN, pin_radius=0.03) if pin else {}
    got, ref = render_rgbd(box(), cam, **pins), render_rgbd_numpy(box(), cam, **pins)
    assert_same_image(got, ref)
    assert got.camera is cam


def test_frames_cut_by_the_image_border_or_empty_render_as_the_numpy_oracle(taichi_cpu):
    """The closing and the rim work only near each frame's splat box, over buffers that keep what
    earlier renders left elsewhere: a box at the image's corner, one reaching past its edge, and no
    particle in view (an empty box) must still match the oracle, both one frame at a time (atomic
    splat over chunks) and as a batch (one frame per thread)."""
    cam = topdown_camera()
    corner = box(2000, seed=1) * 0.5 + np.array([0.42, 0.42, 0.0])  # straddles the image's top-right corner
    edge = box(2000, seed=2) * np.array([0.5, 2.0, 1.0]) + np.array([-0.42, 0.0, 0.0])  # past the left edge
    gone = box(2000, seed=3) + np.array([3.0, 0.0, 0.0])  # nowhere in view
    frames = np.stack([corner, edge, gone])
    render_rgbd(box(), cam)  # a larger dough first: the passes must not read what it left outside the box
    render_rgbd(np.stack([box(seed=s) for s in range(3)]), [cam] * 3)
    batch = render_rgbd(frames, [cam] * 3)
    for b, parts in enumerate(frames):
        ref = render_rgbd_numpy(parts, cam)
        assert_same_image(render_rgbd(parts, cam), ref)
        assert_same_image(RGBD(batch.rgb[b], batch.depth[b], cam), ref)
    shown = (batch.rgb[:2] != batch.rgb[2]).any(axis=-1)  # where they differ from the empty view
    assert shown.mean(axis=(1, 2)).min() > 0.005  # both partial doughs are in view
    assert shown[0, 0, -1] and shown[1, 64, 0]  # cut by the image's corner and by its left edge


@pytest.fixture(scope="module")
def rolled(taichi_cpu):
    """Four random quick-preset doughs after a few rolling steps, with jittered cameras."""
    env = DoughEnv(SimConfig.preset("quick").replace(scene=SceneConfig.random()), n_envs=4, seed=3)
    for a in np.random.default_rng(0).uniform(-1, 1, (4, 4, 3)):
        env.step_lowlevel(a)
    rng = np.random.default_rng(11)
    return env, [topdown_camera(rng=rng) for _ in range(4)]


def test_env_render_gives_both_layers_as_the_numpy_oracle(rolled):
    env, cams = rolled
    layers = render_env(env, cams, pin="both")
    pins = dict(pin_ends=env.handle_poses()[:, :, :3], pin_radius=env.pin_radius)
    assert_same_image(layers.no_pin, render_rgbd_numpy(env.particles(), cams))
    assert_same_image(layers.with_pin, render_rgbd_numpy(env.particles(), cams, **pins))
    drawn = (layers.with_pin.rgb != layers.no_pin.rgb).any(axis=-1).mean(axis=(1, 2))
    assert np.all(drawn > 0.01)  # every env's pin is in view
    np.testing.assert_array_equal(render_env(env, cams, pin=True).rgb, layers.with_pin.rgb)
    np.testing.assert_array_equal(render_env(env, cams, pin=False).depth, layers.no_pin.depth)
    np.testing.assert_array_equal(render_rgbd(env.particles(), cams, **pins).rgb, layers.with_pin.rgb)


def test_env_render_takes_one_camera_for_all_and_refuses_bad_arguments(rolled):
    env, cams = rolled
    one = render_env(env, cams[0], pin=False)
    assert one.rgb.shape == (4, 128, 128, 3) and len(one.camera) == 4
    with pytest.raises(InputError, match="3 cameras for 4 frames"):
        render_env(env, cams[:3])
    with pytest.raises(InputError) as e:
        render_env(env, cams, pin="yes")
    assert (e.value.source, e.value.where) == ("render_env", "pin")


def test_bench_render_reports_each_ratio_with_the_load(rolled):
    from dgform.cli.bench.render import BenchRender

    data = BenchRender(presets=("quick",), batch_sizes=(4,), repeats=1).run().data  # the pooled 4-env solver
    for name in ("render", "render_both", "metrics", "goals"):
        k = f"quick_b4_{name}"
        assert data[f"{k}_speedup"] == pytest.approx(data[f"{k}_numpy_ms"] / data[f"{k}_kernel_ms"])
    assert len(data["load_before"]) == 3 and len(data["load_after"]) == 3

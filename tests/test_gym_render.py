"""Rendering of the gymnasium env: ``render_mode="rgb_array"`` passes gymnasium's checker, frames show
the scene (dough, board and pin colours, not a blank image) from either camera, and gymnasium's
``RecordVideo`` writes a playable video of an episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dgform.task.config import TaskConfig
from dgform.core.errors import InputError
from dgform.sim.render.config import RenderConfig
from dgform.task import gym_env

pytestmark = pytest.mark.slow
SMALL = TaskConfig(horizon=5, horizons=2)


def _share_near(frame: np.ndarray, rgb: tuple[int, int, int], tol: int = 60) -> float:
    return float((np.abs(frame.astype(int) - np.array(rgb)).sum(-1) < tol).mean())


def test_check_env_passes_with_rgb_array(taichi_cpu):
    env = gym.make(gym_env.ENV_ID, config=SMALL, render_mode="rgb_array")
    assert env.render_mode == "rgb_array"
    check_env(env.unwrapped)  # includes gymnasium's render checks


@pytest.mark.parametrize("camera,shape", [("topdown", (128, 128, 3)), ("head", (360, 640, 3))])
def test_frames_show_the_scene_and_change_as_the_pin_moves(taichi_cpu, camera, shape):
    env = gym.make(gym_env.ENV_ID, config=SMALL, render_mode="rgb_array", render_camera=camera)
    env.reset(seed=3)
    first = env.render()
    assert first.shape == shape and first.dtype == np.uint8
    look = RenderConfig()
    assert _share_near(first, look.dough_rgb) > 0.005, "no dough in the frame"
    assert _share_near(first, look.board_rgb) > 0.05, "no board in the frame"
    for _ in range(4):
        env.step(np.array([0.0, 0.0, -1.0, 0.0, 0.0, -1.0], np.float32))  # press the pin down
    assert np.abs(env.render().astype(int) - first).sum() > 0, "the frame did not follow the state"


def test_vector_env_renders_one_frame_per_env(taichi_cpu):
    vec = gym.make_vec(gym_env.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=SMALL,
                       render_mode="rgb_array")
    vec.reset(seed=1)
    frames = vec.render()
    assert len(frames) == 2 and all(f.shape == (128, 128, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # two scenes, two (jittered) cameras


def test_no_render_mode_renders_nothing_and_bad_ones_are_refused(taichi_cpu):
    env = gym.make(gym_env.ENV_ID, config=SMALL)
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(InputError, match="render_mode"):
        gym_env.DoughRollingEnv(SMALL, render_mode="human")
    with pytest.raises(InputError, match="render_camera"):
        gym_env.DoughRollingEnv(SMALL, render_mode="rgb_array", render_camera="side")


def test_record_video_writes_a_video_file(taichi_cpu, tmp_path):
    import imageio_ffmpeg

    env = gym.make(gym_env.ENV_ID, config=SMALL, render_mode="rgb_array")
    env = gym.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda e: e == 0, name_prefix="dough")
    env.reset(seed=0)
    steps = SMALL.horizon * SMALL.horizons
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
    assert trunc and not term
    assert len(env.recorded_frames) == steps + 1  # the reset frame and one per step
    env.close()
    videos = sorted(tmp_path.glob("dough*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    reader = imageio_ffmpeg.read_frames(str(videos[0]))
    meta = next(reader)
    frames = sum(1 for _ in reader)
    assert tuple(meta["size"]) == (128, 128)
    assert frames >= steps  # moviepy's encoder may drop the very last frame

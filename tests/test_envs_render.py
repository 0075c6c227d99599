"""Rendering: rgb_array frames (shape, not blank, change over time), human mode headless,
RecordVideo (with a stub when moviepy is missing) and slow motion during the crash."""

from __future__ import annotations

import sys
import types
import warnings

import gymnasium as gym
import numpy as np
import pytest

import brake_env.envs  # noqa: F401
from brake_env.envs import SlowMotionRecordVideo

ACTION = (2 * np.array([0.1, 0.1, 0.1, 0.3, 0.2, 0.2]) - 1).astype(np.float32)


def assert_frame(frame: np.ndarray) -> None:
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    # not blank: many distinct colours, a good share of non-white pixels
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20
    assert np.mean(np.any(frame < 200, axis=2)) > 0.01


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_rgb_array_frames(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    assert_frame(before)
    env.step(ACTION)
    after = env.render()
    assert_frame(after)
    assert not np.array_equal(before, after)
    assert env.metadata["render_fps"] > 0
    env.close()


def test_crash_frames_show_the_crash():
    env = gym.make("BrakeCrash-v0", render_mode="rgb_array").unwrapped
    env.reset(seed=0, options={"time_to_impact": 0.05})
    frames = []
    while True:
        _, _, term, _, _ = env.step(ACTION)
        frames.append(env.render())
        if term:
            break
    for f in frames[::5]:
        assert_frame(f)
    assert not np.array_equal(frames[6], frames[12])


def test_human_mode_works_headless_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("BrakeCrash-v0", render_mode="human")
        env.reset(seed=0)
        env.step(ACTION)
        assert env.render() is None
        env.close()


def test_rgb_array_list_gives_slow_motion_in_the_crash():
    env = gym.make("BrakeCrash-v0", render_mode="rgb_array_list",
                   render_crash_substeps=4).unwrapped
    env.reset(seed=0, options={"time_to_impact": 0.05})
    counts = []
    while True:
        _, _, term, _, info = env.step(ACTION)
        frames = env.render()
        counts.append((info["impacted"], len(frames)))
        if term:
            break
    before = [n for hit, n in counts[1:] if not hit]   # the first list also holds the reset
    during = [n for hit, n in counts[1:] if hit][1:]
    assert before and all(n == 1 for n in before)
    assert during and min(during) >= 4
    assert_frame(frames[-1])


@pytest.fixture
def moviepy_stub(monkeypatch):
    """A stand-in for moviepy (not a dependency of brake-env) that keeps the frames."""
    try:
        import moviepy  # noqa: F401

        yield None
        return
    except ImportError:
        pass
    written: list[tuple[str, int, int]] = []

    class ImageSequenceClip:
        def __init__(self, frames, fps):
            self.frames = list(frames)
            self.fps = fps

        def write_videofile(self, path, logger=None):
            with open(path, "wb") as fh:
                fh.write(b"stub")
            written.append((path, len(self.frames), self.fps))

    mods = {name: types.ModuleType(name) for name in
            ("moviepy", "moviepy.video", "moviepy.video.io", "moviepy.video.io.ImageSequenceClip")}
    mods["moviepy.video.io.ImageSequenceClip"].ImageSequenceClip = ImageSequenceClip
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    yield written


def test_record_video_stock_and_slow_motion(tmp_path, moviepy_stub):
    if moviepy_stub is None:
        pytest.skip("real moviepy installed: the stub's frame counts are not observable")
    env = gym.wrappers.RecordVideo(gym.make("BrakeCrash-v0", render_mode="rgb_array"),
                                   str(tmp_path / "stock"), episode_trigger=lambda e: True,
                                   disable_logger=True)
    env.reset(seed=0, options={"time_to_impact": 0.05})
    steps = 0
    while True:
        steps += 1
        if env.step(ACTION)[2]:
            break
    env.close()
    path, n_frames, fps = moviepy_stub[-1]
    assert path.endswith(".mp4") and n_frames == steps + 1 and fps == 25

    env = SlowMotionRecordVideo(
        gym.make("BrakeCrash-v0", render_mode="rgb_array_list", render_crash_substeps=3),
        str(tmp_path / "slow"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0, options={"time_to_impact": 0.05})
    while not env.step(ACTION)[2]:
        pass
    env.close()
    _, slow_frames, _ = moviepy_stub[-1]
    assert slow_frames > 2 * steps        # about 3 frames per crash step

"""Rendering: rgb_array frames (shape, not blank, change over time), human mode headless,
RecordVideo (moviepy always replaced by a stub that counts the frames, so nothing skips) and the
exact frame counts of slow motion during the crash."""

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
        env = gym.make("BrakeCrash-v1", render_mode="human")
        env.reset(seed=0)
        env.step(ACTION)
        assert env.render() is None
        env.close()


# A pinned impact on a control-step boundary: 5 braking steps of 10 ms, then a crash window of
# 0.100 s pulse + 0.05 s margin = 15 whole crash steps (impact at 0.05 s, end at 0.20 s).
ALIGNED_IMPACT = 0.05
BRAKING_STEPS = 5
CRASH_STEPS = 15
def expected_frames(substeps: int) -> list[int]:
    """Frames per call (reset, then each step) by the documented rule: one per pre-impact step,
    ``render_crash_substeps`` per crash step."""
    return [1] + [1] * BRAKING_STEPS + [substeps] * CRASH_STEPS


@pytest.mark.parametrize("substeps", [1, 4, 10])
def test_rgb_array_list_gives_slow_motion_in_the_crash(substeps):
    env = gym.make("BrakeCrash-v0", render_mode="rgb_array_list",
                   render_crash_substeps=substeps).unwrapped
    env.reset(seed=0, options={"time_to_impact": ALIGNED_IMPACT})
    core = env.core
    counts = [len(core.frames_of_last_step(0))]
    times = [core.snapshot(0).time]
    while True:
        _, _, term, _, info = env.step(ACTION)
        snaps = core.frames_of_last_step(0)
        counts.append(len(snaps))
        times += [snap.time for snap in snaps]
        if term:
            break
    assert counts == expected_frames(substeps)
    # The frames move forward in time, the crash ones about evenly at dt / substeps.
    assert np.all(np.diff(times) > 0.0)
    crash = np.array(times[1 + BRAKING_STEPS:])
    np.testing.assert_allclose(np.diff(crash), 0.01 / substeps, rtol=0.2)


def test_rgb_array_list_impact_inside_a_step_shows_each_state_once():
    """Impact at 0.505 s, inside the 51st step: that step shows the impact state and the crash
    sub-states after it, each once, in time order."""
    env = gym.make("BrakeCrash-v0", render_mode="rgb_array_list",
                   render_crash_substeps=4).unwrapped
    env.reset(seed=0, options={"time_to_impact": 0.505})
    for _ in range(50):
        env.step(ACTION)
    _, _, _, _, info = env.step(ACTION)
    assert info["impacted"]
    times = [snap.time for snap in env.core.frames_of_last_step(0)]
    assert times[0] == pytest.approx(0.505, abs=1e-12) and times[-1] == pytest.approx(0.51)
    assert np.all(np.diff(times) > 0.0), times


@pytest.fixture
def moviepy_stub(monkeypatch):
    """A stand-in for moviepy that keeps the frames instead of encoding them.  Installed even
    when the real moviepy is present, so the test never skips and the written frame counts are
    observable."""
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
    return written


class CountingSlowMotion(SlowMotionRecordVideo):
    """SlowMotionRecordVideo that also keeps the frame count and frames of each video."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.frame_counts: list[int] = []
        self.last_frames: list[np.ndarray] = []

    def stop_recording(self) -> None:
        self.frame_counts.append(len(self.recorded_frames))
        self.last_frames = list(self.recorded_frames)
        super().stop_recording()


def test_record_video_stock_one_frame_per_step(tmp_path, moviepy_stub):
    env = gym.wrappers.RecordVideo(gym.make("BrakeCrash-v0", render_mode="rgb_array"),
                                   str(tmp_path / "stock"), episode_trigger=lambda e: True,
                                   disable_logger=True)
    env.reset(seed=0, options={"time_to_impact": ALIGNED_IMPACT})
    steps = 0
    while True:
        steps += 1
        if env.step(ACTION)[2]:
            break
    env.close()
    assert steps == BRAKING_STEPS + CRASH_STEPS
    path, n_frames, fps = moviepy_stub[-1]
    assert path.endswith(".mp4") and n_frames == steps + 1 and fps == 25


@pytest.mark.parametrize("substeps", [3])
def test_slow_motion_video_frame_count(tmp_path, moviepy_stub, substeps):
    """The video holds the reset frame, one frame per pre-impact step and
    ``render_crash_substeps`` per crash step (BrakeCrashEnv docstring, "Rendering")."""
    env = CountingSlowMotion(
        gym.make("BrakeCrash-v0", render_mode="rgb_array_list", render_crash_substeps=substeps),
        str(tmp_path / "slow"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0, options={"time_to_impact": ALIGNED_IMPACT})
    braking = crash = 0
    while True:
        _, _, term, _, info = env.step(ACTION)
        crash += info["impacted"]
        braking += not info["impacted"]
        if term:
            break
    env.close()
    assert (braking, crash) == (BRAKING_STEPS, CRASH_STEPS)
    expected = 1 + BRAKING_STEPS + CRASH_STEPS * substeps
    assert env.frame_counts == [expected]
    path, n_frames, fps = moviepy_stub[-1]
    assert path.endswith(".mp4") and n_frames == expected and fps == 25
    assert_frame(env.last_frames[-1])

"""Clips drawn from recorded physics states: the right frames, and the simulator left alone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

from pbrl_envs.human.render import ClipConfig, ClipRenderer


def _run(record_physics: bool, steps: int = 120):
    env = gym.make("PbRL/Hopper-backflip-oracle-v0", record_physics=record_physics).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    observations = [env.step(rng.uniform(-1, 1, 3).astype(np.float32))[0] for _ in range(steps)]
    return env, np.array(observations)


@pytest.fixture(scope="module")
def hopper():
    env, _ = _run(record_physics=True)
    yield env
    env.close()


def test_recorded_states_are_the_positions_each_action_was_taken_in(hopper):
    physics = hopper.segment_physics(10)
    segment = hopper.segment(10)
    assert physics.shape == (50, 6)  # Hopper: nq = 6, no mocap bodies
    # The observation holds qpos[1:], so the recorded qpos must match it step by step.
    np.testing.assert_allclose(physics[:, 1:], segment.observations[:, :5], rtol=1e-6, atol=1e-6)


def test_frames_follow_the_states_and_rendering_never_touches_the_simulator(hopper):
    renderer = ClipRenderer.for_env(hopper, width=80, height=60)
    try:
        frames = renderer.frames(hopper.segment_physics(0))
        again = renderer.frames(hopper.segment_physics(0)[:3])
    finally:
        renderer.close()
    assert frames.shape == (50, 60, 80, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(frames[:3], again)  # the same state draws the same frame
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0  # the hopper moved

    # Rendering halfway through a run changes nothing that follows: same seed and actions, the
    # trajectory equals that of an env that neither records nor renders.
    _, plain = _run(record_physics=False)
    env = gym.make("PbRL/Hopper-backflip-oracle-v0", record_physics=True).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    observations = []
    for step in range(120):
        observations.append(env.step(rng.uniform(-1, 1, 3).astype(np.float32))[0])
        if step == 59:
            renderer = ClipRenderer.for_env(env, width=32, height=24)
            renderer.frames(env.segment_physics(5))
            renderer.close()
    np.testing.assert_array_equal(np.array(observations), plain)
    env.close()


def test_a_clip_is_a_looping_animated_webp_of_every_step(hopper, tmp_path):
    renderer = ClipRenderer(hopper.simulator, ClipConfig(width=64, height=48, fps=20))
    try:
        path = renderer.write_clip(hopper.segment_physics(5), tmp_path / "clip.webp")
    finally:
        renderer.close()
    with Image.open(path) as image:
        assert image.format == "WEBP" and image.is_animated
        assert image.n_frames == 50 and image.size == (64, 48)
        assert image.info["loop"] == 0
        durations = []
        for index in range(image.n_frames):
            image.seek(index)
            image.load()  # Pillow reads a WebP frame's duration when it decodes the frame
            durations.append(image.info["duration"])
        assert set(durations) == {50}  # 20 fps
    assert not list(tmp_path.glob("*.part"))


def test_bad_clip_settings_and_states_are_refused(hopper):
    with pytest.raises(ValueError, match="fps must be in"):
        ClipConfig(fps=125)
    with pytest.raises(ValueError, match="width must be an int"):
        ClipConfig(width=4)
    renderer = ClipRenderer.for_env(hopper, width=16, height=16)
    try:
        with pytest.raises(ValueError, match=r"shape \(T, 6\)"):
            renderer.frames(np.zeros((3, 7)))
    finally:
        renderer.close()
    plain = gym.make("PbRL/Hopper-backflip-oracle-v0").unwrapped
    plain.reset(seed=0)
    for _ in range(60):
        plain.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="record_physics=True"):
        plain.segment_physics(0)


@pytest.mark.parametrize("task", ["Walker-walk", "Button-press", "FetchReachDense"])
def test_every_suite_draws_clips_from_its_recorded_states(task):
    env = gym.make(f"PbRL/{task}-oracle-v0", record_physics=True).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(env.segment_length + 5):
        env.step(rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32))
    renderer = ClipRenderer.for_env(env, width=48, height=36)
    try:
        frames = renderer.frames(env.segment_physics(0))
    finally:
        renderer.close()
        env.close()
    assert frames.shape == (env.segment_length, 36, 48, 3)
    assert frames.std() > 5  # a scene, not a blank image
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 0  # something moved

"""Clips drawn from recorded physics states: the right frames, the simulator left alone, and the files."""

from __future__ import annotations

import gymnasium as gym
import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from pbrl_envs.human.encode import ffmpeg_write, media_type, write_webm
from pbrl_envs.human.render import ClipConfig, ClipRenderer


def video_frames(path) -> tuple[dict, np.ndarray]:
    """ffmpeg's description of the video at ``path`` (codec, size, fps, duration) and its RGB frames."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(frame, np.uint8).reshape(height, width, 3) for frame in reader]
    return meta, np.array(frames)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(255.0**2 / np.mean((a.astype(float) - b.astype(float)) ** 2)))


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


def test_a_default_clip_is_a_vp9_webm_of_every_step_that_decodes_to_the_drawn_frames(hopper, tmp_path):
    config = ClipConfig(width=64, height=48, fps=20)
    assert (config.format, config.suffix) == ("webm", ".webm")
    renderer = ClipRenderer(hopper.simulator, config)
    try:
        drawn = renderer.frames(hopper.segment_physics(5))
        path = renderer.write_clip(hopper.segment_physics(5), tmp_path / "clip.webm")
    finally:
        renderer.close()
    meta, frames = video_frames(path)
    assert meta["codec"] == "vp9" and meta["size"] == (64, 48) and meta["fps"] == 20.0
    assert meta["duration"] == pytest.approx(2.5)  # 50 steps at 20 fps
    assert meta["pix_fmt"].startswith("yuv420p(tv, smpte170m")  # what browsers decode, tagged as drawn
    assert frames.shape == drawn.shape
    # Every frame is the one drawn for its step: far closer to it than to the neighbouring steps.
    assert min(psnr(frames[t], drawn[t]) for t in range(len(drawn))) > 30
    assert psnr(frames[10], drawn[10]) > psnr(frames[10], drawn[40]) + 5
    assert path.stat().st_size / 1024 < 64 and not list(tmp_path.glob("*.part"))
    assert media_type(path) == "video/webm"


def test_a_clip_over_its_bitrate_budget_is_encoded_again_to_fit(tmp_path):
    noise = np.random.default_rng(0).integers(0, 256, (50, 48, 64, 3), dtype=np.uint8)  # incompressible
    free = write_webm(noise, tmp_path / "free.webm", fps=25.0, crf=32).stat().st_size
    budget_bytes = 100 * 1000 / 8 * 2.0  # 100 kbit/s for 2 s
    assert free > 2 * budget_bytes
    capped = write_webm(noise, tmp_path / "capped.webm", fps=25.0, crf=32, max_kbps=100)
    assert 0.3 * budget_bytes < capped.stat().st_size <= budget_bytes
    meta, frames = video_frames(capped)
    assert len(frames) == 50 and meta["duration"] == pytest.approx(2.0)
    # Within budget already: the budget changes nothing.
    calm = np.repeat(noise[:1] // 8, 50, axis=0)
    plain = write_webm(calm, tmp_path / "plain.webm", fps=25.0, crf=32).read_bytes()
    assert write_webm(calm, tmp_path / "calm.webm", fps=25.0, crf=32, max_kbps=100).read_bytes() == plain


def test_an_encoder_failure_is_a_clear_error_and_leaves_no_file(tmp_path):
    frames = np.zeros((3, 16, 16, 3), dtype=np.uint8)
    unknown_codec = ["-c:v", "no-such-codec"]
    with pytest.raises(RuntimeError, match=r"ffmpeg could not write clip.webm .*no-such-codec"):
        ffmpeg_write(frames, tmp_path / "clip.webm", fps=25.0, container="webm", codec_args=unknown_codec)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match=r"frames must be uint8 .* got dtype float64, shape \(3, 16, 16\)"):
        write_webm(np.zeros((3, 16, 16)), tmp_path / "clip.webm", fps=25.0, crf=32)
    with pytest.raises(ValueError, match=r"crf must be an int in \[0, 63\], got 64"):
        write_webm(frames, tmp_path / "clip.webm", fps=25.0, crf=64)
    assert [media_type(f"a{suffix}") for suffix in (".webm", ".WEBP", ".bin")] == [
        "video/webm", "image/webp", "application/octet-stream",
    ]  # fmt: skip


def test_a_webp_clip_is_a_looping_animated_webp_of_every_step(hopper, tmp_path):
    renderer = ClipRenderer(hopper.simulator, ClipConfig(width=64, height=48, fps=20, format="webp"))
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


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"fps": 125}, r"fps must be in \[1, 50\]"),
        ({"width": 4}, r"width must be an int in \[8, 2048\], got 4"),
        ({"format": "gif"}, r"format must be one of webm, webp, got 'gif'"),
        ({"crf": 64}, r"crf must be an int in \[0, 63\], got 64"),
        ({"crf": 30.5}, r"crf must be an int in \[0, 63\], got 30.5"),
        ({"quality": -1}, r"quality must be an int in \[0, 100\], got -1"),
        ({"max_kbps": 0}, r"max_kbps must be None or in \[10, 100000\] kbit/s, got 0"),
        ({"max_kbps": "600"}, r"max_kbps must be None or in \[10, 100000\] kbit/s, got '600'"),
    ],
)
def test_bad_clip_settings_are_refused_with_the_allowed_values(settings, message):
    with pytest.raises(ValueError, match=message):
        ClipConfig(**settings)


def test_bad_states_are_refused(hopper):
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

"""How fast clips of queried segments are drawn, and how big and faithful each way of encoding them is.

1. Rendering: the same recorded Hopper-backflip segment (50 steps, 320x240) drawn repeatedly with shadows,
   reflections and multisampling on and off, in one process: median milliseconds a frame and their ratio.
   The human teacher draws with all three off (``ClipConfig(shadows=False)``).
2. Encoding: one recorded 50-step segment of each of three tasks (Hopper-backflip, Walker-walk,
   Button-press: a checkerboard floor, a coarser floor, a Meta-World table scene) under seeded random
   actions, plus a scripted Hopper backflip (travelling, rising and turning over once in 50 steps: the
   tracking camera sweeps the checkerboard, the costliest content for a video codec), drawn once, then
   encoded by each candidate: the size of the clip in KiB, the median seconds to encode it (ffmpeg's
   start included; one thread), and its fidelity: PSNR in dB of every decoded frame against the drawn
   320x240 frames (clips drawn smaller are scaled back up bilinearly first, as the page does). With
   ``--browser`` (Debian's Chromium and Playwright) each candidate is also played in Chromium, which must
   decode its first frame and loop it.
3. The default clip, rendered and encoded through ``ClipRenderer.write_clip``: seconds and KiB.

    MUJOCO_GL=egl .venv/bin/python benchmarks/clip_render.py --browser \
        --out benchmarks/results/clip_render.json
"""

from __future__ import annotations

import argparse
import base64
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

import pbrl_envs  # noqa: E402, F401
from pbrl_envs.human.encode import VP9_ARGS, ffmpeg_write, write_webm, write_webp  # noqa: E402
from pbrl_envs.human.render import ClipConfig, ClipRenderer  # noqa: E402

TASKS = ("Hopper-backflip", "Walker-walk", "Button-press")
FLIP = "Hopper-flip"
SEGMENTS = (*TASKS, FLIP)
SIZE = (320, 240)
FPS = 25.0
LIMIT_KIB = 150.0
"""The issue's bound on a clip (issue 18): a pair was about 1 MB as WebP."""


@dataclass(frozen=True)
class Candidate:
    """One way to encode a clip: a name, the frame size it is drawn at, and the encoder."""

    name: str
    suffix: str
    size: tuple[int, int]
    encode: Callable[[np.ndarray, Path], Path]


def _ffmpeg(container: str, *codec: str) -> Callable[[np.ndarray, Path], Path]:
    return lambda frames, path: ffmpeg_write(frames, path, fps=FPS, container=container, codec_args=codec)


def _webp(quality: int) -> Callable[[np.ndarray, Path], Path]:
    return lambda frames, path: write_webp(frames, path, fps=FPS, quality=quality)


def _vp9(crf: int, max_kbps: float | None = None) -> Callable[[np.ndarray, Path], Path]:
    return lambda frames, path: write_webm(frames, path, fps=FPS, crf=crf, max_kbps=max_kbps)


DEFAULT = ClipConfig()


CANDIDATES = [
    Candidate("webp q75 (the old default)", ".webp", SIZE, _webp(75)),
    Candidate("webp q10", ".webp", SIZE, _webp(10)),
    Candidate("webp q50 at 192x144", ".webp", (192, 144), _webp(50)),
    Candidate("webp q75 at 160x120", ".webp", (160, 120), _webp(75)),
    Candidate("vp9 crf 28", ".webm", SIZE, _vp9(28)),
    Candidate("vp9 crf 32", ".webm", SIZE, _vp9(32)),
    Candidate("vp9 crf 36", ".webm", SIZE, _vp9(36)),
    Candidate("vp9 crf 40", ".webm", SIZE, _vp9(40)),
    Candidate(
        f"vp9 crf {DEFAULT.crf}, <= {DEFAULT.max_kbps:g} kbit/s (the default)",
        ".webm",
        SIZE,
        _vp9(DEFAULT.crf, DEFAULT.max_kbps),
    ),
    Candidate(
        "vp9 crf 32 realtime (cpu-used 8)",
        ".webm",
        SIZE,
        _ffmpeg("webm", "-c:v", "libvpx-vp9", "-b:v", "0", "-crf", "32", "-deadline", "realtime",
                "-cpu-used", "8", "-pix_fmt", "yuv420p"),
    ),  # fmt: skip
    Candidate(
        "av1 (svt-av1) crf 35 preset 8",
        ".webm",
        SIZE,
        _ffmpeg("webm", "-c:v", "libsvtav1", "-crf", "35", "-preset", "8", "-svtav1-params", "lp=1",
                "-pix_fmt", "yuv420p"),
    ),  # fmt: skip
    Candidate(
        "h264 crf 20 medium (mp4)",
        ".mp4",
        SIZE,
        _ffmpeg("mp4", "-c:v", "libx264", "-crf", "20", "-preset", "medium", "-pix_fmt", "yuv420p",
                "-movflags", "+faststart"),
    ),  # fmt: skip
]
"""The VP9 ones use ``VP9_ARGS`` (``-deadline good -cpu-used 4``) unless they say otherwise."""


def recorded_segment(task: str) -> tuple[object, np.ndarray]:
    """A ``task`` env stepped with seeded random actions, and the physics states of one 50-step segment.

    ``FLIP`` is the Hopper's own states, scripted: x travels 2.5 m, the torso rises 0.6 m and back and
    turns over once, the joints swing.
    """
    env = gym.make(f"PbRL/{TASKS[0] if task == FLIP else task}-oracle-v0", record_physics=True).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    for _ in range(300):
        env.step(rng.uniform(low, high).astype(np.float32))
    states = env.segment_physics(200)
    if task == FLIP:  # Hopper's qpos: rootx, rootz, rooty, thigh, leg, foot
        t = np.arange(len(states))
        phase = t / (len(states) - 1)
        states = np.zeros_like(states)
        states[:, 0] = 0.05 * t
        states[:, 1] = 1.25 + 0.6 * np.sin(np.pi * phase)
        states[:, 2] = -2 * np.pi * phase
        states[:, 3:] = 0.3 * np.sin(t / 5.0)[:, None]
    return env, states


def decoded(path: Path, drawn: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """Every frame of the clip at ``path`` (drawn at ``drawn``) as uint8 RGB, scaled bilinearly to ``size``.
    """
    if path.suffix == ".webp":
        frames = []
        with Image.open(path) as image:
            for index in range(image.n_frames):
                image.seek(index)
                frames.append(image.convert("RGB"))
    else:
        import imageio_ffmpeg

        raw = subprocess.run(
            [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt",
             "rgb24", "-"],
            capture_output=True, check=True,
        ).stdout  # fmt: skip
        array = np.frombuffer(raw, np.uint8).reshape(-1, drawn[1], drawn[0], 3)
        frames = [Image.fromarray(frame) for frame in array]
    return np.stack([np.asarray(frame.resize(size, Image.BILINEAR)) for frame in frames])


def psnr(reference: np.ndarray, test: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB over all frames (8-bit)."""
    mse = np.mean((reference.astype(np.float64) - test.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0**2 / mse))


BROWSER_CHECK = """async ([data, type]) => {
    const bytes = Uint8Array.from(atob(data), (c) => c.charCodeAt(0));
    const url = URL.createObjectURL(new Blob([bytes], { type }));
    const wait = (target, event) => new Promise((resolve) => {
        target.addEventListener(event, () => resolve(true), { once: true });
        target.addEventListener("error", () => resolve(false), { once: true });
        setTimeout(() => resolve(false), 10000);
    });
    if (type.startsWith("image/")) {
        const image = new Image();
        const loaded = wait(image, "load");
        image.src = url;
        return { decoded: (await loaded) && image.naturalWidth > 0, looped: null };
    }
    const video = document.createElement("video");
    video.muted = true;
    video.loop = true;
    document.body.append(video);
    const loaded = wait(video, "loadeddata");
    video.src = url;
    if (!(await loaded) || video.videoWidth === 0) return { decoded: false, looped: false };
    const looped = wait(video, "seeked");  // a looping video seeks back to its start at the end
    await video.play();
    return { decoded: true, looped: await looped };
}"""
"""Decodes a clip in the page and, for a video, plays it until it loops."""

TYPES = {".webp": "image/webp", ".webm": "video/webm", ".mp4": "video/mp4"}


def browser_plays(clips: dict[str, Path]) -> dict[str, dict[str, bool | None]]:
    """For each candidate's clip, whether Debian's Chromium decodes it and (for a video) loops it."""
    from playwright.sync_api import sync_playwright

    from pbrl_envs.human.browser import launch_chromium

    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        try:
            page = browser.new_page()
            page.goto("about:blank")
            return {
                name: page.evaluate(
                    BROWSER_CHECK, [base64.b64encode(path.read_bytes()).decode(), TYPES[path.suffix]]
                )
                for name, path in clips.items()
            }
        finally:
            browser.close()


def rendering_speed(repeats: int) -> dict[str, float]:
    """Median ms a 320x240 Hopper-backflip frame with shadows, reflections and multisampling on and off."""
    env, states = recorded_segment("Hopper-backflip")
    ms_per_frame = {}
    for shadows in (True, False):
        renderer = ClipRenderer(env.simulator, ClipConfig(shadows=shadows))
        renderer.frames(states[:5])  # warm-up: context and buffers
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            renderer.frames(states)
            times.append((time.perf_counter() - start) / len(states) * 1000)
        ms_per_frame["shadows_on" if shadows else "shadows_off"] = statistics.median(times)
        renderer.close()
    env.close()
    return ms_per_frame


def encodings(directory: Path, repeats: int, browser: bool) -> dict[str, dict]:
    """Each candidate's KiB, encode seconds and PSNR on each task (and Chromium's verdict)."""
    table: dict[str, dict] = {c.name: {"kib": {}, "encode_s": {}, "psnr_db": {}} for c in CANDIDATES}
    browser_clips: dict[str, Path] = {}
    for task in SEGMENTS:
        env, states = recorded_segment(task)
        drawn = {}
        for size in {c.size for c in CANDIDATES}:
            renderer = ClipRenderer.for_env(env, width=size[0], height=size[1])
            drawn[size] = renderer.frames(states)
            renderer.close()
        env.close()
        reference = drawn[SIZE]
        for index, candidate in enumerate(CANDIDATES):
            frames = drawn[candidate.size]
            path = directory / f"{task}-{index}{candidate.suffix}"
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                candidate.encode(frames, path)
                times.append(time.perf_counter() - start)
            row = table[candidate.name]
            row["kib"][task] = path.stat().st_size / 1024
            row["encode_s"][task] = statistics.median(times)
            row["psnr_db"][task] = psnr(reference, decoded(path, candidate.size, SIZE))
            if task == SEGMENTS[0]:
                browser_clips[candidate.name] = path
        print(f"encoded {task}", flush=True)
    verdicts = browser_plays(browser_clips) if browser else {}
    for candidate in CANDIDATES:
        row = table[candidate.name]
        row["frame"] = f"{candidate.size[0]}x{candidate.size[1]}"
        row["max_kib"] = max(row["kib"].values())
        row["fits_150_kib"] = row["max_kib"] <= LIMIT_KIB
        row["chromium"] = verdicts.get(candidate.name)
    return table


def print_table(table: dict[str, dict]) -> None:
    """The candidates, a row each: KiB, encode seconds and PSNR on every segment, Chromium's verdict."""
    print(f"\n{'candidate':44s} {'frame':>7s}  " + "".join(f"{t[:19]:>20s}" for t in SEGMENTS) + "  chromium")
    print(f"{'':44s} {'':>7s}  " + "".join(f"{'KiB     s    dB':>20s}" for _ in SEGMENTS))
    for name, row in table.items():
        cells = "".join(
            f"{row['kib'][t]:5.0f} {row['encode_s'][t]:5.2f} {row['psnr_db'][t]:5.1f}".rjust(20)
            for t in SEGMENTS
        )
        verdict = row["chromium"]
        plays = "-" if verdict is None else ("plays" if verdict["decoded"] else "fails")
        if verdict and verdict["looped"] is False:
            plays += ", no loop"
        print(f"{name:44s} {row['frame']:>7s}  {cells}  {plays}")


def main() -> None:
    """Measure and print (and optionally save) rendering speed, the encodings and the default clip."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed renders of the segment per setting")
    parser.add_argument("--encode-repeats", type=int, default=3, help="timed encodes of each clip")
    parser.add_argument(
        "--browser", action="store_true", help="also play each candidate in Debian's Chromium (Playwright)"
    )
    parser.add_argument("--out", type=Path, help="write the numbers as JSON here")
    args = parser.parse_args()

    ms_per_frame = rendering_speed(args.repeats)
    with tempfile.TemporaryDirectory() as directory:
        table = encodings(Path(directory), args.encode_repeats, args.browser)
        env, states = recorded_segment("Hopper-backflip")
        config = DEFAULT
        renderer = ClipRenderer(env.simulator, config)
        start = time.perf_counter()
        path = renderer.write_clip(states, Path(directory) / f"clip{config.suffix}")
        clip_seconds = time.perf_counter() - start
        clip_kib = path.stat().st_size / 1024
        renderer.close()
        env.close()

    on, off = ms_per_frame["shadows_on"], ms_per_frame["shadows_off"]
    print(f"ms a frame: shadows and multisampling {on:.1f}, off {off:.1f} -> {on / off:.1f}x faster")
    print_table(table)
    print(
        f"\nthe default ({config.format}, crf {config.crf}, <= {config.max_kbps:g} kbit/s): a 50-step Hopper "
        f"clip rendered and encoded in {clip_seconds:.2f} s, {clip_kib:.0f} KiB"
    )
    if args.out:
        result = {
            "command": "MUJOCO_GL=egl .venv/bin/python benchmarks/clip_render.py " + " ".join(sys.argv[1:]),
            "date": datetime.date.today().isoformat(),
            "frame": f"{SIZE[0]}x{SIZE[1]}",
            "frames_per_clip": len(states),
            "fps": FPS,
            "median_ms_per_frame": ms_per_frame,
            "speedup_shadows_off": on / off,
            "encodings": table,
            "segments": list(SEGMENTS),
            "default": {
                "format": config.format, "crf": config.crf, "max_kbps": config.max_kbps,
                "vp9_args": list(VP9_ARGS),
            },  # fmt: skip
            "clip_seconds_default": clip_seconds,
            "clip_kib_default": clip_kib,
            "mujoco_gl": os.environ["MUJOCO_GL"],
        }
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

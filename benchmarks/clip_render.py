"""How fast clips of queried segments are drawn, with and without shadows and multisampling.

Renders the same recorded Hopper-backflip segment (50 steps, 320x240) repeatedly with each setting in
one process, and prints the median milliseconds a frame and their ratio; also the time to encode the
animated WebP and the clip's size. The human teacher draws clips with shadows, reflections and
multisampling off (``ClipConfig(shadows=False)``).

    MUJOCO_GL=egl .venv/bin/python benchmarks/clip_render.py --out benchmarks/results/clip_render.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import pbrl_envs  # noqa: E402, F401
from pbrl_envs.human.render import ClipConfig, ClipRenderer  # noqa: E402


def main() -> None:
    """Measure and print (and optionally save) the rendering speeds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed renders of the segment per setting")
    parser.add_argument("--out", type=Path, help="write the numbers as JSON here")
    args = parser.parse_args()

    env = gym.make("PbRL/Hopper-backflip-oracle-v0", record_physics=True).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    states = env.segment_physics(200)

    ms_per_frame = {}
    for shadows in (True, False):
        renderer = ClipRenderer(env.simulator, ClipConfig(shadows=shadows))
        renderer.frames(states[:5])  # warm-up: context and buffers
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            renderer.frames(states)
            times.append((time.perf_counter() - start) / len(states) * 1000)
        ms_per_frame["shadows_on" if shadows else "shadows_off"] = statistics.median(times)
        renderer.close()

    renderer = ClipRenderer(env.simulator, ClipConfig())
    with tempfile.TemporaryDirectory() as directory:
        start = time.perf_counter()
        path = renderer.write_clip(states, Path(directory) / "clip.webp")
        clip_seconds = time.perf_counter() - start
        clip_kib = path.stat().st_size / 1024
    renderer.close()
    env.close()

    result = {
        "task": "Hopper-backflip",
        "frame": "320x240",
        "frames_per_clip": len(states),
        "median_ms_per_frame": ms_per_frame,
        "speedup_shadows_off": ms_per_frame["shadows_on"] / ms_per_frame["shadows_off"],
        "clip_seconds_shadows_off": clip_seconds,
        "clip_kib": clip_kib,
        "mujoco_gl": os.environ["MUJOCO_GL"],
    }
    on, off = ms_per_frame["shadows_on"], ms_per_frame["shadows_off"]
    print(f"ms a frame: shadows and multisampling {on:.1f}, off {off:.1f} -> {on / off:.1f}x faster")
    print(f"a 50-step clip, rendered and encoded: {clip_seconds:.2f} s, {clip_kib:.0f} KiB")
    if args.out:
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

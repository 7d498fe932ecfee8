"""What pbrl_envs costs on top of the simulators: steps/s side by side, and labels/s.

For each of the paper's six tasks this steps three envs with the same seeded random actions, interleaved
in rounds so that machine noise hits all of them alike:

- ``raw``: the suite's own Gymnasium env, as a user would make it without us
  (``gym.make("dm_control/walker-walk-v0")`` through shimmy; ``gym.make("Meta-World/MT1", env_name=...)``);
- ``bare``: the bare simulator (the dm_env / the Meta-World env class) stepped directly, no Gymnasium
  wrappers at all: a stricter, informational baseline;
- ``pbrl``: ``gym.make("PbRL/{Task}-mistake0.3-v0")``, which also records history and checks actions.

It prints median steps/s and the median of the per-round ratios (target: pbrl/raw >= 0.95), then labels/s
for 10,000 queries of H = 50 (one call, and 100 calls of 100). Run:

    MUJOCO_GL=egl python benchmarks/env_overhead.py --out benchmarks/results/env_overhead.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import pbrl_envs  # noqa: E402

STEPS = {"dm_control": 6000, "metaworld": 2000}


def raw_env(spec: pbrl_envs.TaskSpec) -> gym.Env:
    """The suite's own Gymnasium env of ``spec``."""
    if spec.source == "dm_control":
        import shimmy

        gym.register_envs(shimmy)
        domain, task = spec.native_id.split("/")
        return gym.make(f"dm_control/{domain}-{task}-v0")
    import metaworld

    gym.register_envs(metaworld)
    return gym.make("Meta-World/MT1", env_name=spec.native_id)


def bare_stepper(spec: pbrl_envs.TaskSpec) -> tuple[Callable[[np.ndarray], bool], Callable[[], None]]:
    """(step -> done, reset) of the bare simulator, without any Gymnasium wrapper."""
    if spec.source == "dm_control":
        from dm_control import suite

        domain, task = spec.native_id.split("/")
        env = suite.load(domain, task, task_kwargs={"random": 0})
        env.reset()
        return (lambda a: env.step(a).last()), env.reset
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    env = ALL_V3_ENVIRONMENTS[spec.native_id]()
    env._freeze_rand_vec, env._set_task_called, env.seeded_rand_vec = False, True, True
    env.seed(0)
    env.reset()

    def step(action: np.ndarray) -> bool:
        return env.step(action)[3]

    return step, env.reset


def gym_stepper(env: gym.Env) -> tuple[Callable[[np.ndarray], bool], Callable[[], None]]:
    """(step -> done, reset) of a Gymnasium env."""
    env.reset(seed=0)

    def step(action: np.ndarray) -> bool:
        _, _, terminated, truncated, _ = env.step(action)
        return terminated or truncated

    return step, env.reset


def steps_per_second(
    stepper: tuple[Callable[[np.ndarray], bool], Callable[[], None]], actions: np.ndarray
) -> float:
    """Step through ``actions`` (resetting at episode ends) and return steps/s."""
    step, reset = stepper
    start = time.perf_counter()
    for action in actions:
        if step(action):
            reset()
    return len(actions) / (time.perf_counter() - start)


def measure_task(task: str, rounds: int, scale: float) -> dict[str, Any]:
    """Median steps/s of raw, bare and pbrl envs of ``task``, and the median per-round ratios."""
    spec = pbrl_envs.tasks()[task]
    pbrl = gym.make(pbrl_envs.env_id(task, "mistake0.3"))
    steppers = {"raw": gym_stepper(raw_env(spec)), "bare": bare_stepper(spec), "pbrl": gym_stepper(pbrl)}
    space = pbrl.action_space
    rng = np.random.default_rng(0)
    n = int(STEPS[spec.source] * scale)
    speeds: dict[str, list[float]] = {name: [] for name in steppers}
    for round_index in range(rounds):
        actions = rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)
        order = list(steppers) if round_index % 2 == 0 else list(reversed(steppers))
        for name in order:
            speeds[name].append(steps_per_second(steppers[name], actions))
    ratio = lambda a, b: statistics.median(x / y for x, y in zip(speeds[a], speeds[b], strict=True))  # noqa: E731
    return {
        "task": task,
        "steps_per_round": n,
        "rounds": rounds,
        "median_steps_per_s": {name: statistics.median(v) for name, v in speeds.items()},
        "pbrl_over_raw": ratio("pbrl", "raw"),
        "pbrl_over_bare": ratio("pbrl", "bare"),
    }


def measure_labels(rounds: int) -> dict[str, Any]:
    """Labels/s for 10,000 queries of H = 50 on Walker-walk with a mistake teacher."""
    env = gym.make("PbRL/Walker-walk-mistake0.3-v0", feedback_budget=10**7)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(10_000):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        if terminated or truncated:
            env.reset()
    pbrl = env.unwrapped
    h = pbrl.segment_length

    def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
        episode = rng.integers(0, 10, size=(2, n))
        return episode * 1000 + rng.integers(0, 1000 - h + 1, size=(2, n))

    one_call, batched = [], []
    for _ in range(rounds):
        starts0, starts1 = pairs(10_000)
        start = time.perf_counter()
        pbrl.query(starts0, starts1)
        one_call.append(10_000 / (time.perf_counter() - start))
        start = time.perf_counter()
        for _ in range(100):
            pbrl.query(*pairs(100))
        batched.append(10_000 / (time.perf_counter() - start))
    return {
        "segment_length": h,
        "queries": 10_000,
        "rounds": rounds,
        "median_labels_per_s_one_call": statistics.median(one_call),
        "median_labels_per_s_100_calls_of_100": statistics.median(batched),
    }


def main() -> None:
    """Measure and print; optionally write the JSON results."""
    parser = argparse.ArgumentParser(description="pbrl_envs overhead over the raw simulators")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--scale", type=float, default=1.0, help="multiplies the steps per round")
    parser.add_argument("--tasks", default=",".join(pbrl_envs.PAPER_TASKS))
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    args = parser.parse_args()

    results = [measure_task(task, args.rounds, args.scale) for task in args.tasks.split(",")]
    labels = measure_labels(args.rounds)

    print(
        f"{'task':<16}{'raw steps/s':>13}{'bare steps/s':>14}{'pbrl steps/s':>14}"
        f"{'pbrl/raw':>10}{'pbrl/bare':>11}"
    )
    for r in results:
        s = r["median_steps_per_s"]
        print(
            f"{r['task']:<16}{s['raw']:>13.0f}{s['bare']:>14.0f}{s['pbrl']:>14.0f}"
            f"{r['pbrl_over_raw']:>10.3f}{r['pbrl_over_bare']:>11.3f}"
        )
    print(f"(medians over {args.rounds} interleaved rounds; target pbrl/raw >= 0.95)")
    print(
        f"labels/s, 10,000 queries of H={labels['segment_length']}: "
        f"{labels['median_labels_per_s_one_call']:.0f} in one call, "
        f"{labels['median_labels_per_s_100_calls_of_100']:.0f} in 100 calls of 100"
    )
    if args.out:
        payload = {
            "command": "MUJOCO_GL=egl python " + " ".join(sys.argv),
            "machine": {
                "platform": platform.platform(),
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
            },
            "threads": "single-threaded env stepping",
            "steps": results,
            "labels": labels,
        }
        with open(args.out, "w") as handle:
            json.dump(payload, handle, indent=2)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

r"""``pbrl-bench reward``: the reward-learning track's sweep, its state, its report and its learners.

    pbrl-bench reward run --learners pebble,rime,examples/third_party_reward_learner.py:LinearBT \\
        --tasks Walker-walk,Hammer --teachers mistake0.1,mistake0.3 --seeds 0-4 --out results/DIR
        [--labels 2000 --per-session 100 | --budget-steps 120000] [--heldout-pairs 5000 --clear-gap 0.5]
        [--policies random,sac:3000,sac:8000,sac:20000 --episodes 6 --action-noise 0.3 --pool-seed 0]
        [--cache DIR] [--snapshots DIR] [--preset cpu] [--backend local|ray] [--workers N]
        [--set LEARNER:KEY=VALUE]
    pbrl-bench reward run --sweep benchmarks/sweeps/reward.toml   # the same, from a TOML file
    pbrl-bench reward status results/DIR
    pbrl-bench reward report results/DIR [--rl RL_SWEEP_DIR ...] [--match LEARNER=ALGO]
    pbrl-bench reward list                                         # each learner, with its description

A sweep file holds the ``run`` options' keys (``learners``, ``tasks``, ``teachers``, ``seeds``, ``labels``,
``per_session``, ``budget_steps``, ``heldout_pairs``, ``clear_gap``, ``policies``, ``episodes``,
``action_noise``, ``pool_seed``, ``segment_length``, ``preset``, ``cache``, ``snapshots``, ``out``,
``backend``, ``workers``, ``threads``, ``ray_address``, ``cpus_per_cell``) and the table
``[overrides.LEARNER]`` (one learner's settings) or ``[settings]`` (every learner's, beneath its own; a
``--set *:KEY=VALUE``); options given on the command line win over the file. Errors are one line,
``pbrl-bench reward: error: ...``, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cli import _csv, _load_toml, by_full_name, list_entries, parse_set
from pbrl_envs.benchmark.settings import check_settings, int_at_least

_PLAN_KEYS = {
    "labels", "per_session", "budget_steps", "heldout_pairs", "clear_gap", "policies", "episodes",
    "action_noise",
    "pool_seed", "segment_length", "preset", "threads", "cache", "snapshots",
}  # fmt: skip
_RUN_KEYS = _PLAN_KEYS | {
    "learners", "tasks", "teachers", "seeds", "out", "backend", "workers", "ray_address", "cpus_per_cell",
    "overrides", "settings",
}  # fmt: skip
_LISTS = ("learners", "tasks", "teachers", "policies")
_SHARED_KEYS = ("seeds", "out", "backend", "workers", "threads", "ray_address", "cpus_per_cell", "overrides")
"""The keys the RL track's :func:`pbrl_envs.benchmark.settings.check_settings` checks."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pbrl-bench reward", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run (or resume) a reward sweep")
    run.add_argument("--sweep", type=Path, help="a TOML sweep file")
    for name, what in (("learners", "learner names, module:attr or file.py:Class"), ("tasks", "task names"),
                       ("teachers", "teacher specs (mistake0.3, skip0.1_mistake0.1, ...)"),
                       ("policies", "pool policies: random, linear, sac:STEPS or .npz paths")):  # fmt: skip
        run.add_argument(f"--{name}", type=_csv, help=f"comma-separated {what}")
    run.add_argument("--seeds", help="e.g. 0-4 or 0,2,7")
    for name, kind, what in (
        ("labels", int, "labels per cell (default 2000)"), ("per-session", int, "labels per session (100)"),
        ("budget-steps", int, "labels of the RL track: the protocol's for a run this long (cpu: 120000)"),
        ("heldout-pairs", int, "held-out pairs scored (5000)"),
        ("clear-gap", float, "clear pairs' gap in held-out return stds (0.5)"),
        ("episodes", int, "pool episodes per policy (6)"), ("action-noise", float, "pool action noise (0.3)"),
        ("pool-seed", int, "the pools' seed (0)"), ("segment-length", int, "steps per segment (the task's)"),
        ("preset", str, "size preset handed to the learners (cpu)"), ("cache", str, "the pool cache folder"),
        ("snapshots", str, "the folder of the sac:STEPS snapshots (CACHE/snapshots)"),
        ("out", Path, "the sweep's folder"), ("backend", str, "local (default) or ray"),
        ("workers", int, "parallel cells of the local backend"), ("threads", int, "torch threads a cell"),
        ("ray-address", str, "the Ray cluster to join"), ("cpus-per-cell", float, "Ray num_cpus a cell"),
    ):  # fmt: skip
        run.add_argument(f"--{name}", type=kind, help=what)
    run.add_argument("--set", action="append", default=[], metavar="LEARNER:KEY=VALUE",
                     help="a learner setting, e.g. rime:reward.max_epochs=10; repeatable")  # fmt: skip
    run.add_argument("--retry-failed", action="store_true", help="rerun the cells that crashed last time")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    status = commands.add_parser("status", help="finished / failed / invalid / pending cells")
    status.add_argument("out", type=Path, metavar="OUT")
    report = commands.add_parser("report", help="write report.md and agreement_vs_noise.png")
    report.add_argument("out", type=Path, metavar="OUT")
    report.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    report.add_argument("--rl", action="append", default=[], type=Path, metavar="DIR",
                        help="an RL sweep folder to rank-correlate with (repeatable)")  # fmt: skip
    report.add_argument("--match", action="append", default=[], metavar="LEARNER=ALGO",
                        help="a learner's RL algorithm (repeatable; e.g. rime=rime-no-ws)")  # fmt: skip
    commands.add_parser("list", help="the registered reward learners")
    return parser


def _checks() -> dict[str, Any]:
    def share(value: Any) -> str | None:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and value >= 0
        return None if ok else "a number >= 0"

    def names(value: Any) -> str | None:
        ok = isinstance(value, list) and value and all(isinstance(v, str) and v.strip() for v in value)
        return None if ok else "a non-empty list of names (or one comma-separated string)"

    return {"labels": int_at_least(1), "per_session": int_at_least(1), "heldout_pairs": int_at_least(1),
            "budget_steps": int_at_least(1),
            "episodes": int_at_least(3), "pool_seed": int_at_least(0), "segment_length": int_at_least(1),
            "clear_gap": share, "action_noise": share, "learners": names, "tasks": names, "teachers": names,
            "policies": names,
            "settings": lambda v: None if isinstance(v, dict) else "a table of KEY = VALUE"}  # fmt: skip


def _check(settings: dict[str, Any], source: str | None) -> None:
    """The RL track's checks of the shared keys, then this track's; one line naming the field."""
    shared = {k: v for k, v in settings.items() if k in _SHARED_KEYS}
    check_settings(shared, source)
    for name, check in _checks().items():
        if name in settings and (allowed := check(settings[name])) is not None:
            field = f"{source}: {name}" if source is not None else f"--{name.replace('_', '-')}"
            raise ValueError(f"{field} must be {allowed}, got {settings[name]!r}")


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    settings: dict[str, Any] = {}
    if args.sweep:
        settings = _load_toml(args.sweep)
        unknown = sorted(set(settings) - _RUN_KEYS)
        if unknown:
            raise ValueError(
                f"{args.sweep}: unknown key(s) {unknown}; allowed: {', '.join(sorted(_RUN_KEYS))}"
            )
        for key in _LISTS:
            if isinstance(settings.get(key), str):
                settings[key] = _csv(settings[key])
        _check(settings, str(args.sweep))
    for key in _RUN_KEYS - {"overrides"}:
        value = getattr(args, key, None)
        if value is not None:
            _check({key: value}, None)
            settings[key] = value
    overrides = {learner: dict(values) for learner, values in settings.get("overrides", {}).items()}
    for item in args.set:
        learner, key, value = parse_set(item)
        if learner == "*":
            settings.setdefault("settings", {})[key] = value
        else:
            overrides.setdefault(learner, {})[key] = value
    missing = [k for k in ("learners", "tasks", "teachers", "seeds", "out") if k not in settings]
    if missing:
        raise ValueError(f"missing {', '.join(missing)} (give them as options or in the --sweep file)")
    settings["overrides"] = by_full_name(overrides, settings["learners"], "learners")
    return settings


def _run(args: argparse.Namespace) -> int:
    from pbrl_envs.benchmark.sweep import parse_seeds
    from pbrl_envs.reward_track.cells import RewardPlan
    from pbrl_envs.reward_track.sweep import RewardSweep

    s = _settings(args)
    plan = RewardPlan(**{k: (tuple(v) if k == "policies" else v) for k, v in s.items() if k in _PLAN_KEYS},
                      overrides=s["overrides"], settings=s.get("settings", {}))  # fmt: skip
    sweep = RewardSweep(s["learners"], s["tasks"], s["teachers"], parse_seeds(s["seeds"]), plan)
    summary = sweep.run(
        s["out"], backend=s.get("backend", "local"), workers=s.get("workers"), retry_failed=args.retry_failed,
        ray_address=s.get("ray_address"), cpus_per_cell=s.get("cpus_per_cell", 1.0), progress=not args.quiet,
    )  # fmt: skip
    done = f"{summary.finished} finished, {summary.failed} failed, {summary.skipped} skipped (done before)"
    print(f"{s['out']}: {done}")
    for key, error in summary.errors.items():
        print(f"  failed: {key}: {error}  (rerun with --retry-failed)")
    return 1 if summary.errors else 0


def _status(out: Path) -> int:
    from pbrl_envs.reward_track.records import cell_state, read_reward_record
    from pbrl_envs.reward_track.sweep import recorded_cells

    counts: dict[str, int] = {}
    for cell in recorded_cells(out):
        state = cell_state(out, cell)
        counts[state] = counts.get(state, 0) + 1
        why = ""
        if state == "invalid":
            record = out / "cells" / cell.key / "record.json"
            why = f"  ({record}: {read_reward_record(record)[1]}; a rerun runs it again)"
        print(f"{state:<9} {cell.key}{why}")
    print(", ".join(f"{n} {state}" for state, n in sorted(counts.items())))
    return 0


def _report(args: argparse.Namespace) -> int:
    from pbrl_envs.reward_track.records import read_records
    from pbrl_envs.reward_track.report import write_report

    match = {}
    for item in args.match:
        learner, equals, algo = item.partition("=")
        if not equals or not learner.strip() or not algo.strip():
            raise ValueError(f"--match {item!r}: give LEARNER=ALGO, e.g. rime=rime-no-ws")
        match[learner.strip()] = algo.strip()
    for record, problem in read_records(args.out)[1].items():
        print(f"pbrl-bench reward: left out {record}: {problem}", file=sys.stderr)
    print(f"wrote {write_report(args.out, seed=args.seed, rl=args.rl, match=match)}")
    return 0


def _list() -> int:
    from pbrl_envs.reward_track.learner import available_learners, describe, load_learner

    return list_entries(available_learners(), load_learner, describe, 12)


def main(argv: Sequence[str] | None = None) -> int:
    """``pbrl-bench reward ...`` (``pbrl-bench`` hands its arguments after ``reward`` here)."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "status":
            return _status(args.out)
        if args.command == "report":
            return _report(args)
        return _list()
    except (ValueError, FileNotFoundError) as error:
        print(f"pbrl-bench reward: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

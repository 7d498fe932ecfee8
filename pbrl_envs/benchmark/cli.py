r"""``pbrl-bench``: run a sweep, see its state, write its report, list the algorithms.

    pbrl-bench run --algos rime,pebble --envs PbRL/Walker-walk-mistake0.3-v0,PbRL/Hammer-mistake0.2-v0 \\
        --seeds 0-4 --preset cpu --out results/DIR [--backend local|ray] [--ray-address ADDR]
    pbrl-bench run --sweep benchmarks/sweeps/walker_cpu.toml      # the same, from a TOML file
    pbrl-bench status results/DIR
    pbrl-bench report results/DIR
    pbrl-bench report results/DIR --with results/REUSED --with before=results/OLD
    pbrl-bench report results/DIR --overhead before=results/OLD.json --overhead results/NEW.json
    pbrl-bench list                                   # each algorithm, with its one-line description
    pbrl-bench reward run|status|report|list ...      # the reward-learning track (pbrl_envs.reward_track)

A sweep file holds the same keys as the ``run`` options (``algos``, ``envs``, ``seeds``, ``preset``,
``steps``, ``eval_every``, ``eval_episodes``, ``heldout_pairs``, ``out``, ``backend``, ``workers``,
``threads``, ``device``, ``ray_address``, ``cpus_per_cell``, ``gpus_per_cell``), plus the tables
``[env_kwargs]`` and ``[overrides.ALGO]``; options given on the command line win over the file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pbrl_envs import __version__
from pbrl_envs.benchmark.cell import PRESET_SCHEDULES, Cell, RunPlan
from pbrl_envs.benchmark.heldout import HELDOUT_PAIRS
from pbrl_envs.benchmark.overhead import OVERHEAD_TARGET
from pbrl_envs.benchmark.records import read_record
from pbrl_envs.benchmark.settings import check_settings
from pbrl_envs.benchmark.sweep import BACKENDS, Sweep, cell_state, parse_seeds, read_records, recorded_cells

_RUN_KEYS = {
    "algos", "envs", "seeds", "preset", "steps", "eval_every", "eval_episodes", "heldout_pairs", "out",
    "backend", "workers", "threads", "device", "ray_address", "cpus_per_cell", "gpus_per_cell", "env_kwargs",
    "overrides",
}  # fmt: skip


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pbrl-bench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run (or resume) a sweep")
    run.add_argument("--sweep", type=Path, help="a TOML sweep file")
    run.add_argument("--algos", type=_csv, help="comma-separated algorithm names or module:attr")
    run.add_argument("--envs", type=_csv, help="comma-separated PbRL/... ids")
    run.add_argument("--seeds", help="e.g. 0-4 or 0,2,7")
    run.add_argument("--preset", choices=list(PRESET_SCHEDULES), help="size preset (default cpu)")
    run.add_argument("--steps", type=int, help="env steps per run (default: the preset's)")
    run.add_argument("--eval-every", type=int, help="training steps between evaluations")
    run.add_argument("--eval-episodes", type=int, help="episodes per evaluation")
    run.add_argument(
        "--heldout-pairs", type=int,
        help=f"held-out pairs per measurement of a learned reward (default {HELDOUT_PAIRS}; 0: none)",
    )  # fmt: skip
    run.add_argument("--out", type=Path, help="the sweep's folder")
    run.add_argument("--backend", choices=BACKENDS, help="local (default) or ray")
    run.add_argument("--workers", type=int, help="parallel cells of the local backend")
    run.add_argument("--threads", type=int, help="torch threads per cell (default 1)")
    run.add_argument("--device", help="torch device per cell (default cpu)")
    run.add_argument("--ray-address", help="the Ray cluster to join (default: a local Ray instance)")
    run.add_argument("--cpus-per-cell", type=float, help="Ray num_cpus per cell (default 1)")
    run.add_argument("--gpus-per-cell", type=float, help="Ray num_gpus per cell (default 0)")
    run.add_argument(
        "--set", action="append", default=[], metavar="ALGO:KEY=VALUE",
        help="an algorithm setting, e.g. rime:reward.max_epochs=10 or path/algo.py:Class:key=3 (split at the "
        "last ':' before '='; ALGO may be the report's short name; VALUE is JSON or a string); repeatable",
    )  # fmt: skip
    run.add_argument("--retry-failed", action="store_true", help="rerun the cells that crashed last time")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    status = commands.add_parser("status", help="finished / failed / pending cells of a sweep")
    status.add_argument("out", type=Path, metavar="OUT", help="the sweep's folder (run's --out)")
    report = commands.add_parser("report", help="write report.md and figures for a sweep")
    report.add_argument("out", type=Path, metavar="OUT", help="the sweep's folder (run's --out)")
    report.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    report.add_argument(
        "--with", dest="include", action="append", default=[], metavar="[TAG=]DIR",
        help="another sweep folder whose records join OUT's (a reused row); TAG=DIR names its algorithms "
        "'algo (TAG)', to set two versions side by side; repeatable",
    )  # fmt: skip
    report.add_argument(
        "--overhead", action="append", default=[], metavar="[TAG=]FILE",
        help=f"a benchmarks/agent_overhead.py --out file, shown against the {OVERHEAD_TARGET} target; "
        "repeatable",
    )  # fmt: skip
    commands.add_parser("list", help="the registered algorithms")
    reward = commands.add_parser("reward", add_help=False, help="the reward-learning track: run, status, "
                                 "report, list (pbrl-bench reward --help)")  # fmt: skip
    reward.add_argument("arguments", nargs=argparse.REMAINDER,
                        help="the track's command and its options (pbrl-bench reward --help)")
    return parser


def _load_toml(path: Path) -> dict[str, Any]:
    """The TOML file at ``path`` as a dict; a one-line error if it does not parse."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path} is not valid TOML: {error}") from None


def _load_sweep_file(path: Path) -> dict[str, Any]:
    data = _load_toml(path)
    unknown = sorted(set(data) - _RUN_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; allowed: {', '.join(sorted(_RUN_KEYS))}")
    for key in ("algos", "envs"):
        if isinstance(data.get(key), str):
            data[key] = _csv(data[key])
    check_settings(data, str(path))
    return data


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    settings = _load_sweep_file(args.sweep) if args.sweep else {}
    for key in _RUN_KEYS - {"env_kwargs", "overrides"}:
        value = getattr(args, key, None)
        if value is not None:
            check_settings({key: value})
            settings[key] = value
    overrides = {algo: dict(values) for algo, values in settings.get("overrides", {}).items()}
    for item in args.set:
        algo, key, value = parse_set(item)
        overrides.setdefault(algo, {})[key] = value
    missing = [k for k in ("algos", "envs", "seeds", "out") if k not in settings]
    if missing:
        raise ValueError(f"missing {', '.join(missing)} (give them as options or in the --sweep file)")
    settings["overrides"] = by_full_name(overrides, settings["algos"], "algos")
    return settings


def parse_set(item: str) -> tuple[str, str, Any]:
    """``(algo, key, value)`` of a ``--set ALGO:KEY=VALUE``: split at the last ``:`` before the ``=``.

    So ``ALGO`` may hold colons itself (``module:attr``, ``path/algo.py:Class``); ``VALUE`` is JSON, or a
    string where it is not.

    Example:
        >>> parse_set("examples/third_party_algorithm.py:PrefSAC:epochs=5")
        ('examples/third_party_algorithm.py:PrefSAC', 'epochs', 5)
        >>> parse_set("rime:reward.loss=mae")
        ('rime', 'reward.loss', 'mae')
    """
    assignment, equals, value = item.partition("=")
    algo, colon, key = assignment.rpartition(":")
    if not (colon and equals and algo and key):
        raise ValueError(f"bad --set {item!r}: use ALGO:KEY=VALUE, e.g. rime:reward.max_epochs=10")
    return algo, key, _value(value)


def by_full_name(
    overrides: dict[str, dict[str, Any]], names: list[str], kind: str
) -> dict[str, dict[str, Any]]:
    """``overrides`` keyed by the full ``names`` (of ``--algos`` or ``--learners``), given full or displayed.

    ``kind`` names the list in the error.

    Raises:
        ValueError: For settings of a name that is not among ``names``.
    """
    from pbrl_envs.benchmark.report import display_names

    full = {short: name for name, short in display_names(names).items()}
    out: dict[str, dict[str, Any]] = {}
    for given, values in overrides.items():
        name = given if given in names else full.get(given)
        if name is None:
            raise ValueError(f"settings for {given!r}, which is not among the {kind} {names}")
        out.setdefault(name, {}).update(values)
    return out


def _run(args: argparse.Namespace) -> int:
    s = _settings(args)
    plan = RunPlan(
        preset=s.get("preset", "cpu"), steps=s.get("steps"), eval_every=s.get("eval_every"),
        eval_episodes=s.get("eval_episodes"), overrides=s["overrides"], env_kwargs=s.get("env_kwargs", {}),
        threads=s.get("threads", 1), device=s.get("device", "cpu"),
        heldout_pairs=s.get("heldout_pairs", HELDOUT_PAIRS),
    )  # fmt: skip
    sweep = Sweep(s["algos"], s["envs"], parse_seeds(s["seeds"]), plan)
    summary = sweep.run(
        s["out"], backend=s.get("backend", "local"), workers=s.get("workers"), retry_failed=args.retry_failed,
        ray_address=s.get("ray_address"), cpus_per_cell=s.get("cpus_per_cell", 1.0),
        gpus_per_cell=s.get("gpus_per_cell", 0.0), progress=not args.quiet,
    )  # fmt: skip
    print(
        f"{s['out']}: {summary.finished} finished, {summary.failed} failed, "
        f"{summary.skipped} skipped (done before)"
    )
    for key, error in summary.errors.items():
        print(f"  failed: {key}: {error}  (rerun with --retry-failed)")
    return 1 if summary.errors else 0


def _status(out: Path) -> int:
    counts: dict[str, int] = {}
    for cell in recorded_cells(out):  # imports no algorithm: works from any folder
        state = cell_state(out, cell)
        counts[state] = counts.get(state, 0) + 1
        print(f"{state:<9} {cell.key}{_invalid_reason(out, cell) if state == 'invalid' else ''}")
    print(", ".join(f"{n} {state}" for state, n in sorted(counts.items())))
    return 0


def _invalid_reason(out: Path, cell: Cell) -> str:
    record = out / "cells" / cell.key / "record.json"
    return f"  ({record}: {read_record(record, dataclasses.asdict(cell))[1]}; a rerun runs it again)"


def list_entries(
    entries: Mapping[str, str], load: Callable[[str], Any], describe: Callable[[Any], str], width: int
) -> int:
    """Print a line per registered entry (``name -> target``): its description, or why it cannot load.

    Names are padded to ``width``, or to the longest name where one is longer.
    """
    width = max([width, *map(len, entries)])
    for name, target in entries.items():
        try:
            text = describe(load(name))
        except Exception as error:  # noqa: BLE001  (a broken third-party package must not hide the rest)
            text = f"(cannot load: {type(error).__name__}: {error})"
        print(f"{name:<{width}} {text}  [{target}]")
    return 0


def _list() -> int:
    from pbrl_envs.benchmark.registry import available_algorithms, describe, load_algorithm

    return list_entries(available_algorithms(), load_algorithm, describe, 14)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``pbrl-bench`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["reward"]:  # its own parser, so that its options and --help are its own
        from pbrl_envs.reward_track.cli import main as reward_main

        return reward_main(argv[1:])
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "status":
            return _status(args.out)
        if args.command == "report":
            from pbrl_envs.benchmark.report import source, write_report
            from pbrl_envs.benchmark.sweep import RL_GRID, read_definition, refuse_reward_sweep

            refuse_reward_sweep(args.out)
            read_definition(args.out, RL_GRID)  # checked here: the report reads its order of algorithms
            for folder in [args.out, *(source(spec)[0] for spec in args.include)]:
                for record, problem in read_records(folder)[1].items():
                    print(f"pbrl-bench: left out {record}: {problem}", file=sys.stderr)
            path = write_report(args.out, seed=args.seed, include=args.include, overhead=args.overhead)
            print(f"wrote {path}")
            return 0
        return _list()
    except (ValueError, FileNotFoundError) as error:
        print(f"pbrl-bench: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    from pbrl_envs.extras import run_console_script

    sys.exit(run_console_script("pbrl-bench", main))

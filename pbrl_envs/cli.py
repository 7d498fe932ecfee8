r"""``pbrl-envs``: preference datasets from the command line.

    pbrl-envs export RUN_DIR --out prefs.npz [--minari DIR] [--include-truth] [--episodes pairs|all]
    pbrl-envs generate --task Walker-walk --policy random --teacher mistake0.3 --num-pairs 1000 \\
        --episodes 10 --seed 0 --out DIR [--include-truth]
    pbrl-envs --version

``export`` writes a ``rime-train`` run directory's (or a ``pbrl-bench`` cell's ``work/``) pairs in the
shared format, and with ``--minari DIR`` the transitions behind them as a Minari dataset in DIR.
``generate`` makes an offline dataset (:func:`pbrl_envs.datasets.generate`); its options are the fields
of :class:`pbrl_envs.datasets.OfflineSpec`.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
import typing
from collections.abc import Sequence
from pathlib import Path

from pbrl_envs import __version__
from pbrl_envs.extras import MissingExtra, run_console_script


def _field_help() -> dict[str, str]:
    from pbrl_envs.datasets import OfflineSpec

    doc = inspect.getdoc(OfflineSpec) or ""
    section = doc.split("Attributes:", 1)[1]
    found = re.findall(r"^\s{4}(\w+): (.+?)(?=^\s{4}\w+:|\Z)", section, flags=re.M | re.S)
    return {name: " ".join(text.replace("``", "").replace(":func:", "").split()) for name, text in found}


def _parser() -> argparse.ArgumentParser:
    from pbrl_envs.datasets import OfflineSpec

    parser = argparse.ArgumentParser(prog="pbrl-envs", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    export = commands.add_parser("export", help="write a run directory's preferences as a dataset")
    options = {
        "run_dir": "a rime-train run directory (or a pbrl-bench cell's work/) with a checkpoint",
        "--out": "the .npz file to write",
        "--minari": "also write the transitions behind the pairs as a Minari dataset in DIR",
        "--dataset-id": "the Minari dataset's id (default pbrl/TASK/RUN-v0)",
        "--episodes": "Minari: only the episodes the pairs lie in (pairs, the default) or every held one",
        "--include-truth": "add the evaluation-only rational labels, corrupted flags and true rewards",
    }
    export.add_argument("run_dir", type=Path, metavar="RUN_DIR", help=options["run_dir"])
    export.add_argument("--out", type=Path, required=True, help=options["--out"])
    export.add_argument("--minari", type=Path, metavar="DIR", help=options["--minari"])
    export.add_argument("--dataset-id", help=options["--dataset-id"])
    export.add_argument("--episodes", choices=("pairs", "all"), default="pairs", help=options["--episodes"])
    export.add_argument("--include-truth", action="store_true", help=options["--include-truth"])

    generate = commands.add_parser("generate", help="make an offline preference dataset with known noise")
    helps, hints = _field_help(), typing.get_type_hints(OfflineSpec)
    for f in dataclasses.fields(OfflineSpec):
        flag = "--" + f.name.replace("_", "-")
        hint = hints[f.name]
        if hint is bool:
            generate.add_argument(flag, action="store_true", help=helps.get(f.name, ""))
            continue
        kind = next((t for t in (int, float, str) if t in (hint, *typing.get_args(hint))), str)
        required = f.default is dataclasses.MISSING
        shown = "" if f.default in (None, dataclasses.MISSING) else f" [{f.default}]"
        generate.add_argument(
            flag, type=kind, required=required, default=None if required else f.default, dest=f.name,
            help=helps.get(f.name, "") + shown,
        )  # fmt: skip
    generate.add_argument("--out", type=Path, required=True, help="folder to write prefs.npz and minari/ in")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pbrl-envs``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    from pbrl_envs.datasets import OfflineSpec, export_preferences, generate, load_dataset

    try:
        if args.command == "export":
            path = export_preferences(
                args.run_dir, args.out, include_truth=args.include_truth, minari_root=args.minari,
                dataset_id=args.dataset_id, episodes=args.episodes,
            )  # fmt: skip
            data = load_dataset(path)
            where = f"; Minari dataset {data['minari_dataset']} in {args.minari}" if args.minari else ""
            print(f"wrote {path}: {len(data['labels'])} pairs{where}")
        else:
            names = [f.name for f in dataclasses.fields(OfflineSpec)]
            made = generate(OfflineSpec(**{name: getattr(args, name) for name in names}), args.out)
            ties = f", {100 * made.ties:.1f}% ties by the equal teacher (its rule, not corruption)"
            print(
                f"wrote {made.pairs_path}: {args.num_pairs} pairs over {made.steps} steps, "
                f"{100 * made.corrupted:.1f}% of the answered labels corrupted{ties if made.ties else ''}; "
                f"Minari dataset {made.dataset_id} in {made.minari_root} "
                f"(MINARI_DATASETS_PATH={made.minari_root})"
            )
    except MissingExtra:
        raise  # one line, by the console script (pbrl_envs.extras.run_console_script)
    except (ValueError, FileNotFoundError, ImportError) as error:
        parser.error(str(error))
    return 0


if __name__ == "__main__":
    sys.exit(run_console_script("pbrl-envs", main))

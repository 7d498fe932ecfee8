r"""``pbrl-label``: people label the segment pairs that training runs with ``teacher="human"`` ask about.

    pbrl-label add-labeller --dir LABEL_DIR NAME     # prints NAME's token and page address, once
    pbrl-label serve --dir LABEL_DIR [--host 127.0.0.1] [--port 8765] [--lease-s 300]
    pbrl-label status --dir LABEL_DIR
    pbrl-label export --dir LABEL_DIR --out prefs.npz [--run RUN] [--include-unlabelled]

A run attaches itself to LABEL_DIR at its first query (``human={"label_dir": ...}`` in ``gym.make``, or
``$PBRL_LABEL_DIR``); the page shows the pairs of every attached run, shuffled together.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from pbrl_envs import __version__
from pbrl_envs.human.store import LEASE_SECONDS, LabelStore


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pbrl-label", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    add = commands.add_parser("add-labeller", help="register a labeller and print their token")
    add.add_argument("name", help="the labeller's name (letters, digits, '_.@+-')")
    serve = commands.add_parser("serve", help="serve the labelling page")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (127.0.0.1: this machine only)")
    serve.add_argument("--port", type=int, default=8765, help="port (8765; 0 picks a free one)")
    serve.add_argument(
        "--lease-s",
        type=float,
        default=LEASE_SECONDS,
        help=f"seconds a pair shown to one labeller is kept from the others ({LEASE_SECONDS:g})",
    )
    commands.add_parser("status", help="runs attached to the directory and their progress")
    export = commands.add_parser("export", help="write the collected preferences as a .npz dataset")
    export.add_argument("--out", type=Path, required=True, help="the .npz file to write")
    export.add_argument("--run", help="only this run (default: every run)")
    export.add_argument("--include-unlabelled", action="store_true", help="keep unanswered pairs (NaN)")
    for command in (add, serve, export, commands.choices["status"]):
        command.add_argument("--dir", type=Path, required=True, help="the labelling directory")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pbrl-label``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "add-labeller":
            token = LabelStore(args.dir).add_labeller(args.name)
            print(f"labeller {args.name!r} added to {args.dir}. Their token (shown only now):\n{token}")
            print(
                f"page, once 'pbrl-label serve --dir {args.dir}' runs: http://127.0.0.1:8765/?token={token}"
            )
        elif args.command == "serve":
            from pbrl_envs.human.server import serve

            serve(args.dir, host=args.host, port=args.port, lease_s=args.lease_s)
        elif args.command == "status":
            _print_status(LabelStore(args.dir, create=False))
        else:
            from pbrl_envs.human.export import write_dataset

            store = LabelStore(args.dir, create=False)
            path = write_dataset(store, args.out, run=args.run, include_unlabelled=args.include_unlabelled)
            print(f"wrote {path}")
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    return 0


def _print_status(store: LabelStore) -> None:
    print(f"{store.directory}: labellers {', '.join(store.labellers()) or '(none yet: add-labeller)'}")
    for run in store.runs():
        only = f", only {run['labeller']}" if run["labeller"] else ""
        print(
            f"  run {run['number']} {run['run']} ({run['env_id']}{only}): {run['labelled']}/{run['pairs']} "
            f"pairs answered over {run['sessions']} sessions"
        )


if __name__ == "__main__":
    from pbrl_envs.extras import run_console_script

    sys.exit(run_console_script("pbrl-label", main))

"""``rime-train``: the command line, generated from the config dataclasses.

Every field of every section is an option ``--section.field VALUE`` (``none`` for an optional field,
``true``/``false`` for switches, ``256,256`` for layer sizes); the help text is the field's line in its
class's ``Attributes:`` docstring. Values apply in the order preset, then ``--algo``'s switches, then the
``--section.field`` options.

Examples::

    rime-train --env PbRL/Walker-walk-mistake0.3-v0 --algo rime --preset cpu --seed 0
    rime-train --env PbRL/Hammer-mistake0.3-v0 --algo pebble-adt --preset paper --denoise.adt_drop_max 0.2
    rime-train --resume runs/PbRL_Walker-walk-mistake0.3-v0__rime__s0__20250101-120000
    rime-train --resume RUN_DIR --restart   # a run killed before its first checkpoint: again from step 0
"""

from __future__ import annotations

import argparse
import inspect
import json
import re
import sys
import types
import typing
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym

from pbrl_envs import __version__
from rime_agent.config import SECTIONS, RIMEConfig
from rime_agent.run_dir import set_aside_outputs
from rime_agent.variants import ALGORITHMS, PRESETS

_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def field_help(cls: type) -> dict[str, str]:
    """Each field's description from the ``Attributes:`` section of ``cls``'s docstring."""
    doc = inspect.getdoc(cls) or ""
    section = doc.split("Attributes:", 1)[1] if "Attributes:" in doc else ""
    return dict(re.findall(r"^\s{4}(\w+): (.+)$", section, flags=re.MULTILINE))


def parse_value(text: str, hint: Any, name: str) -> Any:
    """Convert command-line ``text`` to the type ``hint`` of field ``name``.

    Raises:
        ValueError: Naming the option, the bad text and what is allowed.
    """
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if type(None) in options and text.lower() in ("none", "null"):
        return None
    for option in (o for o in options if o is not type(None)):
        if typing.get_origin(option) is Literal:
            return text  # RIMEConfig checks it against the allowed values
        if option is bool:
            if text.lower() in _TRUE + _FALSE:
                return text.lower() in _TRUE
            raise ValueError(f"--{name} takes true or false, got {text!r}")
        if typing.get_origin(option) is tuple:
            try:
                return tuple(int(v) for v in text.replace(" ", "").strip("[]()").split(",") if v)
            except ValueError:
                raise ValueError(
                    f"--{name} takes comma-separated ints such as 256,256, got {text!r}"
                ) from None
        try:
            return option(text)
        except ValueError:
            raise ValueError(
                f"--{name} takes a{'n' if option is int else ''} {option.__name__}, got {text!r}"
            ) from None
    raise ValueError(f"--{name}: cannot parse {text!r}")


class _Parser(argparse.ArgumentParser):
    """A parser whose errors are one line, ``rime-train: error: ...``.

    The usage of every config option (about 50 lines) is for ``--help``, not printed above the error.
    """

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser: the run options, then one option per config field."""
    parser = _Parser(
        prog="rime-train",
        description="Train RIME, PEBBLE, an ablation or a robust-training baseline on a PbRL/... env.",
        epilog="Config options default to the preset's value; [base: X] is the value before any preset.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--env", help="env id, e.g. PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--algo", default="rime", choices=list(ALGORITHMS), help="algorithm variant (rime)")
    parser.add_argument("--preset", default="cpu", choices=list(PRESETS), help="starting config (cpu)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (0; seed 0 stays 0)")
    parser.add_argument("--run-dir", type=Path, help="run directory (default: a new one under --run.root)")
    parser.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a killed run from its checkpoint"
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="with --resume: train the run again from step 0 (its earlier files move to RUN_DIR/restart-N/)",
    )
    parser.add_argument(
        "--env-kwargs",
        type=_json_object,
        default={},
        metavar="JSON",
        help='gym.make keyword arguments, e.g. \'{"human": {"label_dir": "labels", "labeller": "alice"}}\'',
    )
    for section, cls in SECTIONS.items():
        group = parser.add_argument_group(f"{section} ({cls.__name__})")
        hints, helps = typing.get_type_hints(cls), field_help(cls)
        for f in fields(cls):
            hint = hints[f.name]
            choices = next(
                (typing.get_args(o) for o in _options(hint) if typing.get_origin(o) is Literal), None
            )
            group.add_argument(
                f"--{section}.{f.name}",
                dest=f"{section}.{f.name}",
                default=argparse.SUPPRESS,
                choices=choices,
                metavar="VALUE" if choices is None else None,
                help=f"{helps.get(f.name, '')} [base: {f.default}]",
            )
    return parser


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON ({error}): {text!r}") from error
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object of gym.make keyword arguments, got {text!r}")
    return value


def env_kwargs_for(env_id: str, algo: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs``, with the algorithm noted on a human-teacher run (kept for export, never shown)."""
    if "-human-" not in env_id:
        return env_kwargs
    human = dict(env_kwargs.get("human") or {})
    human.setdefault("algorithm", algo)
    return {**env_kwargs, "human": human}


def _check_run_dir(run_dir: Path) -> None:
    """Refuse a ``--run-dir`` that is a file, lies under one, or already holds a run."""
    if (run_dir / "config.json").exists():
        raise ValueError(f"--run-dir {run_dir} already holds a run; use --resume {run_dir}")
    existing = next(p for p in (run_dir, *run_dir.parents) if p.exists())
    if not existing.is_dir():
        where = "is a file" if existing == run_dir else f"lies under {existing}, which is a file"
        raise ValueError(f"--run-dir {run_dir} {where}; give a directory (it is created if missing)")


def _check_env_kwargs(env_kwargs: dict[str, Any]) -> None:
    """Refuse ``--env-kwargs`` that neither ``gym.make`` nor :class:`pbrl_envs.PbRLEnv` takes."""
    from pbrl_envs import PbRLEnv

    taken = {
        name
        for function in (PbRLEnv.__init__, gym.make)
        for name, parameter in inspect.signature(function).parameters.items()
        if parameter.kind in (parameter.KEYWORD_ONLY, parameter.POSITIONAL_OR_KEYWORD)
    } - {"self", "id", "task", "kwargs"}
    unknown = sorted(set(env_kwargs) - taken)
    if unknown:
        listed = ", ".join(map(repr, unknown))
        raise ValueError(f"--env-kwargs: PbRL envs take no {listed}; allowed: {', '.join(sorted(taken))}")


def _options(hint: Any) -> tuple[Any, ...]:
    return typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)


def config_from_args(args: argparse.Namespace) -> RIMEConfig:
    """The config of parsed arguments: preset, algorithm, then the ``--section.field`` overrides."""
    config = RIMEConfig.preset(args.preset, algo=args.algo)
    overrides = {}
    for key, text in _overrides(args).items():
        section, _, name = key.partition(".")
        overrides[key] = parse_value(text, typing.get_type_hints(SECTIONS[section])[name], key)
    return config.override(overrides)


_SAVED_FLAGS = ("--algo", "--preset", "--seed", "--run-dir")
"""Options with defaults that a resumed run takes from its saved config instead."""


def _overrides(args: argparse.Namespace) -> dict[str, str]:
    return {k: v for k, v in vars(args).items() if "." in k}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rime-train``; returns the exit status."""
    from rime_agent.agent import RIME

    parser = build_parser()
    tokens = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(tokens)
    try:
        if args.restart and args.resume is None:
            parser.error("--restart goes with --resume RUN_DIR")
        if args.resume is not None:
            given = [f"--{k}" for k in _overrides(args)] + (["--env"] if args.env else [])
            given += ["--env-kwargs"] if args.env_kwargs else []
            given += [f for f in _SAVED_FLAGS if any(t == f or t.startswith(f"{f}=") for t in tokens)]
            if given:
                parser.error(f"--resume continues a run with its saved config; drop {' '.join(given)}")
            if not (args.resume / "config.json").exists():
                parser.error(f"--resume {args.resume}: no config.json there, so it is not a run directory")
            if args.restart:
                moved = set_aside_outputs(args.resume)
                kept = f"; its earlier files are in {moved}" if moved is not None else ""
                print(f"rime-train: --restart: training {args.resume} again from step 0{kept}")
            agent = RIME.resume(args.resume, restart=args.restart)
        else:
            if not args.env:
                parser.error("--env is required (or --resume RUN_DIR)")
            config = config_from_args(args)
            if args.run_dir is not None:
                _check_run_dir(args.run_dir)
            env_kwargs = env_kwargs_for(args.env, args.algo, args.env_kwargs)
            _check_env_kwargs(env_kwargs)
            agent = RIME(args.env, config, seed=args.seed, run_dir=args.run_dir, env_kwargs=env_kwargs)
    except gym.error.Error as error:
        parser.error(f"--env {args.env}: {error}" if args.env else f"--resume {args.resume}: {error}")
    except ValueError as error:
        parser.error(str(error))
    agent.report = lambda line: print(line, flush=True)  # a line per session and evaluation, even in a log
    agent.learn()
    assert agent.run_path is not None
    print(f"done: {agent.step} steps, {agent.pbrl.feedback_used} labels asked; results in {agent.run_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

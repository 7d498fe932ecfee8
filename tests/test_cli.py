"""The console scripts: --version, help for every positional argument, rime-train's progress lines."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

import pbrl_envs
from pbrl_envs import cli as envs_cli
from pbrl_envs.benchmark import cli as bench_cli
from pbrl_envs.human import cli as label_cli
from rime_agent import cli as train_cli

PARSERS = {
    "pbrl-envs": envs_cli._parser,
    "pbrl-bench": bench_cli._parser,
    "pbrl-label": label_cli._parser,
    "rime-train": train_cli.build_parser,
}
MAINS = {"pbrl-envs": envs_cli.main, "pbrl-bench": bench_cli.main, "pbrl-label": label_cli.main,
         "rime-train": train_cli.main}  # fmt: skip


@pytest.mark.parametrize("name", list(MAINS))
def test_version(name, capsys):
    with pytest.raises(SystemExit) as exit_info:
        MAINS[name](["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"{name} {pbrl_envs.__version__}"


def _positionals(parser: argparse.ArgumentParser, path: str):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for command, sub in action.choices.items():
                yield from _positionals(sub, f"{path} {command}")
        elif not action.option_strings:
            yield path, action


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_positional_argument_has_help(name):
    positionals = list(_positionals(PARSERS[name](), name))
    for path, action in positionals:
        assert action.help and action.help.strip(), f"{path}: positional {action.dest!r} has no help"


def test_rime_train_prints_a_line_per_session_and_evaluation_and_no_bar_in_a_log(tmp_path):
    args = [
        "--env", "PbRL/Reacher-mistake0.3-v0", "--preset", "smoke", "--run-dir", str(tmp_path / "run"),
        "--run.total_steps", "600", "--run.eval_every", "300", "--run.eval_episodes", "2",
        "--feedback.every", "100", "--feedback.total", "40", "--feedback.per_session", "20",
        "--run.tensorboard", "false", "--run.threads", "1", "--reward.max_epochs", "2",
    ]  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-m", "rime_agent", *args], capture_output=True, text=True, timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    sessions = [line for line in lines if line.startswith("session ")]
    evaluations = [line for line in lines if line.startswith("eval at step ")]
    assert [s.split(":")[0] for s in sessions] == ["session 1, step 500", "session 2, step 600"]
    assert "tau_lower" in sessions[0] and "40 labels (+20, 0 skipped)" in sessions[1]
    assert [e.split(":")[0] for e in evaluations] == ["eval at step 300", "eval at step 600"]
    assert "(2 episodes)" in evaluations[0]
    assert "\r" not in result.stderr and "step/s" not in result.stderr  # stderr is a pipe: no tqdm bar

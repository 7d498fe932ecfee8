"""``rime-train`` misuse gets one line naming the bad value, never a traceback (and trains nothing)."""

from __future__ import annotations

import pytest
from rime_helpers import FAST_ENV

from rime_agent.cli import main


def cli_error(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err.splitlines()[-1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ('{"segment_lenght": 10}', "--env-kwargs: PbRL envs take no 'segment_lenght'; allowed: "),
        ('{"b": 1, "a": 2}', "take no 'a', 'b'"),
        ('{"task": "Walker-walk"}', "take no 'task'"),
    ],
)
def test_env_kwargs_the_env_does_not_take_are_refused_naming_them(kwargs, message, capsys, tmp_path):
    error = cli_error(["--env", FAST_ENV, "--env-kwargs", kwargs, "--run-dir", str(tmp_path / "r")], capsys)
    assert message in error and "segment_length" in error and "feedback_budget" in error
    assert not (tmp_path / "r").exists()


def test_run_dir_that_is_a_file_or_under_one_is_refused(tmp_path, capsys):
    file = tmp_path / "notes.txt"
    file.write_text("mine")
    error = cli_error(["--env", FAST_ENV, "--run-dir", str(file)], capsys)
    assert f"--run-dir {file} is a file; give a directory" in error
    error = cli_error(["--env", FAST_ENV, "--run-dir", str(file / "run")], capsys)
    assert f"--run-dir {file / 'run'} lies under {file}, which is a file" in error
    assert file.read_text() == "mine"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", FAST_ENV, "--sac.batch_size", "abc"], "--sac.batch_size takes an int, got 'abc'"),
        (["--env", FAST_ENV, "--algo", "rimee"], "argument --algo: invalid choice: 'rimee'"),
        (["--env", FAST_ENV, "--seed", "x"], "argument --seed: invalid int value: 'x'"),
        (["--sac.batch_size", "64"], "--env is required (or --resume RUN_DIR)"),
        (["--env", FAST_ENV, "--no-such-option", "1"], "unrecognized arguments: --no-such-option 1"),
    ],
)
def test_a_bad_value_is_one_line_without_the_usage(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rime-train: error: ") and message in lines[0], lines

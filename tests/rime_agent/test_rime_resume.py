"""Resume after ``kill -9``: a real subprocess is killed mid-run and resumed; no label is charged twice."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from rime_helpers import FAST_ENV, tiny_config

from rime_agent import RIME, RIMEConfig

OPTIONS = {"run.progress_bar": False, "run.tensorboard": False, "run.checkpoint_every": 300}


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rime_agent", *args]


KILLED_AFTER_SESSION = """
import os, signal, sys
from rime_agent import agent, cli

session = agent.RIME._feedback_session

def then_kill_9(self):
    session(self)
    if self.sessions == int(sys.argv[1]):
        os.kill(os.getpid(), signal.SIGKILL)  # no cleanup code runs, as with kill -9 from outside

agent.RIME._feedback_session = then_kill_9
sys.exit(cli.main(sys.argv[2:]))
"""
"""``rime-train`` that sends itself SIGKILL right after session N is logged: the same point on every
machine, however busy (a test polling for it from outside would land later on a loaded machine)."""


def session_rows(run: Path) -> list[dict[str, str]]:
    path = run / "sessions.csv"
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_resume_after_sigkill_continues_without_charging_feedback_twice(tmp_path):
    run = tmp_path / "run"
    flags = [item for key, value in OPTIONS.items() for item in (f"--{key}", str(value).lower())]
    start = ["--env", FAST_ENV, "--preset", "smoke", "--seed", "0", "--run-dir", str(run), *flags]
    # sessions at steps 500, 900, 1300; checkpoints every 300 steps at episode ends
    killed = subprocess.run([sys.executable, "-c", KILLED_AFTER_SESSION, "3", *start], capture_output=True)
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()
    assert len(session_rows(run)) == 3
    killed_at = json.loads((run / "checkpoint" / "meta.json").read_text())
    assert killed_at["step"] == 1200 and killed_at["feedback_used"] == 40  # the third session is lost

    subprocess.run(cli("--resume", str(run)), check=True, capture_output=True)

    env = gym.make(FAST_ENV).unwrapped
    env.load_state(str(run / "checkpoint" / "env.npz"))  # the final state of the resumed run's env
    log = env.feedback_log()
    assert env.feedback_used == len(log) == 60
    assert log.env_step.tolist() == [500] * 20 + [900] * 20 + [1300] * 20  # each session charged once
    assert [int(r["session"]) for r in session_rows(run)] == [1, 2, 3]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 2000 and summary["feedback_used"] == 60 and summary["labels"] == 60

    # and it is the same run as one never interrupted
    config = RIMEConfig.preset("smoke").override(OPTIONS)
    whole = RIME(FAST_ENV, config, seed=0, run_dir=tmp_path / "whole").learn()
    reference = whole.pbrl.feedback_log()
    np.testing.assert_array_equal(log.starts0, reference.starts0)
    np.testing.assert_array_equal(log.starts1, reference.starts1)
    np.testing.assert_array_equal(log.labels, reference.labels)


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """One :func:`finished_run`, trained once for the module; each test takes a copy of it."""
    run = tmp_path_factory.mktemp("finished") / "run"
    finished_run(run)
    return run


def copy_of(finished: Path, run: Path) -> Path:
    """``run``: a copy of the module's finished run (a seeded run: the same files as a run of its own)."""
    shutil.copytree(finished, run)
    return run


def test_resume_of_a_finished_run_does_nothing_more(finished, tmp_path):
    agent = RIME.resume(copy_of(finished, tmp_path / "run"))  # 400 steps, two sessions of 10 labels
    assert agent.step == 400 and agent.pbrl.feedback_used == 20
    agent.learn()
    assert agent.step == 400 and agent.pbrl.feedback_used == 20


# ------------------------------------------------------------------ refusing what cannot resume
LOGS = ("metrics.csv", "evaluations.csv", "sessions.csv", "epochs.csv")


def finished_run(run: Path, **overrides) -> RIME:
    """A finished tiny run in ``run`` (its final checkpoint included)."""
    config = tiny_config(**{"run.total_steps": 400, "run.eval_every": 200, "run.log_every": 100, **overrides})
    return RIME(FAST_ENV, config, seed=0, run_dir=run).learn()


def killed_before_its_first_checkpoint(finished: Path, run: Path) -> dict[str, bytes]:
    """What a run killed before any checkpoint completed leaves (config, logs, a half-written checkpoint)."""
    copy_of(finished, run)
    (run / "checkpoint").replace(run / "checkpoint.tmp")
    (run / "checkpoint.tmp" / "COMPLETE").unlink()
    return {name: (run / name).read_bytes() for name in LOGS}


def one_line_cli_error(argv: list[str], capsys) -> str:
    from rime_agent.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("rime-train: error: ") and "Traceback" not in "\n".join(lines)
    return lines[-1]


def test_resume_without_a_complete_checkpoint_is_refused_and_touches_no_log(finished, tmp_path, capsys):
    run = tmp_path / "run"
    logs = killed_before_its_first_checkpoint(finished, run)
    assert all(len(text.splitlines()) > 1 for text in logs.values())  # rows were logged
    error = one_line_cli_error(["--resume", str(run)], capsys)
    assert f"{run} has no complete checkpoint to resume from" in error and "--restart" in error
    assert {name: (run / name).read_bytes() for name in LOGS} == logs
    with pytest.raises(ValueError, match="no complete checkpoint"):
        RIME.resume(run)
    assert {name: (run / name).read_bytes() for name in LOGS} == logs


def test_restart_says_so_keeps_the_old_logs_and_trains_from_step_zero(finished, tmp_path, capsys):
    from rime_agent.cli import main

    run = tmp_path / "run"
    logs = killed_before_its_first_checkpoint(finished, run)
    assert main(["--resume", str(run), "--restart"]) == 0
    out = capsys.readouterr().out
    assert (
        f"rime-train: --restart: training {run} again from step 0; its earlier files are in {run}/restart-1"
        in out
    )
    assert {name: (run / "restart-1" / name).read_bytes() for name in LOGS} == logs
    assert not (run / "restart-1" / "checkpoint").exists() and (run / "restart-1" / "checkpoint.tmp").is_dir()
    summary = json.loads((run / "summary.json").read_text())
    before = json.loads((run / "restart-1" / "summary.json").read_text())
    assert summary["steps"] == 400 and summary["feedback_used"] == before["feedback_used"] == 20
    assert [r["step"] for r in csv.DictReader((run / "metrics.csv").open())] == ["100", "200", "300", "400"]
    sessions = list(csv.DictReader((run / "sessions.csv").open()))
    epochs = list(csv.DictReader((run / "epochs.csv").open()))  # the new run's epochs only
    assert len(epochs) == sum(int(r["epochs"]) for r in sessions) > 0
    # a second restart keeps the first one's files too
    assert main(["--resume", str(run), "--restart"]) == 0
    assert (run / "restart-1" / "metrics.csv").read_bytes() == logs["metrics.csv"]
    assert (run / "restart-2" / "summary.json").exists()


def test_restart_without_resume_is_refused(capsys):
    assert "--restart goes with --resume RUN_DIR" in one_line_cli_error(
        ["--env", FAST_ENV, "--restart"], capsys
    )


@pytest.mark.parametrize(
    ("damage", "file", "problem"),
    [
        (lambda f: f.write_bytes(f.read_bytes()[:1000]), "state.pt", "is damaged"),
        (lambda f: f.write_bytes(b""), "state.pt", "is damaged"),
        (lambda f: f.write_bytes(f.read_bytes()[:-100]), "env.npz", "is not a pbrl_envs state file"),
        (lambda f: f.write_bytes(f.read_bytes()[:500]), "eval_env.npz", "is not a pbrl_envs state file"),
        (lambda f: f.unlink(), "preferences.npz", "is missing: the checkpoint is incomplete"),
        (lambda f: f.write_bytes(f.read_bytes()[:300]), "buffer.npz", "is damaged"),
    ],
    ids=["state.pt-truncated", "state.pt-empty", "env.npz-truncated", "eval_env.npz-truncated",
         "preferences.npz-missing", "buffer.npz-truncated"],
)  # fmt: skip
def test_a_damaged_checkpoint_file_is_a_one_line_error_naming_it(
    finished, tmp_path, capsys, damage, file, problem
):
    run = copy_of(finished, tmp_path / "run")
    damage(run / "checkpoint" / file)
    error = one_line_cli_error(["--resume", str(run)], capsys)
    assert f"{run / 'checkpoint' / file}" in error and problem in error

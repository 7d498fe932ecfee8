"""Resume after ``kill -9``: a real subprocess is killed mid-run and resumed; no label is charged twice."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from rime_helpers import FAST_ENV

from rime_agent import RIME, RIMEConfig

OPTIONS = {"run.progress_bar": False, "run.tensorboard": False, "run.checkpoint_every": 300}


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rime_agent", *args]


def session_rows(run: Path) -> list[dict[str, str]]:
    path = run / "sessions.csv"
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_resume_after_sigkill_continues_without_charging_feedback_twice(tmp_path):
    run = tmp_path / "run"
    flags = [item for key, value in OPTIONS.items() for item in (f"--{key}", str(value).lower())]
    start = cli("--env", FAST_ENV, "--preset", "smoke", "--seed", "0", "--run-dir", str(run), *flags)
    proc = subprocess.Popen(start, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while len(session_rows(run)) < 3:  # sessions at steps 500, 900, 1300; checkpoints every 300 steps
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the run did not reach its third session in time"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    killed_at = json.loads((run / "checkpoint" / "meta.json").read_text())
    assert killed_at["step"] == 1200 and killed_at["feedback_used"] == 40  # the third session is lost

    subprocess.run(cli("--resume", str(run)), check=True, timeout=180, capture_output=True)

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


def test_resume_of_a_finished_run_does_nothing_more(tmp_path):
    config = RIMEConfig.preset("smoke").override({**OPTIONS, "run.total_steps": 900, "run.eval_every": 0})
    RIME(FAST_ENV, config, seed=0, run_dir=tmp_path).learn()
    agent = RIME.resume(tmp_path)
    assert agent.step == 900 and agent.pbrl.feedback_used == 40
    agent.learn()
    assert agent.pbrl.feedback_used == 40

"""A killed cell continues from its algorithm's checkpoint: the same record as a run never interrupted."""

from __future__ import annotations

import doctest
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from bench_helpers import FAST_ENV

import pbrl_envs
from pbrl_envs import Evaluator, env_state, load_env_state, save_env_state
from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell, teacher_seed
from pbrl_envs.benchmark.schedule import EVAL_ENV_FILE, STATE_FILE, EvaluationSchedule

PLAN = RunPlan(preset="smoke", steps=800, eval_every=200, eval_episodes=1)
"""Reacher at 800 steps: 5 sessions, at steps 265 to 665; evaluations (and so checkpoints) every 200."""

KILLED_AFTER_SESSION = """
import os, signal, sys
from rime_agent import agent
from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell

session = agent.RIME._feedback_session

def then_kill_9(self):
    session(self)
    if self.sessions == int(sys.argv[1]):
        os.kill(os.getpid(), signal.SIGKILL)  # no cleanup runs, as with kill -9 from outside

agent.RIME._feedback_session = then_kill_9
plan = RunPlan(preset="smoke", steps=800, eval_every=200, eval_episodes=1)
run_cell(Cell(sys.argv[2], sys.argv[3], 0), plan, sys.argv[4])
"""
"""A cell that sends itself SIGKILL right after session N: the same point on every machine, however busy."""

BOOKKEEPING = ("seconds", "started", "finished", "environment", "resumed", "resume_refused", "work_dir")


def computed(value):
    """``value`` without wall-clock, provenance, resume bookkeeping and the cell's own folder."""
    if isinstance(value, dict):
        return {k: computed(v) for k, v in value.items() if k not in BOOKKEEPING and "seconds" not in k}
    if isinstance(value, list):
        return [computed(v) for v in value]
    return value


def killed_cell(algo: str, cell_dir: Path, after_session: int = 4) -> None:
    run = [sys.executable, "-c", KILLED_AFTER_SESSION, str(after_session), algo, FAST_ENV, str(cell_dir)]
    killed = subprocess.run(run, capture_output=True)
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()
    assert not (cell_dir / "record.json").exists()


@pytest.mark.parametrize("algo", ["rime", "surf"])
def test_a_killed_cell_continues_from_its_checkpoint_and_records_what_an_uninterrupted_one_does(
    algo, tmp_path
):
    whole = run_cell(Cell(algo, FAST_ENV, 0), PLAN, tmp_path / "whole")
    assert whole["resumed"] == [] and whole["resume_refused"] is None

    cell_dir = tmp_path / "killed"
    killed_cell(algo, cell_dir)  # session 4 is at step 565: the last checkpoint is the one at step 400
    checkpoint = json.loads((cell_dir / "work" / "checkpoint" / "meta.json").read_text())
    assert checkpoint == {"step": 400, "sessions": 2, "feedback_used": 200}
    saved = json.loads((cell_dir / "work" / "checkpoint" / STATE_FILE).read_text())
    assert [point[0] for point in saved["curve"]] == [0, 200, 400]
    assert [row["step"] for row in saved["heldout"]["rows"]] == [266, 366]  # the sessions before it

    resumed = run_cell(Cell(algo, FAST_ENV, 0), PLAN, cell_dir)
    assert [r["step"] for r in resumed["resumed"]] == [400] and resumed["resume_refused"] is None
    assert resumed["started"] == saved["started"]  # the first attempt's start
    assert resumed["seconds"]["total"] > saved["seconds"]
    assert computed(resumed) == computed(whole)  # curve, labels, diagnostics of every session, configs
    held_out = [(row["session"], row["end"]) for row in resumed["heldout"]]  # in the comparison above too
    assert held_out == [(1, False), (2, False), (3, False), (4, False), (5, False), (5, True)]
    assert [p["step"] for p in resumed["curve"]] == [0, 200, 400, 600, 800]
    sessions = [s["session"] for s in resumed["diagnostics"]["sessions"]]
    assert sessions == [1, 2, 3, 4, 5]  # sessions 3 and 4 of the killed attempt were logged once
    assert not (cell_dir / "earlier-attempt").exists()


@pytest.fixture(scope="module")
def killed_rime(tmp_path_factory) -> Path:
    cell_dir = tmp_path_factory.mktemp("killed") / "rime"
    killed_cell("rime", cell_dir, after_session=3)
    return cell_dir


def test_another_runs_checkpoint_is_refused_and_the_cell_runs_from_the_start(killed_rime, tmp_path):
    shutil.copytree(killed_rime, tmp_path / "seed1")  # seed 0's folder in seed 1's cell
    record = run_cell(Cell("rime", FAST_ENV, 1), PLAN, tmp_path / "seed1")
    assert record["resumed"] == []
    assert "config.json is another run's (its env_kwargs differs" in record["resume_refused"]
    assert (tmp_path / "seed1" / "earlier-attempt" / "checkpoint" / "COMPLETE").exists()
    assert [s["session"] for s in record["diagnostics"]["sessions"]] == [1, 2, 3, 4, 5]
    assert record["teacher_seed"] == teacher_seed(1) != teacher_seed(0)  # seed 1's teacher, not the copy's


def test_a_damaged_checkpoint_is_refused_and_the_cell_runs_from_the_start(killed_rime, tmp_path):
    cell_dir = tmp_path / "cell"
    shutil.copytree(killed_rime, cell_dir)
    (cell_dir / "work" / "checkpoint" / STATE_FILE).write_text("{not json")
    record = run_cell(Cell("rime", FAST_ENV, 0), PLAN, cell_dir)
    assert record["resumed"] == [] and f"{STATE_FILE} is not a JSON file" in record["resume_refused"]
    assert (cell_dir / "earlier-attempt" / "checkpoint").exists()
    assert [p["step"] for p in record["curve"]] == [0, 200, 400, 600, 800]


# ----------------------------------------------------------------------- the evaluation state itself
def schedule_after(steps: int) -> EvaluationSchedule:
    evaluator = Evaluator(gym.make(FAST_ENV, feedback_budget=0), "return", seed=3)
    env = EvaluationSchedule(gym.make(FAST_ENV), evaluator, every=50, episodes=1)
    env.attach(lambda obs: np.zeros(2, np.float32))
    env.reset(seed=0)
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            env.reset()
    return env


def test_the_evaluation_state_round_trips_with_the_env_stack(tmp_path):
    env = schedule_after(100)
    save_env_state(env, tmp_path)
    again = schedule_after(0)
    load_env_state(again, tmp_path)
    assert again.steps == 100 and again.curve == env.curve and again.started == env.started
    assert again.evaluator.started and [r["step"] for r in again.resumes] == [100]
    saved = json.loads((tmp_path / STATE_FILE).read_text())
    assert again.seconds_before == saved["seconds"] > 0  # the original's seconds carry on
    # the next evaluation continues the evaluation env's run: the same value as the original's
    assert again.evaluate_now() == env.evaluate_now()


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda f: (f / STATE_FILE).unlink(), f"{STATE_FILE} is missing: the checkpoint has no evaluation"),
        (lambda f: (f / STATE_FILE).write_text("[1, 2]"), "must hold a JSON object, got list"),
        (lambda f: edit(f, steps="100"), "field 'steps' must be int, got '100'"),
        (lambda f: edit(f, evaluator_started=1), "field 'evaluator_started' must be bool, got 1"),
        (lambda f: edit(f, steps=True), "field 'steps' must be int, got True"),
        (lambda f: edit(f, curve=[[150, 1.0]]), "'curve' must be [step, value] pairs with 0 <= step"),
        (lambda f: (f / EVAL_ENV_FILE).unlink(), f"{EVAL_ENV_FILE} is missing: the checkpoint has no"),
    ],
)
def test_a_bad_evaluation_state_is_refused_in_one_line_and_changes_nothing(damage, message, tmp_path):
    save_env_state(schedule_after(100), tmp_path)
    damage(tmp_path)
    fresh = schedule_after(50)
    before = (fresh.steps, list(fresh.curve), fresh.evaluator.env.unwrapped.state_dict()["episode"])
    with pytest.raises(ValueError) as error:
        fresh.load_wrapper_state(tmp_path)
    assert message in str(error.value) and "\n" not in str(error.value)
    assert (fresh.steps, fresh.curve, fresh.evaluator.env.unwrapped.state_dict()["episode"]) == before


def edit(folder: Path, **fields) -> None:
    path = folder / STATE_FILE
    path.write_text(json.dumps({**json.loads(path.read_text()), **fields}))


def test_docstring_examples():
    result = doctest.testmod(env_state)
    assert result.attempted > 0 and result.failed == 0
    assert {"save_env_state", "load_env_state", "StatefulWrapper"} <= set(pbrl_envs.__all__)

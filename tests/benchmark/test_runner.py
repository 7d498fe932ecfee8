"""The runner: registry, plans, cells, local and Ray sweeps, crashes, retries and resume after a kill."""

from __future__ import annotations

import dataclasses
import doctest
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from bench_helpers import FAST_ENV, target

import pbrl_envs
from pbrl_envs import Evaluator
from pbrl_envs.benchmark import algorithm, cell, paper, registry, report, sac, schedule, sweep
from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell
from pbrl_envs.benchmark.sweep import Sweep, cell_state, load_records, parse_seeds

REPO = Path(__file__).resolve().parents[2]
TINY = RunPlan(preset="smoke", steps=200, eval_every=100, eval_episodes=1)
"""A plan whose cells take a second or two (plus the process start)."""
RIME_PLAN = RunPlan(preset="smoke", steps=800, eval_every=400, eval_episodes=1)
"""Reacher's protocol scaled to 800 steps: pre-training 265 steps (26 + 239), then 5 sessions of 100 labels,
every 100 steps."""


@pytest.mark.parametrize("module", [algorithm, cell, paper, registry, report, sac, schedule, sweep])
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


# ------------------------------------------------------------------------------------------ registry
def test_registry_names_the_rime_agent_variants_and_sac():
    names = registry.available_algorithms()
    assert {"rime", "pebble", "rime-no-ws", "pebble-adt", "sac"} <= set(names)
    assert names["sac"] == "pbrl_envs.benchmark.sac:sac"
    assert registry.load_algorithm("pebble").__name__ == "pebble"


def test_registry_loads_module_attr_and_files():
    assert registry.load_algorithm("pbrl_envs.benchmark.sac:sac") is registry.load_algorithm("sac")
    zero = registry.load_algorithm(target("ZeroPolicy"))
    assert zero.__name__ == "ZeroPolicy"
    prefsac = registry.load_algorithm(f"{REPO}/examples/third_party_algorithm.py:PrefSAC")
    assert prefsac.__name__ == "PrefSAC"


def test_the_third_party_example_keeps_its_labelled_segments_past_the_env_history():
    # A 300-step history and sessions every 300 steps: by the third session the first session's segments
    # are evicted from the env, which crashed the example's refit (seen at 109k steps of the cpu sweep).
    prefsac = registry.load_algorithm(f"{REPO}/examples/third_party_algorithm.py:PrefSAC")
    env = gym.make(FAST_ENV, history_capacity=300)
    config = algorithm.AlgorithmConfig(total_steps=1200, preset="smoke", overrides={"epochs": 1})
    agent = prefsac(env, 0, config)
    agent.learn(1200)
    # Its sessions are the protocol's: 8 of 100 labels, at 400, 500, ..., 1100 (Protocol.scaled).
    assert agent.protocol.session_steps == tuple(range(400, 1101, 100)) and agent.pbrl.feedback_used == 800
    assert len(agent.pairs) == 8 and agent.pbrl.oldest_step_id > agent.pairs[0].max()
    # The kept copies are those segments: SB3's replay buffer (never wrapped here) holds step i at row i.
    seen = agent.model.replay_buffer.observations[:, 0]
    h = agent.pbrl.segment_length
    for (start0, _), observations in zip(agent.pairs[0], agent.segments0[0][0], strict=True):
        np.testing.assert_array_equal(observations, seen[start0 : start0 + h])
    env.close()


@pytest.mark.parametrize(("override", "value"), [("epochs", -1), ("recent_steps", 0)])
def test_the_third_party_example_refuses_settings_it_cannot_run(override, value):
    prefsac = registry.load_algorithm(f"{REPO}/examples/third_party_algorithm.py:PrefSAC")
    config = algorithm.AlgorithmConfig(total_steps=100, preset="smoke", overrides={override: value})
    with pytest.raises(ValueError, match=f"PrefSAC's {override} must be a positive int, got {value}"):
        prefsac(gym.make(FAST_ENV), 0, config)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("rimee", r"unknown algorithm 'rimee'; registered: .*pebble.*rime.*sac"),
        ("no_such_module:thing", r"cannot import module 'no_such_module'"),
        ("pbrl_envs.benchmark.sac:nothing", r"has no attribute 'nothing'"),
        ("pbrl_envs.benchmark.sac:PACKAGES", r"is not callable|has no attribute"),
        ("/no/such/file.py:Algo", r"cannot import module '/no/such/file.py'"),
    ],
)
def test_registry_errors_name_the_bad_value(name, message):
    with pytest.raises(ValueError, match=message):
        registry.load_algorithm(name)


# ---------------------------------------------------------------------------------- plans and seeds
def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("3,1-2,3") == [3, 1, 2]
    assert parse_seeds(7) == [7]
    assert parse_seeds([2, 5]) == [2, 5]
    for bad in ("a-b", "", "-1", [1.5], True):
        with pytest.raises(ValueError, match="bad seeds"):
            parse_seeds(bad)


def test_plan_schedule_comes_from_the_preset_then_the_protocol():
    protocol = pbrl_envs.protocol_for("Walker-walk", 0.3)
    assert RunPlan(preset="cpu").schedule(protocol) == (120_000, 10_000, 10)
    assert RunPlan(preset="paper").schedule(protocol) == (1_000_000, 10_000, 10)
    assert RunPlan(preset="smoke").schedule(protocol) == (2000, 1000, 2)
    assert RunPlan(preset="cpu", steps=5000, eval_every=0, eval_episodes=3).schedule(protocol) == (5000, 0, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"preset": "laptop"}, "unknown preset 'laptop'; allowed: smoke, demo, cpu, paper"),
        ({"steps": 0}, "steps must be a positive int or None, got 0"),
        ({"eval_every": -5}, "eval_every must be a positive int or None, got -5"),
        ({"threads": 1.5}, "threads must be a positive int or None, got 1.5"),
    ],
)
def test_bad_plans_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RunPlan(**kwargs)


def test_bad_sweeps_are_refused():
    with pytest.raises(ValueError, match=r"unknown env id\(s\) \['PbRL/Nope-oracle-v0'\]"):
        Sweep(["sac"], ["PbRL/Nope-oracle-v0"], [0])
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        Sweep(["nope"], [FAST_ENV], [0])
    with pytest.raises(ValueError, match="a sweep needs at least one of seeds"):
        Sweep(["sac"], [FAST_ENV], [])
    with pytest.raises(ValueError, match=r"would share the folder 'sac__PbRL_Reacher-mistake0\.3-v0__seed0'"):
        Sweep(["sac", "sac"], [FAST_ENV], [0])
    with pytest.raises(ValueError, match="unknown backend 'slurm'; allowed: local, ray"):
        Sweep(["sac"], [FAST_ENV], [0], TINY).run("/tmp/unused", backend="slurm")


# ------------------------------------------------------------------------------------------- cells
def test_evaluation_schedule_evaluates_on_multiples_on_its_own_env():
    train = gym.make(FAST_ENV)
    evaluator = Evaluator(gym.make(FAST_ENV, feedback_budget=0), "return", seed=3)
    env = schedule.EvaluationSchedule(train, evaluator, every=40, episodes=1)
    env.reset(seed=0)
    for _ in range(30):  # not counted: no policy attached yet
        env.step(env.action_space.sample())
    env.attach(lambda obs: np.zeros(2, np.float32))
    steps = 0
    while steps < 90:
        *_, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        steps += 1
        if terminated or truncated:
            env.reset()
    assert [s for s, _ in env.curve] == [40, 80]
    assert env.unwrapped.num_steps == 120  # the evaluation episodes ran elsewhere
    assert evaluator.env.unwrapped.num_steps == 100  # two 50-step episodes
    with pytest.raises(RuntimeError, match="no policy attached"):
        schedule.EvaluationSchedule(train, evaluator, 10, 1).evaluate_now()


def test_cell_record_holds_curve_feedback_protocol_and_provenance(tmp_path):
    plan = RunPlan(
        preset="smoke",
        steps=250,
        eval_every=100,
        eval_episodes=1,
        overrides={target("ZeroPolicy"): {"labels": 7}},
    )
    record = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 4), plan, tmp_path)
    assert json.loads((tmp_path / "record.json").read_text())["final"] == pytest.approx(record["final"])
    assert [p["step"] for p in record["curve"]] == [0, 100, 200, 250]
    # Reacher's 1000 labels scaled to 250 steps: pre-training 82 steps, room for one 100-label session.
    assert record["feedback_used"] == 7 and record["feedback_budget"] == 100 and record["pbrl"]
    assert record["labels"] == {"budget": 100, "asked": 7, "charged": 7, "skipped": 0, "refused": 0}
    assert record["protocol"]["total_steps"] == 250 and record["protocol"]["eval_every"] == 100
    assert record["protocol"] == dataclasses.asdict(cell.cell_protocol(FAST_ENV, plan))
    assert record["teacher_seed"] == cell.teacher_seed(4) and record["steps"] == record["total_steps"] == 250
    assert record["teacher"] == "mistake0.3" and record["eps_mistake"] == 0.3 and record["task"] == "Reacher"
    assert record["algorithm_config"]["overrides"] == {"labels": 7}
    env = record["environment"]
    assert env["versions"]["gymnasium"].startswith("1.4") and env["versions"]["pbrl-envs"] == "0.1.0"
    assert len(env["git_commit"]) == 40


def test_env_kwargs_may_set_what_the_runner_sets_for_its_own_envs(tmp_path):
    plan = RunPlan(
        preset="smoke", steps=300, eval_every=100, eval_episodes=1,
        env_kwargs={"feedback_budget": 9, "teacher_seed": 5},
    )  # fmt: skip
    record = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 0), plan, tmp_path)
    assert record["feedback_budget"] == 9 and record["status"] == "finished" and record["teacher_seed"] == 5


def test_every_algorithm_meets_the_same_evaluation_episodes(tmp_path):
    a = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 2), TINY, tmp_path / "a")
    b = run_cell(Cell(target("FlakyPolicy"), FAST_ENV, 2), TINY.__class__(**{**TINY.__dict__, "overrides": {
        target("FlakyPolicy"): {"fail_if": str(tmp_path / "absent")}}}), tmp_path / "b")  # fmt: skip
    c = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 3), TINY, tmp_path / "c")
    assert a["curve"] == b["curve"]  # same policy, same seed: same evaluation episodes
    assert a["curve"] != c["curve"]  # another seed: other evaluation episodes


def test_sac_is_the_true_reward_upper_bound(tmp_path):
    record = run_cell(Cell("sac", FAST_ENV, 0), TINY, tmp_path)
    assert record["pbrl"] is False and record["feedback_used"] == 0
    assert list(record["resolved_config"]["net_arch"]) == [64, 64]


def test_the_runner_enforces_the_scaled_budget_and_records_what_was_refused(tmp_path):
    plan = RunPlan(**{**TINY.__dict__, "steps": 250, "overrides": {target("GreedyPolicy"): {"labels": 150}}})
    record = run_cell(Cell(target("GreedyPolicy"), FAST_ENV, 0), plan, tmp_path)
    assert gym.make(FAST_ENV).unwrapped.feedback_left == 1000  # the env's own budget, for a 500k-step run
    assert record["protocol"]["total_feedback"] == 100  # scaled to 250 steps by Protocol.scaled
    assert record["labels"] == {"budget": 100, "asked": 250, "charged": 100, "skipped": 0, "refused": 150}
    # A Meta-World cpu cell's budget: the sessions that fit at the paper's 5000-step interval, 21 of 100.
    button = cell.cell_protocol("PbRL/Button-press-mistake0.3-v0", RunPlan(preset="cpu"))
    assert (button.total_feedback, button.sessions, button.feedback_every) == (2100, 21, 5000)
    assert gym.make("PbRL/Button-press-mistake0.3-v0", protocol=button).unwrapped.feedback_left == 2100


def test_an_algorithm_that_resets_without_a_seed_meets_the_same_teacher_noise(tmp_path):
    # HalfCheetah with no reset noise: both algorithms take the same trajectory whatever their reset, so
    # the rational labels agree and any difference would be the teacher's noise.
    env_id, sim = "PbRL/HalfCheetah-mistake0.3-v0", {"sim_kwargs": {"reset_noise_scale": 0.0}}
    plan = RunPlan(preset="smoke", steps=300, eval_every=0, eval_episodes=1, env_kwargs=sim)
    seeded = run_cell(Cell(target("SeededReset"), env_id, 3), plan, tmp_path / "seeded")
    unseeded = run_cell(Cell(target("UnseededReset"), env_id, 3), plan, tmp_path / "unseeded")
    assert seeded["teacher_seed"] == unseeded["teacher_seed"] == cell.teacher_seed(3)
    assert seeded["diagnostics"]["labels"] == unseeded["diagnostics"]["labels"]
    assert seeded["diagnostics"]["flipped"] > 3  # the mistake teacher did flip some of the 40
    # Without the runner's teacher_seed, the unseeded algorithm's teacher is keyed on fresh entropy.
    config = algorithm.AlgorithmConfig(total_steps=300)
    alone = []
    for name in ("SeededReset", "UnseededReset"):
        agent = registry.load_algorithm(target(name))(gym.make(env_id, **sim), 3, config)
        agent.learn(300)
        alone.append(agent.diagnostics()["labels"])
    assert alone[0] == seeded["diagnostics"]["labels"] and alone[1] != alone[0]


def test_the_steps_an_algorithm_took_are_recorded_next_to_those_asked(tmp_path):
    plan = RunPlan(**{**TINY.__dict__, "overrides": {target("ZeroPolicy"): {"extra_steps": 24}}})
    record = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 0), plan, tmp_path)
    assert (record["steps"], record["total_steps"]) == (224, 200)
    assert [p["step"] for p in record["curve"]] == [0, 100, 200, 224]


# ------------------------------------------------------------------------------------------ sweeps
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """RIME, the third-party example and sac, one seed each, two workers."""
    out = tmp_path_factory.mktemp("local_sweep")
    prefsac = f"{REPO}/examples/third_party_algorithm.py:PrefSAC"
    plan = RunPlan(**{**RIME_PLAN.__dict__, "overrides": {prefsac: {"epochs": 2}}})
    s = Sweep(["rime", prefsac, "sac"], [FAST_ENV], [0], plan)
    summary = s.run(out, workers=2, progress=False)
    return out, s, summary


def test_local_sweep_runs_every_cell_and_records_diagnostics(local_sweep):
    out, s, summary = local_sweep
    assert (summary.finished, summary.failed, summary.skipped) == (3, 0, 0)
    records = {r["cell"]["algo"].split(":")[-1]: r for r in load_records(out)}
    assert set(records) == {"rime", "PrefSAC", "sac"}
    rime, prefsac = records["rime"], records["PrefSAC"]
    assert rime["resolved_config"]["algo"] == "rime"
    # One budget and schedule for both (before issue 20: rime 20 labels, PrefSAC 1000).
    assert rime["labels"] == prefsac["labels"] == {
        "budget": 500, "asked": 500, "charged": 500, "skipped": 0, "refused": 0
    }
    feedback = rime["resolved_config"]["feedback"]
    assert (feedback["total"], feedback["per_session"], feedback["every"]) == (500, 100, 100)
    sessions = rime["diagnostics"]["sessions"]
    assert len(sessions) == 5 and all(0 <= s["trusted_frac"] <= 1 for s in sessions)
    assert prefsac["diagnostics"] is None and records["sac"]["labels"]["charged"] == 0
    # The runner measures both learned rewards on held-out pairs at the same points; sac learns none.
    for record in (rime, prefsac):
        assert [(r["session"], r["step"]) for r in record["heldout"]] == [
            (1, 266), (2, 366), (3, 466), (4, 566), (5, 666), (5, 800)
        ]  # fmt: skip
    assert {r["saturated"] is None for r in prefsac["heldout"]} == {True}  # PrefSAC reports no saturation
    assert {r["saturated"] is None for r in rime["heldout"]} == {False} and records["sac"]["heldout"] is None
    assert [p["step"] for p in prefsac["curve"]] == [0, 400, 800]
    assert json.loads((out / "sweep.json").read_text())["plan"]["steps"] == 800
    assert not list(out.glob("cells/*/running.json"))


def test_surf_rune_and_mrn_run_through_the_runner(tmp_path):
    plan = RunPlan(**{**RIME_PLAN.__dict__, "overrides": {"mrn": {"mrn.every": 100}}})
    summary = Sweep(["surf", "rune", "mrn"], [FAST_ENV], [0], plan).run(tmp_path, workers=2, progress=False)
    assert (summary.finished, summary.failed) == (3, 0)
    records = {r["cell"]["algo"]: r for r in load_records(tmp_path)}
    for algo, record in records.items():
        config = record["resolved_config"]
        assert (
            record["feedback_used"] == 500
            and config["algo"] == algo
            and [p["step"] for p in record["curve"]] == [0, 400, 800]
        )
        assert {name: config[name]["enabled"] for name in ("surf", "rune", "mrn")} == {
            name: name == algo for name in ("surf", "rune", "mrn")
        }
        assert not config["warm_start"]["enabled"] and not config["denoise"]["lower_bound"]
    assert records["surf"]["diagnostics"]["sessions"][0]["surf_unlabelled"] > 0
    assert records["rune"]["diagnostics"]["sessions"][0]["rune_beta"] == pytest.approx(
        0.05 * (1 - 1e-4) ** 265, rel=1e-5
    )  # the first session, right after the 265 steps of pre-training; sessions.csv keeps 6 digits
    assert records["mrn"]["resolved_config"]["mrn"]["every"] == 100
    (mrn_summary,) = tmp_path.glob("cells/mrn__*/work/summary.json")
    assert json.loads(mrn_summary.read_text())["seconds"]["mrn_bilevel"] > 0  # updates at 600, 700, 800


def test_a_finished_sweep_is_not_rerun_and_may_grow(local_sweep):
    out, s, _ = local_sweep
    before = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/record.json")}
    again = Sweep(["sac"], [FAST_ENV], [0, 1], s.plan).run(out, workers=1, progress=False)
    assert (again.finished, again.skipped) == (1, 1)
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())
    assert json.loads((out / "sweep.json").read_text())["seeds"] == [0, 1]


def test_a_changed_plan_is_refused_in_the_same_folder(local_sweep):
    out, s, _ = local_sweep
    with pytest.raises(ValueError, match=r"holds a sweep with another plan \(differs in \['steps'\]\)"):
        Sweep(["sac"], [FAST_ENV], [0], RunPlan(**{**s.plan.__dict__, "steps": 900})).run(out, progress=False)


def test_a_crash_is_recorded_and_retried_on_request(tmp_path):
    flag = tmp_path / "fail"
    flag.touch()
    flaky = target("FlakyPolicy")
    s = Sweep(
        [flaky],
        [FAST_ENV],
        [0, 1],
        RunPlan(**{**TINY.__dict__, "overrides": {flaky: {"fail_if": str(flag)}}}),
    )
    first = s.run(tmp_path / "out", workers=2, progress=False)
    assert (first.finished, first.failed) == (0, 2)
    error = json.loads(next((tmp_path / "out").glob("cells/*/error.json")).read_text())
    assert error["error"] == f"RuntimeError: flaky: {flag} exists" and "Traceback" in error["traceback"]
    flag.unlink()
    skipped = s.run(tmp_path / "out", workers=2, progress=False)
    assert (skipped.finished, skipped.skipped, len(skipped.errors)) == (0, 2, 2)
    retried = s.run(tmp_path / "out", workers=2, retry_failed=True, progress=False)
    assert (retried.finished, retried.failed, retried.errors) == (2, 0, {})
    assert not list((tmp_path / "out").glob("cells/*/error.json"))


def test_a_rerun_cell_starts_from_an_empty_work_folder_and_keeps_the_earlier_attempt_aside(tmp_path):
    """A killed attempt's logs must not reach the record (RIME reads its diagnostics from sessions.csv)."""
    from rime_agent.run_dir import SESSION_COLUMNS

    killed = tmp_path / "work"
    killed.mkdir()
    stale = ",".join(SESSION_COLUMNS) + "\n" + "".join(f"{k},{100 * k}\n" for k in (1, 2, 3))
    (killed / "sessions.csv").write_text(stale)
    record = run_cell(Cell("rime", FAST_ENV, 0), RIME_PLAN, tmp_path)
    assert [s["session"] for s in record["diagnostics"]["sessions"]] == [1, 2, 3, 4, 5]  # this attempt's
    assert (tmp_path / "earlier-attempt" / "sessions.csv").read_text() == stale
    rows = (tmp_path / "work" / "sessions.csv").read_text().splitlines()
    assert len(rows) == 1 + 5 and rows[0] == ",".join(SESSION_COLUMNS)


def test_resume_after_the_sweep_is_killed(tmp_path):
    """Kill -9 the whole sweep after its first cell; the rerun keeps that cell and runs the rest."""
    out = tmp_path / "out"
    command = [
        sys.executable, "-m", "pbrl_envs.benchmark.cli", "run", "--algos", target("ZeroPolicy"),
        "--envs", FAST_ENV, "--seeds", "0-3", "--preset", "smoke", "--steps", "200", "--eval-every", "100",
        "--eval-episodes", "1", "--workers", "1", "--out", str(out), "--quiet",
    ]  # fmt: skip
    process = subprocess.Popen(
        command, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    while not list(out.glob("cells/*/record.json")):
        assert process.poll() is None, process.stdout.read().decode()
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished = {p: p.read_text() for p in out.glob("cells/*/record.json")}
    assert 1 <= len(finished) < 4
    rerun = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert f"{4 - len(finished)} finished, 0 failed, {len(finished)} skipped" in rerun.stdout
    assert all(p.read_text() == text for p, text in finished.items())
    assert len(load_records(out)) == 4


def test_ray_backend_on_a_real_local_ray_instance(tmp_path):
    import ray  # in the test extra

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        s = Sweep([target("ZeroPolicy"), "sac"], [FAST_ENV], [0], TINY)
        summary = s.run(tmp_path / "out", backend="ray", progress=False)
        assert ray.is_initialized()  # the runner leaves an instance it did not start alone
    finally:
        ray.shutdown()
    assert (summary.finished, summary.failed) == (2, 0)
    records = load_records(tmp_path / "out")
    assert {r["cell"]["algo"] for r in records} == {target("ZeroPolicy"), "sac"}
    assert all(cell_state(tmp_path / "out", c) == "finished" for c in s.cells)
    local = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 0), TINY, tmp_path / "local")
    ray_record = next(r for r in records if r["cell"]["algo"] == target("ZeroPolicy"))
    assert ray_record["curve"] == local["curve"]  # the backend does not change the result


def test_a_records_git_state_leaves_out_the_sweep_json_every_run_rewrites_and_nothing_else(tmp_path):
    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)  # fmt: skip

    (tmp_path / "results/grid").mkdir(parents=True)
    (tmp_path / "code").mkdir()
    (tmp_path / "results/grid/sweep.json").write_text('{"root": "/elsewhere"}\n')
    (tmp_path / "code/module.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "pin")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True).stdout
    assert cell.git_state(tmp_path / "code") == {"git_commit": head.strip(), "git_dirty": False}
    (tmp_path / "results/grid/sweep.json").write_text(f'{{"root": "{tmp_path}"}}\n')  # a run's rewrite
    (tmp_path / "results/grid/cells").mkdir()  # untracked output
    assert cell.git_state(tmp_path / "code")["git_dirty"] is False
    (tmp_path / "results/grid/record.json").write_text("{}\n")
    git("add", "results/grid/record.json")  # a staged file other than a sweep.json
    assert cell.git_state(tmp_path / "code")["git_dirty"] is True
    git("reset", "-q")
    (tmp_path / "code/module.py").write_text("x = 2\n")  # changed code, seen from the code's own folder
    assert cell.git_state(tmp_path / "code")["git_dirty"] is True

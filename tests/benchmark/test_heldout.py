"""Reward quality on held-out pairs: the draw, the labels, the scores, the records, the report."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from bench_helpers import FAST_ENV, target
from test_cell_resume import computed

from pbrl_envs.benchmark import heldout, heldout_table
from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell, write_json
from pbrl_envs.benchmark.heldout import HeldOutMeter, draw_pairs, draw_rng, measure
from pbrl_envs.benchmark.records import heldout_problem, read_record
from pbrl_envs.benchmark.report import write_report
from pbrl_envs.benchmark.sweep import Sweep
from pbrl_envs.state import StateFile

PLAN = RunPlan(preset="smoke", steps=800, eval_every=400, eval_episodes=1)
"""RIME on Reacher at 800 steps: five sessions, at steps 265 to 665."""


def stepped(env_id: str = FAST_ENV, steps: int = 500, **kwargs) -> gym.Env:
    env = gym.make(env_id, **kwargs)
    rng, space = np.random.default_rng(1), env.action_space
    env.reset(seed=0)
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(rng.uniform(space.low, space.high).astype(np.float32))
        if terminated or truncated:
            env.reset()
    return env


def keys(s0, s1) -> set[tuple[int, int]]:
    return {(min(a, b), max(a, b)) for a, b in zip(s0.tolist(), s1.tolist(), strict=True)}


# -------------------------------------------------------------------------------------------- the draw
def test_the_draw_leaves_out_every_queried_pair_in_either_order_and_only_valid_segments():
    # Two episodes: 52 valid starts, 1326 pairs. 600 are queried (half of them swapped), so at most 726
    # are left for a draw of 1000: it takes every one of them it can, and none of the queried.
    pbrl = stepped(steps=100, feedback_budget=2000).unwrapped
    starts = pbrl.segment_starts()
    rng = np.random.default_rng(5)
    everything = np.array(sorted(keys(*np.triu_indices(len(starts), 1))))
    asked = starts[everything[rng.choice(len(everything), 600, replace=False)]]
    asked[::2] = asked[::2, ::-1]
    pbrl.query(asked[:, 0], asked[:, 1])
    pairs = draw_pairs(pbrl, 1000, draw_rng(0, session=1))
    drawn = keys(pairs.starts0, pairs.starts1)
    assert len(drawn) == len(pairs) and not drawn & keys(asked[:, 0], asked[:, 1])
    assert 700 < len(pairs) <= 726 and (pairs.starts0 != pairs.starts1).all()
    assert np.isin(pairs.starts0, starts).all() and np.isin(pairs.starts1, starts).all()


def test_the_draw_is_keyed_on_the_cells_seed_and_the_session_alone():
    env = stepped()
    same = [draw_pairs(env.unwrapped, 1000, draw_rng(3, session=2)) for _ in range(2)]
    other = draw_pairs(env.unwrapped, 1000, draw_rng(3, session=3))
    assert (same[0].starts0 == same[1].starts0).all() and (same[0].starts1 == same[1].starts1).all()
    assert len(other) == 1000 and (other.starts0 != same[0].starts0).any()


def test_the_labels_are_the_rational_teachers_its_tie_rule_too():
    # The oracle env's own answers to the drawn pairs are their rational labels. The sparse swing-up
    # rewards only an upright pole, so under random actions many segments tie at 0 and get 0.5.
    env = stepped("PbRL/Cartpole-swingup_sparse-oracle-v0", steps=2000, feedback_budget=5000)
    pairs = draw_pairs(env.unwrapped, 1000, draw_rng(0, session=1))
    answers = env.unwrapped.query(pairs.starts0, pairs.starts1)
    assert (answers.labels == pairs.rational).all() and (pairs.rational == 0.5).any()


# ------------------------------------------------------------------------------------------ the scores
def true_reward(pbrl):
    """A learned reward that is the hidden one: it looks each transition up in the history."""
    history = pbrl._history
    table = {
        (history.observations[i].tobytes(), history.actions[i].tobytes()): history.rewards[i]
        for i in range(history.num_steps)
    }
    return lambda obs, act: np.array(
        [table[(o.tobytes(), a.tobytes())] for o, a in zip(obs, act, strict=True)]
    )


def test_the_true_reward_agrees_everywhere_and_its_negation_nowhere():
    pbrl = stepped("PbRL/Walker-walk-mistake0.3-v0", steps=2000).unwrapped
    pairs = draw_pairs(pbrl, 1000, draw_rng(0, session=1))
    reward = true_reward(pbrl)
    right = measure(pbrl, pairs, reward, session=1, step=2000)
    wrong = measure(pbrl, pairs, lambda obs, act: -reward(obs, act), session=1, step=2000)
    assert (right.agreement, right.agreement_clear, wrong.agreement, wrong.agreement_clear) == (1, 1, 0, 0)
    spread = np.concatenate([pairs.returns0, pairs.returns1]).std()
    assert right.clear_pairs == int((np.abs(pairs.returns0 - pairs.returns1) >= 0.5 * pairs.spread).sum())
    assert 0.1 * len(pairs) < right.clear_pairs < 0.9 * len(pairs) and 0.5 < pairs.spread / spread < 2


def test_a_reward_of_the_wrong_shape_or_a_share_out_of_range_is_one_line_naming_it():
    pbrl = stepped().unwrapped
    pairs = draw_pairs(pbrl, 50, draw_rng(0, session=1))
    with pytest.raises(ValueError, match=r"returned shape \(1,\); the runner needs one reward per"):
        measure(pbrl, pairs, lambda obs, act: np.zeros(1), 1, 500)
    with pytest.raises(ValueError, match=r"reward_saturation returned 1.5; the runner needs a share in"):
        measure(pbrl, pairs, lambda obs, act: obs[:, 0], 1, 500, saturation=lambda obs, act: 1.5)
    row = measure(pbrl, pairs, lambda obs, act: obs[:, 0], 1, 500, saturation=lambda obs, act: float("nan"))
    assert row.saturated is None and heldout_problem([row.to_dict()]) is None


def test_a_reward_network_kept_as_an_attribute_is_not_taken_for_the_reward_method():
    class Agent:  # the third-party example before it had a reward method: self.reward was its network
        def __init__(self):
            self.reward = lambda obs, actions: np.zeros(len(obs))

    meter = HeldOutMeter(stepped().unwrapped, 0, 10, [100])
    meter.attach(Agent())
    meter.after_step(500)
    meter.at_end(500)
    assert meter.reward is None and meter.records() is None


# ----------------------------------------------------------------------------------------- the runner
@pytest.fixture(scope="module")
def rime_cells(tmp_path_factory) -> dict[str, tuple[dict, Path]]:
    """RIME's smoke cell on Reacher with the measurement (1000 pairs) and without it."""
    out = {}
    for name, pairs in (("on", 1000), ("off", 0)):
        folder = tmp_path_factory.mktemp(name)
        out[name] = run_cell(
            Cell("rime", FAST_ENV, 0), dataclasses.replace(PLAN, heldout_pairs=pairs), folder
        )
        out[name] = (out[name], folder)
    return out


def test_every_session_and_the_end_are_measured_on_1000_pairs(rime_cells):
    record, _ = rime_cells["on"]
    rows = record["heldout"]
    assert [(r["session"], r["step"], r["end"]) for r in rows] == [
        (1, 266, False),
        (2, 366, False),
        (3, 466, False),
        (4, 566, False),
        (5, 666, False),
        (5, 800, True),
    ]  # the first step after each session's labels (at 265, 365, ...), then the run's last step
    assert all(r["pairs"] == 1000 and 0 <= r["agreement"] <= 1 and 0 <= r["saturated"] <= 1 for r in rows)
    assert all(0 < r["clear_pairs"] < 1000 for r in rows) and record["seconds"]["heldout"] > 0
    assert record["plan"]["heldout_pairs"] == 1000 and rime_cells["off"][0]["heldout"] is None


def test_the_measurement_changes_nothing_the_algorithm_sees(rime_cells):
    (on, on_dir), (off, off_dir) = rime_cells["on"], rime_cells["off"]
    mine = ("heldout", "plan")
    assert {k: v for k, v in computed(on).items() if k not in mine} == {
        k: v for k, v in computed(off).items() if k not in mine
    }  # the curve, final score, labels, every session's diagnostics
    for name in ("epochs.csv", "sessions.csv"):  # every epoch's loss and trusted / flipped counts
        assert without_seconds(on_dir / "work" / name) == without_seconds(off_dir / "work" / name)
    logs = [StateFile.read(d / "work" / "checkpoint" / "env.npz")["log"] for d in (on_dir, off_dir)]
    assert logs[0].keys() == logs[1].keys() and len(logs[0]["labels"]) == 500
    for key in logs[0]:
        np.testing.assert_array_equal(logs[0][key], logs[1][key])  # every pair asked, and its answer


def without_seconds(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if "seconds" not in k} for row in csv.DictReader(f)]


def test_an_algorithm_without_a_reward_is_recorded_as_none_and_reported_as_a_dash(rime_cells, tmp_path):
    plan = dataclasses.replace(
        PLAN, steps=300, eval_every=300, overrides={target("ZeroPolicy"): {"labels": 5}}
    )
    zero = run_cell(Cell(target("ZeroPolicy"), FAST_ENV, 0), plan, tmp_path / "zero")
    assert zero["feedback_used"] == 5 and zero["heldout"] is None
    for name, record in (("rime", rime_cells["on"][0]), ("zero", zero)):
        (tmp_path / "report" / "cells" / name).mkdir(parents=True)
        write_json(tmp_path / "report" / "cells" / name / "record.json", record)
    text = write_report(tmp_path / "report", repetitions=50).read_text()
    section = text.split("## Reward quality on held-out pairs")[1].split("\n## ")[0]
    rime = next(line for line in section.splitlines() if line.startswith(f"| {FAST_ENV} | rime |"))
    record = rime_cells["on"][0]
    trained = np.mean([s["rational_agreement"] for s in record["diagnostics"]["sessions"]])
    sessions, end = record["heldout"][:-1], record["heldout"][-1]
    means = [np.mean([s[key] for s in sessions]) for key in ("agreement", "agreement_clear")]
    numbers = [trained, *means, end["agreement"], end["agreement_clear"], 0.0]
    assert rime.endswith("| 1 | 5 | " + " | ".join(f"{v:.3f}" for v in numbers) + " |")
    zero_row = next(line for line in section.splitlines() if "ZeroPolicy" in line)
    assert zero_row.endswith("| 0 | 0 | – | – | – | – | – | – |")


def test_old_records_without_the_field_load_and_the_report_leaves_the_section_out(rime_cells, tmp_path):
    old = {k: v for k, v in rime_cells["on"][0].items() if k != "heldout"}
    path = tmp_path / "cells" / "rime" / "record.json"
    path.parent.mkdir(parents=True)
    write_json(path, old)
    assert read_record(path)[1] is None
    assert "Reward quality on held-out pairs" not in write_report(tmp_path, repetitions=50).read_text()
    assert heldout_table.heldout_rows(old) == []


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ({"session": 1}, "'heldout': {'session': 1} is not a list of rows or null"),
        ([{"session": 1}], "'heldout': row 0 has no 'step'"),
        ([{**heldout.HeldOutRow(1, 2, False, 3, 0.5, 1, None, None).to_dict(), "agreement": "0.5"}],
         "'heldout': row 0: 'agreement' is '0.5', not a number or null"),
    ],
)  # fmt: skip
def test_a_record_with_bad_heldout_rows_is_invalid_naming_the_row(rime_cells, tmp_path, rows, message):
    path = tmp_path / "record.json"
    write_json(path, {**rime_cells["on"][0], "heldout": rows})
    assert read_record(path) == (None, message)


def test_the_pair_count_is_a_runner_setting_refused_in_one_line_when_bad():
    for bad in (-1, True, "1000", 2.5):
        with pytest.raises(ValueError) as error:
            RunPlan(heldout_pairs=bad)
        assert (
            str(error.value) == f"heldout_pairs must be an int >= 0 (0: no held-out measurement), got {bad!r}"
        )
    assert RunPlan().heldout_pairs == heldout.HELDOUT_PAIRS == 1000


def test_a_sweep_folder_from_before_the_setting_continues(tmp_path):
    plan = RunPlan(preset="smoke", steps=100, eval_every=100, eval_episodes=1)
    sweep = Sweep([target("ZeroPolicy")], [FAST_ENV], [0], plan)
    assert sweep.run(tmp_path, workers=1, progress=False).finished == 1
    definition = json.loads((tmp_path / "sweep.json").read_text())
    del definition["plan"]["heldout_pairs"]  # as the runner wrote it before
    (tmp_path / "sweep.json").write_text(json.dumps(definition))
    assert sweep.run(tmp_path, workers=1, progress=False).skipped == 1
    assert json.loads((tmp_path / "sweep.json").read_text())["plan"]["heldout_pairs"] == 1000
    with pytest.raises(ValueError, match=r"another plan \(differs in \['heldout_pairs'\]\)"):
        Sweep(sweep.algos, sweep.envs, [0], dataclasses.replace(plan, heldout_pairs=5)).run(
            tmp_path, progress=False
        )


def test_the_meters_state_round_trips_and_a_bad_one_is_refused_in_one_line():
    pbrl = stepped().unwrapped
    meter = HeldOutMeter(pbrl, 0, 100, [100, 200])
    meter.reward = lambda obs, act: obs[:, 0]
    pbrl.query([0], [60])
    meter.after_step(300)
    again = HeldOutMeter(pbrl, 0, 100, [100, 200])
    again.load_state_dict(json.loads(json.dumps(meter.state_dict())), "evaluation.json")
    assert again.rows == meter.rows and again.state_dict() == meter.state_dict()
    assert [(r.session, r.step) for r in again.rows] == [(2, 300)]
    with pytest.raises(ValueError, match=r"^evaluation.json: field 'heldout.seen' is -1, not a number >= 0$"):
        again.load_state_dict({**meter.state_dict(), "seen": -1}, "evaluation.json")
    bad_rows = {**meter.state_dict(), "rows": [{"session": 1}]}
    with pytest.raises(ValueError, match=r"^evaluation.json: field 'heldout.rows': row 0 has no 'step'$"):
        again.load_state_dict(bad_rows, "evaluation.json")
    assert again.rows == meter.rows  # nothing applied


def test_the_modules_examples_run():
    import doctest

    for module in (heldout, heldout_table):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0

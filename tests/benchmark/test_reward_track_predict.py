"""The reward track's prediction analysis: its ranking of learners against the RL track's final returns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pbrl_envs.reward_track.predict import DEFAULT_MATCH, correlate, pooled_spearman, rl_finals, track_values

W, B = ("Walker-walk", "mistake0.3"), ("Button-press", "mistake0.3")


def test_pooled_spearman_is_one_when_every_group_agrees_and_minus_one_when_reversed():
    groups = [
        (np.array([0.7, 0.8, 0.9]), np.array([1.0, 2.0, 3.0])),
        (np.array([0.6, 0.5]), np.array([5.0, 4.0])),
    ]
    assert pooled_spearman(groups) == pytest.approx(1.0)
    assert pooled_spearman([(t, -r) for t, r in groups]) == pytest.approx(-1.0)
    # a group whose RL returns tie adds nothing; one that disagrees pulls the pool below 1
    assert pooled_spearman([groups[0], (np.array([0.6, 0.5]), np.array([0.0, 0.0]))]) == pytest.approx(1.0)
    mixed = pooled_spearman([groups[0], (np.array([0.6, 0.5]), np.array([4.0, 5.0]))])
    assert -1.0 < mixed < 1.0
    assert pooled_spearman([(np.array([0.5]), np.array([1.0]))]) is None


def test_disagreements_name_the_pairs_the_rl_track_orders_the_other_way():
    track = {(*W, "pebble"): [0.70, 0.71, 0.69], (*W, "rime"): [0.80, 0.79], (*W, "adt"): [0.75, 0.74],
             (*B, "pebble"): [0.60, 0.62], (*B, "rime"): [0.65, 0.66]}  # fmt: skip
    rl = {(*W, "pebble"): [300.0, 310.0], (*W, "rime"): [500.0, 480.0], (*W, "adt"): [200.0, 210.0],
          (*B, "pebble"): [0.0, 0.0], (*B, "rime"): [0.0, 0.0], (*B, "ls"): [1.0]}  # fmt: skip
    found = correlate(track, rl, seed=0, repetitions=300)
    assert found.points == 5  # ls has no reward-track value: not a point
    walker = next(g for g in found.groups if g.task == "Walker-walk")
    assert walker.learners == ("rime", "adt", "pebble") and walker.spearman == pytest.approx(0.5)
    assert found.disagreements == (("Walker-walk", "mistake0.3", "adt", "pebble"),)  # Button-press ties in RL
    assert found.spearman == pytest.approx(0.5)
    assert found.low <= found.spearman <= found.high
    assert correlate(track, rl, seed=0, repetitions=300) == found  # seeded
    from pbrl_envs.reward_track.predict import prediction_section

    text = "\n".join(prediction_section(found, ["rl/dir"], "held-out agreement"))
    assert "Pooled within-group Spearman: 0.50 [" in text and "5 points in 2 groups" in text
    assert "- Walker-walk, mistake0.3: adt vs pebble" in text
    assert "| Walker-walk | mistake0.3 | rime, adt, pebble |" in text
    perfect = correlate({**track, (*W, "adt"): [0.6, 0.61]}, rl, repetitions=300)
    assert perfect.spearman == pytest.approx(1.0) and perfect.disagreements == ()


def test_a_non_finite_value_is_one_line_naming_the_point():
    message = r"\('Walker-walk', 'mistake0.3', 'rime'\): the RL values must be finite"
    with pytest.raises(ValueError, match=message):
        correlate({(*W, "rime"): [0.7]}, {(*W, "rime"): [float("nan")]})


def _rl_record(algo: str, task: str, teacher: str, seed: int, final: float) -> dict:
    return {"cell": {"algo": algo, "env_id": f"PbRL/{task}-{teacher}-v0", "seed": seed}, "task": task,
            "teacher": teacher, "final": final, "pbrl": True}  # fmt: skip


def test_rl_finals_match_algorithms_to_learners(tmp_path, monkeypatch):
    records = [_rl_record("rime", *W, 0, 400.0), _rl_record("rime-no-ws", *W, 0, 350.0),
               _rl_record("pebble", *W, 1, 300.0), _rl_record("pebble", *W, 0, 320.0),
               _rl_record("surf", *W, 0, 100.0)]  # fmt: skip
    (tmp_path / "sweep.json").write_text("{}")
    import pbrl_envs.benchmark.sweep as sweep

    monkeypatch.setattr(sweep, "read_records", lambda folder: (records, {}))
    found = rl_finals([tmp_path], DEFAULT_MATCH)
    full_rime = (*W, "rime_agent.reward_learners:RimeWarmStart")
    assert found[full_rime] == found[(*W, "rime-ws")] == [400.0] and found[(*W, "rime")] == [350.0]
    assert sorted(found[(*W, "pebble")]) == [300.0, 320.0] and not any(k[2] == "surf" for k in found)
    with pytest.raises(ValueError, match="both hold rime on PbRL/Walker-walk-mistake0.3-v0, seed 0"):
        rl_finals([tmp_path, tmp_path], DEFAULT_MATCH)
    with pytest.raises(ValueError, match="no sweep.json"):
        rl_finals([tmp_path / "nothing"], DEFAULT_MATCH)


def test_track_values_group_the_metric_by_seed_and_leave_out_none():
    def record(learner: str, seed: int, value: float | None) -> dict:
        return {"cell": {"learner": learner, "task": W[0], "teacher": W[1], "seed": seed}, "teacher": W[1],
                "metrics": {"agreement": value}}  # fmt: skip

    found = track_values([record("rime", 1, 0.8), record("rime", 0, 0.7), record("pebble", 0, None)])
    assert found == {(*W, "rime"): [0.7, 0.8]}
    assert json.dumps(list(found))  # plain keys


def test_the_report_ends_with_the_prediction_when_given_rl_sweeps(tmp_path, monkeypatch, capsys):
    from pbrl_envs.benchmark.cli import main

    here = Path(__file__).resolve().parent / "test_reward_track_cli.py"
    out = tmp_path / "out"
    argv = ["reward", "run", "--learners", f"{here}:TinyBT", "--tasks", "Reacher", "--teachers", "mistake0.3",
            "--seeds", "0-1", "--labels", "20", "--per-session", "10", "--heldout-pairs", "50",
            "--policies", "random,linear", "--episodes", "3", "--cache", str(tmp_path / "cache"),
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    rl = tmp_path / "rl"
    rl.mkdir()
    (rl / "sweep.json").write_text("{}")
    import pbrl_envs.benchmark.sweep as sweep

    records = [_rl_record("tinybt-algo", "Reacher", "mistake0.3", s, float(s)) for s in (0, 1)]
    monkeypatch.setattr(sweep, "read_records", lambda folder: (records, {}))
    capsys.readouterr()
    assert main(["reward", "report", str(out), "--rl", str(rl), "--match", f"{here}:TinyBT=tinybt-algo"]) == 0
    text = (out / "report.md").read_text()
    assert "## Does it predict the RL track?" in text and f"`{rl}`" in text
    assert "No task and teacher ranks two learners apart" in text  # one learner: nothing to rank
    assert main(["reward", "report", str(out), "--match", "nonsense"]) == 2
    assert "--match 'nonsense': give LEARNER=ALGO" in capsys.readouterr().err
    assert main(["reward", "report", str(out)]) == 0
    assert "Does it predict" not in (out / "report.md").read_text()

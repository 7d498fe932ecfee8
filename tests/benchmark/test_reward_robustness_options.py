"""``benchmarks/reward_robustness.py`` on bad options: one line naming the value, before any work."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "reward_robustness.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("reward_robustness", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (
            ["--tasks", "Hammer", "Walker-fly"],
            "--tasks: unknown Walker-fly; allowed: the tasks of pbrl_envs.TASKS, e.g. Hammer",
        ),
        (["--eps", "0.3", "1.5"], "--eps: 1.5 outside [0, 1]"),
        (["--episodes", "2"], "--episodes 2: at least 3 (every third episode is held out)"),
        (["--labels", "0"], "--labels 0: at least 1"),
        (["--seeds", "0", "-1"], "--seeds -1: at least 0"),
        (["--max-epochs", "0"], "--max-epochs 0: at least 1"),
        (["--labels", "50", "--per-session", "100"], "--per-session 100 exceeds --labels 50"),
        (["--min-epochs", "20", "--max-epochs", "10"], "--min-epochs 20 exceeds --max-epochs 10"),
        (["--noise", "-0.1"], "--noise -0.1 and --clear-gap 0.5: both must be >= 0"),
    ],
)
def test_a_bad_option_is_named_in_one_line(script, options, message):
    args = script.build_parser().parse_args([*options, "--out", "unused"])
    assert script.invalid_options(args) == message


def test_the_defaults_and_the_committed_grids_options_are_valid(script):
    committed = "--eps 0.3 --labels 1000 --per-session 100 --episodes 6 --max-epochs 50 --min-epochs 17"
    for options in ([], committed.split()):
        assert script.invalid_options(script.build_parser().parse_args([*options, "--out", "x"])) is None


def test_merge_needs_every_part_and_combines_them(script, tmp_path, monkeypatch):
    run = {"task": "Hammer", "method": "CE (PEBBLE)", "eps": 0.3, "agreement": 0.8, "agreement_clear": 0.9,
           "clear_frac": 0.7, "spearman": 0.8, "label_noise": 0.3, "epochs": 100, "detect_recall": 0.0,
           "detect_precision": float("nan"), "flagged_frac": 0.0, "tau_lower": float("nan"),
           "commit": "abc"}  # fmt: skip
    for seed in (0, 1):
        part = tmp_path / f"part{seed}"
        part.mkdir()
        (part / "results.json").write_text(json.dumps({"command": f"c{seed}", "seconds": 1.0,
                                                       "runs": [{**run, "seed": seed}]}))  # fmt: skip
    out = tmp_path / "merged"
    argv = ["reward_robustness.py", "--merge", str(tmp_path / "part0"), str(tmp_path / "nopart")]
    monkeypatch.setattr(sys, "argv", [*argv, "--out", str(out)])
    with pytest.raises(SystemExit) as stop:
        script.main()
    assert str(stop.value).endswith(f": error: --merge: no results.json in {tmp_path / 'nopart'}")
    assert not out.exists()
    argv[3] = str(tmp_path / "part1")
    monkeypatch.setattr(sys, "argv", [*argv, "--out", str(out)])
    script.main()
    merged = json.loads((out / "results.json").read_text())
    assert [r["seed"] for r in merged["runs"]] == [0, 1] and merged["command"] == "c0 && c1"

"""``benchmarks/reward_robustness.py``, a thin call of the reward track: its options, checked and mapped."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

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
        (["--warm-steps", "0"], "--warm-steps 0: at least 1"),
    ],
)
def test_a_bad_option_is_named_in_one_line(script, options, message):
    args = script.build_parser().parse_args([*options, "--out", "unused"])
    assert script.invalid_options(args) == message


def test_the_defaults_and_the_committed_grids_options_are_valid(script):
    committed = "--eps 0.3 --labels 1000 --per-session 100 --episodes 6 --max-epochs 50 --min-epochs 17"
    for options in ([], committed.split()):
        assert script.invalid_options(script.build_parser().parse_args([*options, "--out", "x"])) is None


@pytest.mark.parametrize("retired", [["--merge", "a"], ["--gap-bins"]])
def test_the_retired_options_are_refused(script, retired, capsys):
    with pytest.raises(SystemExit):
        script.build_parser().parse_args([*retired, "--out", "x"])
    assert "unrecognized arguments" in capsys.readouterr().err


def test_the_options_map_onto_a_reward_sweep(script, tmp_path):
    from pbrl_envs.reward_track.learner import load_learner

    options = ["--tasks", "Hammer", "Walker-walk", "--eps", "0", "0.3", "--seeds", "1", "2", "--methods",
               "CE (PEBBLE)", "RIME + warm start (paper)", "RIME (official, no first-session flips)",
               "--labels", "500", "--per-session", "50", "--episodes", "9", "--noise", "0.2",
               "--held-out-pairs", "700", "--clear-gap", "0.25", "--hidden", "64", "--max-epochs", "12",
               "--warm-steps", "30", "--cache", str(tmp_path), "--out", str(tmp_path / "out")]  # fmt: skip
    sweep = script.sweep_of(script.build_parser().parse_args(options))
    ws, no_flips = (
        script.METHODS["RIME + warm start (paper)"],
        script.METHODS["RIME (official, no first-session flips)"],
    )
    assert list(sweep.learners) == ["pebble", ws, no_flips] and list(sweep.tasks) == ["Hammer", "Walker-walk"]
    assert list(sweep.teachers) == ["oracle", "mistake0.3"] and list(sweep.seeds) == [1, 2]
    plan = sweep.plan
    assert (plan.labels, plan.per_session, plan.episodes, plan.action_noise) == (500, 50, 9, 0.2)
    assert (plan.heldout_pairs, plan.clear_gap, plan.snapshots) == (700, 0.25, str(tmp_path / "snapshots"))
    assert plan.overrides["pebble"] == {"reward.hidden_dim": 64, "reward.max_epochs": 12}
    assert plan.overrides[ws] == {"reward.hidden_dim": 64, "reward.max_epochs": 12, "warm_start_calls": 30}
    assert load_learner(no_flips).own == {"denoise.first_session_flips": False}
    assert load_learner(ws).own == {"warm_start.target": "paper"} and load_learner(ws).variant == "rime"
    for method, learner in script.METHODS.items():  # every method is a learner the track loads
        assert callable(load_learner(learner)), method


def tiny_segments(segments: int = 12, horizon: int = 5, obs_dim: int = 3, act_dim: int = 2, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(segments, horizon, obs_dim)).astype(np.float32),
            rng.uniform(-1, 1, size=(segments, horizon, act_dim)).astype(np.float32))  # fmt: skip


@pytest.mark.parametrize("target", ["official", "paper"])
def test_the_warm_start_runs_the_agents_warm_start_on_the_segments_states(target):
    from rime_agent import RIMEConfig
    from rime_agent.pool_warm_start import warm_start_on_segments
    from rime_agent.reward_training import build_reward_learner

    obs, act = tiny_segments()
    config = RIMEConfig.preset("smoke", "rime").override({
        "warm_start.target": target, "warm_start.updates": 5 if target == "official" else 1,
        "warm_start.batch_size": 8, "sac.batch_size": 8, "pretrain.log_distance": target == "paper",
        "reward.hidden_dim": 8,
    })  # fmt: skip

    def run(seed: int):
        model, trainer = build_reward_learner(config, 3, 2, torch.Generator().manual_seed(0))
        before = [p.detach().clone() for p in model.parameters()]
        out = warm_start_on_segments(obs, act, config, trainer, 150, np.random.SeedSequence(seed).spawn(2))
        return out, before, [p.detach().clone() for p in model.parameters()]

    out, before, after = run(0)
    assert out["ws_reward_count"] == 150 * 8  # every call drew one SAC batch of sac.batch_size rows
    assert np.isfinite(out["ws_loss_first"]) and out["ws_loss_last"] < out["ws_loss_first"]
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    again, _, after_again = run(0)
    assert again == out and all(torch.equal(a, b) for a, b in zip(after, after_again, strict=True))
    other, _, _ = run(1)
    assert other != out
    with pytest.raises(ValueError, match="^warm-start calls must be an int >= 1, got 0$"):
        warm_start_on_segments(obs, act, config, build_reward_learner(config, 3, 2, torch.Generator())[1], 0,
                               np.random.SeedSequence(0).spawn(2))  # fmt: skip

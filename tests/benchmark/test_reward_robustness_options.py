"""``benchmarks/reward_robustness.py`` on bad options: one line naming the value, before any work."""

from __future__ import annotations

import importlib.util
import json
import sys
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
        (["--gap-bins", "--merge", "a"], "--merge and --gap-bins: one at a time"),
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


def tiny_pool(segments: int = 12, horizon: int = 5, obs_dim: int = 3, act_dim: int = 2, seed: int = 0):
    """A pool of random segments, every third one held out; returns the script's Pool."""
    rng = np.random.default_rng(seed)
    return dict(
        obs=rng.normal(size=(segments, horizon, obs_dim)).astype(np.float32),
        act=rng.uniform(-1, 1, size=(segments, horizon, act_dim)).astype(np.float32),
        rewards=rng.normal(size=(segments, horizon)),
        policy=np.zeros(segments, dtype=np.int64),
        held_out=np.arange(segments) % 3 == 2,
    )


@pytest.mark.parametrize("target", ["official", "paper"])
def test_the_warm_start_runs_the_agents_warm_start_on_the_training_states(script, target):
    from rime_agent import RIMEConfig
    from rime_agent.reward_training import build_reward_learner

    pool = script.Pool(**tiny_pool())
    config = RIMEConfig.preset("smoke", "rime").override({
        "warm_start.target": target, "warm_start.updates": 5 if target == "official" else 1,
        "warm_start.batch_size": 8, "sac.batch_size": 8, "pretrain.log_distance": target == "paper",
        "reward.hidden_dim": 8,
    })  # fmt: skip

    def run(seed: int):
        model, trainer = build_reward_learner(config, 3, 2, torch.Generator().manual_seed(0))
        before = [p.detach().clone() for p in model.parameters()]
        out = script.warm_start(pool, config, trainer, 150, tuple(np.random.SeedSequence(seed).spawn(2)))
        return out, before, [p.detach().clone() for p in model.parameters()]

    out, before, after = run(0)
    assert out["ws_reward_count"] == 150 * 8  # every call drew one SAC batch of sac.batch_size rows
    assert np.isfinite(out["ws_loss_first"]) and out["ws_loss_last"] < out["ws_loss_first"]
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    again, _, after_again = run(0)
    assert again == out and all(torch.equal(a, b) for a, b in zip(after, after_again, strict=True))
    other, _, _ = run(1)
    assert other != out


def test_the_training_pairs_are_the_earlier_draws_and_the_gaps_theirs(script):
    pool = script.Pool(**tiny_pool())
    for seed in (0, 3):
        rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])  # the draws before issue 40
        earlier = rng.choice(np.flatnonzero(~pool.held_out), size=(50, 2))
        earlier = earlier[earlier[:, 0] != earlier[:, 1]]
        generator, pairs = script.training_pairs(pool, seed, 50)
        np.testing.assert_array_equal(pairs, earlier)
        assert generator.integers(10**9) == rng.integers(10**9)  # the held-out pairs' draws follow
        assert not pool.held_out[pairs].any()
    returns = pool.rewards.sum(axis=1)
    gaps = np.concatenate([np.abs(np.subtract(*returns[script.training_pairs(pool, s, 50)[1]].T))
                           for s in (0, 3)]) / returns[~pool.held_out].std()  # fmt: skip
    shares = script.gap_shares(pool, [0, 3], 50)
    assert shares["pairs"] == len(gaps) and shares["below_0.5"] == pytest.approx((gaps < 0.5).mean())
    assert shares["median_gap"] == pytest.approx(np.median(gaps))


def test_gap_bins_measure_detection_and_the_kl_per_bin(script, tmp_path):
    gap = np.array([0.0, 0.05, 0.05, 0.05, 0.3, 0.3, 3.0, 3.0])
    corrupted = np.array([False, True, False, False, True, False, True, False])
    flagged = np.array([True, False, True, False, True, True, True, False])
    kl = np.array([0.7, 0.6, 0.7, 0.8, 2.0, 8.0, 5.0, 0.01])
    record = {"task": "Hammer", "method": "RIME (official)", "eps": 0.3, "seed": 0, "gap": gap,
              "corrupted": corrupted, "flagged": flagged, "kl": kl}  # fmt: skip
    rows = script.gap_bins([record, {**record, "seed": 1}])
    assert [r["pairs"] for r in rows] == [8, 0, 4, 0, 0, 4]  # two seeds pooled, bins [0, 0.1) ... [2, inf)
    near = rows[0]
    assert near["share"] == 0.5 and near["corrupted"] == 0.25 and near["flagged"] == 0.5
    assert near["precision"] == 0.0 and near["recall"] == 0.0
    assert near["kl_corrupted"] == pytest.approx(0.6) and near["kl_clean"] == pytest.approx(2.2 / 3)
    assert near["kl_auc"] == 0.0  # the corrupted label's KL is the smallest: small loss keeps it
    assert rows[2]["precision"] == 0.5 and rows[2]["recall"] == 1.0 and rows[2]["kl_auc"] == 0.0
    assert np.isnan(rows[1]["precision"]) and rows[5]["kl_auc"] == 1.0
    assert near["clean_above_upper"] == 0.0 and rows[2]["clean_above_upper"] == 1.0  # KL 8 > 3 ln 10
    (tmp_path / "pairs").mkdir()
    np.savez_compressed(script.pairs_path(tmp_path, "Hammer", "RIME (official)", 0.3, 0), **record)
    script.write_gap_bins(tmp_path, {"Hammer": script.Pool(**tiny_pool())}, [0], 20, "cmd")
    summary = json.loads((tmp_path / "gap_bins.json").read_text())
    assert summary["bins"][0]["pairs"] == 4 and summary["shares"]["Hammer"]["pairs"] <= 20
    assert "| Hammer | RIME (official) | 0.3 | [0, 0.1) | 0.500 |" in "\n".join(script.gap_table(summary))

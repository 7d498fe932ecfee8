"""The reference learners' track settings: mixed precision, and RIME's warm start on the first session."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pbrl_envs import RewardLearnerConfig


def _config(**overrides) -> RewardLearnerConfig:
    return RewardLearnerConfig("Reacher", obs_dim=3, act_dim=2, segment_length=5, seed=7, labels=16,
                               per_session=8, preset="smoke", overrides=overrides)  # fmt: skip


def _session(seed: int = 0):
    rng = np.random.default_rng(seed)
    o, a = rng.normal(size=(2, 8, 5, 3)).astype(np.float32), rng.normal(size=(2, 8, 5, 2)).astype(np.float32)
    return o[0], a[0], o[1], a[1], rng.integers(0, 2, 8).astype(np.float32)


def test_mixed_precision_trains_in_bf16_and_scores_in_float32():
    from rime_agent.reward_learners import Pebble
    from rime_agent.reward_mixed_precision import MixedPrecisionEnsemble
    from rime_agent.reward_model import RewardEnsemble

    mixed, full = Pebble(_config(mixed_precision=True)), Pebble(_config(mixed_precision=False))
    assert type(mixed.model) is MixedPrecisionEnsemble and type(full.model) is RewardEnsemble
    for a, b in zip(mixed.model.parameters(), full.model.parameters(), strict=True):
        assert torch.equal(a, b)  # the same initial weights: only the training passes differ
    obs = torch.randn(4, 5, 3)
    act = torch.randn(4, 5, 2)
    assert not torch.equal(mixed.model(obs, act), full.model(obs, act))  # bf16 layers
    mixed.fit_session(*_session())
    full.fit_session(*_session())
    flat_o, flat_a = obs.reshape(-1, 3).numpy(), act.reshape(-1, 2).numpy()
    predicted = mixed.reward(flat_o, flat_a)
    plain = RewardEnsemble(3, 2, mixed.config.reward.ensemble_size, mixed.config.reward.hidden_dim,
                           mixed.config.reward.hidden_layers)  # fmt: skip
    plain.load_state_dict(mixed.model.state_dict())
    np.testing.assert_array_equal(predicted, plain.predict_rewards(flat_o, flat_a))  # scored in float32
    assert not np.array_equal(predicted, full.reward(flat_o, flat_a))
    assert mixed.diagnostics()["mixed_precision"] and not full.diagnostics()["mixed_precision"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [({"mixed_precision": "yes"}, "mixed_precision must be auto, true or false, got 'yes'"),
     ({"warm_start_calls": 0}, "warm_start_calls must be an int >= 1, got 0")],
)  # fmt: skip
def test_a_bad_track_setting_is_one_line(overrides, message):
    from rime_agent.reward_learners import RimeWarmStart

    with pytest.raises(ValueError, match=f"^{message}$"):
        RimeWarmStart(_config(**overrides))


def test_rime_ws_warm_starts_once_on_the_first_sessions_distinct_segments(monkeypatch):
    import rime_agent.pool_warm_start as pool_warm_start
    from rime_agent.reward_learners import Rime, RimeWarmStart, RimeWarmStartPaper

    seen = []
    real = pool_warm_start.warm_start_on_segments

    def spy(obs, act, config, trainer, calls, seeds):
        seen.append((obs.shape, calls, config.warm_start.target))
        return real(obs, act, config, trainer, calls, seeds)

    monkeypatch.setattr(pool_warm_start, "warm_start_on_segments", spy)
    settings = {"warm_start_calls": 5, "sac.batch_size": 8, "warm_start.batch_size": 8}
    o0, a0, o1, a1, labels = _session()
    o1[:2], a1[:2] = o0[:2], a0[:2]  # two segments in two pairs each: 14 distinct segments
    learner = RimeWarmStart(_config(**settings))
    learner.fit_session(o0, a0, o1, a1, labels)
    learner.fit_session(*_session(1))
    assert seen == [((14, 5, 3), 5, "official")]  # once, before the first session's training
    warm = learner.diagnostics()["warm_start"]
    assert warm["ws_reward_count"] == 5 * 8 and np.isfinite(warm["ws_loss_last"])
    again = RimeWarmStart(_config(**settings))
    again.fit_session(o0, a0, o1, a1, labels)
    assert again.diagnostics()["warm_start"] == learner.diagnostics()["warm_start"]  # seeded
    RimeWarmStartPaper(_config(**settings)).fit_session(o0, a0, o1, a1, labels)
    assert seen[-1][2] == "paper"
    plain = Rime(_config(**settings))
    plain.fit_session(o0, a0, o1, a1, labels)
    assert plain.diagnostics()["warm_start"] is None and len(seen) == 3


def test_the_judging_pass_scores_each_distinct_segment_once_with_the_same_logits():
    from rime_agent.reward_learners import Pebble, Rime

    o0, a0, o1, a1, labels = _session()
    o1[:3], a1[:3] = o0[5:8], a0[5:8]  # three segments in two pairs each: 13 distinct
    rime = Rime(_config(mixed_precision=False))
    rime.fit_session(o0, a0, o1, a1, labels)
    assert len(rime.segments.arrays()[0]) == 13 and rime.segments.pairs[0].shape == (8,)
    pairs = rime.data.pairs
    distinct = rime.model.pair_logits(pairs, 2)
    own = type(rime.model).pair_logits(rime.model, pairs, 2)
    torch.testing.assert_close(distinct, own, rtol=1e-5, atol=1e-5)
    other = tuple(p[:3] for p in pairs)  # not every label so far: the ensemble's own method
    torch.testing.assert_close(rime.model.pair_logits(other, 2), own[:, :3], rtol=1e-5, atol=1e-5)
    assert "pair_logits" not in vars(Pebble(_config()).model)  # no discriminator, no judging pass


def test_budget_steps_give_each_cell_the_rl_tracks_labels_capped_by_labels():
    from pbrl_envs import protocol_for
    from pbrl_envs.reward_track.cells import RewardPlan

    plan = RewardPlan(budget_steps=120_000, labels=10_000)
    for task, eps in (("Walker-walk", 0.1), ("Walker-walk", 0.3), ("Hammer", 0.3), ("Button-press", 0.0)):
        rl = protocol_for(task, eps).scaled(120_000)
        assert plan.schedule(task, eps) == (rl.total_feedback, rl.feedback_per_session)
    assert plan.schedule("Walker-walk", 0.3) == (1000, 100) and plan.schedule("Hammer", 0.3) == (8400, 400)
    capped = RewardPlan(budget_steps=120_000, labels=1000)
    assert capped.schedule("Hammer", 0.3) == (1000, 400) and capped.schedule("Walker-walk", 0.1) == (500, 50)
    assert RewardPlan(labels=300, per_session=30).schedule("Hammer", 0.3) == (300, 30)  # no budget_steps
    with pytest.raises(ValueError, match=r"^budget_steps must be an int >= 1 or None, got 0$"):
        RewardPlan(budget_steps=0)


def test_settings_reach_every_learner_beneath_its_own(tmp_path):
    from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, run_reward_cell

    plan = RewardPlan(labels=20, per_session=10, heldout_pairs=20, policies=("random", "linear"), episodes=3,
                      cache=str(tmp_path / "cache"), preset="smoke",
                      settings={"reward.hidden_dim": 8, "mixed_precision": False},
                      overrides={"rime": {"reward.hidden_dim": 4}})  # fmt: skip
    for learner, width in (("pebble", 8), ("rime", 4)):
        record = run_reward_cell(RewardCell(learner, "Reacher", "mistake0.3", 0), plan, tmp_path / learner)
        assert record["diagnostics"]["hidden_dim"] == width and not record["diagnostics"]["mixed_precision"]
    with pytest.raises(ValueError, match="^settings must be a table of KEY = VALUE, got 3$"):
        RewardPlan(settings=3)


def test_the_reference_grids_two_sweep_files_share_one_plan_and_cover_every_reference_learner():
    from pathlib import Path

    from pbrl_envs.reward_track import cli
    from pbrl_envs.reward_track.cells import RewardPlan
    from pbrl_envs.reward_track.learner import available_learners

    root = Path(__file__).resolve().parents[2] / "benchmarks" / "sweeps"
    found = {}
    for name in ("reward_track_reference.toml", "reward_track_reference_ablations.toml"):
        args = cli._parser().parse_args(["run", "--sweep", str(root / name)])
        s = cli._settings(args)
        fields = {k: (tuple(v) if k == "policies" else v) for k, v in s.items() if k in cli._PLAN_KEYS}
        plan = RewardPlan(**fields, overrides=s["overrides"], settings=s.get("settings", {}))
        found[name] = (s, plan)
    (main, plan), (ablations, same) = found.values()
    assert plan == same and main["out"] == ablations["out"] and plan.budget_steps == 120_000
    assert set(main["learners"]) | set(ablations["learners"]) >= set(available_learners())
    assert (main["seeds"], ablations["seeds"]) == ("0-4", "0-2") and "pebble" in main["learners"]
    assert plan.settings["reward.max_epochs"] == 10

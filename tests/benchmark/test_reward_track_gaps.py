"""The reward track's gap bins: agreement and corruption detection by a pair's true return gap."""

from __future__ import annotations

import numpy as np

from pbrl_envs.reward_track.metrics import gap_bins


def test_gap_bins_measure_detection_and_agreement_per_bin():
    gap = np.array([0.0, 0.05, 0.05, 0.05, 0.3, 0.3, 3.0, 3.0])
    corrupted = np.array([False, True, False, False, True, False, True, False])
    flagged = np.array([True, False, True, False, True, True, True, False])
    agree = np.array([True, False, False, True, True, False, True, True])
    rows = gap_bins(gap, agree, corrupted, flagged)
    assert [r["pairs"] for r in rows] == [4, 0, 2, 0, 0, 2]  # [0, 0.1) ... [2, open)
    near, empty, mid, *_, far = rows
    assert near["corrupted"] == 0.25 and near["flagged"] == 0.5
    assert near["precision"] == 0.0 and near["recall"] == 0.0
    assert near["agreement"] == 1 / 3  # the tie (gap 0) has no order to agree with
    assert empty["agreement"] is None and empty["precision"] is None
    assert mid["precision"] == 0.5 and mid["recall"] == 1.0 and mid["agreement"] == 0.5
    assert far["gap_hi"] is None and far["agreement"] == 1.0
    only_gap = gap_bins(gap)
    assert set(only_gap[0]) == {"gap_lo", "gap_hi", "pairs"}


def test_a_cell_records_its_gap_bins(tmp_path):
    from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, run_reward_cell

    plan = RewardPlan(labels=30, per_session=10, heldout_pairs=50, policies=("random", "linear"), episodes=6,
                      cache=str(tmp_path / "cache"))  # fmt: skip
    cell = RewardCell("pbrl_envs.reward_track.cells:ActionSize", "Reacher", "mistake0.3", 0)
    record = run_reward_cell(cell, plan, tmp_path / "cell")
    bins = record["gap_bins"]
    assert sum(r["pairs"] for r in bins["training"]) == record["labels"]["given"]
    assert sum(r["pairs"] for r in bins["heldout"]) == record["metrics"]["heldout_pairs"]
    assert all("precision" not in r for r in bins["training"])  # ActionSize flags nothing
    corrupted = sum(r["pairs"] * (r["corrupted"] or 0) for r in bins["training"])
    assert round(corrupted) == round(record["labels"]["corrupted"] * record["labels"]["given"])

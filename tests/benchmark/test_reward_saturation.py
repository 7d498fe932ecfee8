"""benchmarks/reward_saturation.py: its saturation measures, and that its replay is the cell's own run."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rime_agent import RIME
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_model import RewardEnsemble

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "rime_agent"))
from rime_helpers import FAST_ENV, tiny_config  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "reward_saturation.py"
spec = importlib.util.spec_from_file_location("reward_saturation", SCRIPT)
reward_saturation = importlib.util.module_from_spec(spec)
spec.loader.exec_module(reward_saturation)


def one_pair_dataset(rng: np.random.Generator) -> PreferenceDataset:
    data = PreferenceDataset(segment_length=4, obs_dim=3, act_dim=1)
    o, a = rng.normal(size=(2, 1, 4, 3)).astype(np.float32), rng.normal(size=(2, 1, 4, 1)).astype(np.float32)
    data.add(o[0], a[0], o[1], a[1], np.ones(1, np.float32), np.arange(1), np.arange(1), np.arange(1))
    return data


def test_a_saturated_member_and_a_linear_one_are_told_apart():
    model = RewardEnsemble(3, 1, ensemble_size=2, hidden_dim=8, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        dead, alive = model.members[0][-2], model.members[1][-2]
        dead.weight.zero_(), dead.bias.fill_(10.0)  # z = 10 everywhere: reward 1, no gradient
        alive.weight.zero_(), alive.bias.zero_()  # z = 0 everywhere: tanh's slope 1
    data = one_pair_dataset(np.random.default_rng(0))
    dead_stats, alive_stats = reward_saturation.member_stats(model, data)
    assert dead_stats["saturated"] == 1.0 and dead_stats["z_min"] == dead_stats["z_max"] == 10.0
    # float32's tanh(10) is exactly 1, so the slope autograd uses (1 - tanh^2) is exactly 0
    assert dead_stats["slope"] == 0.0 and dead_stats["reward_std"] == 0.0
    assert math.tanh(10.0) != 1.0
    assert alive_stats["saturated"] == 0.0 and alive_stats["slope"] == 1.0
    assert dead_stats["out_weight_norm"] == alive_stats["out_weight_norm"] == 0.0


def test_the_replay_of_a_cell_trains_the_cell_again(tmp_path):
    cell = tmp_path / "cell"
    RIME(FAST_ENV, tiny_config("rime"), seed=3, run_dir=cell / "work").learn()
    with open(cell / "work" / "epochs.csv", newline="") as f:
        epochs = list(csv.DictReader(f))
    assert len(epochs) > 0
    result = reward_saturation.replay(cell, 700, {})
    assert result["epochs_matching_cell"] == f"{len(epochs)}/{len(epochs)}"
    whens = [row["when"] for row in result["timeline"]]
    assert whens.count("before") == 3 and whens.count("epoch") == len(epochs)  # sessions at 300, 400, 500
    targets = result["warm_start_targets"]
    assert targets["count"] > 0 and 0 <= targets["at_plus_one"] + targets["at_minus_one"] <= targets["count"]
    assert all(len(row["members"]) == 3 for row in result["timeline"])
    json.dumps(result)  # the record is JSON-ready
    (cell / "record.json").write_text(json.dumps({"final": -12.5}))  # the runner's record: its final metric
    final = reward_saturation.final_stats(cell)
    assert (final["algo"], final["seed"], final["final"], final["epochs"]) == ("rime", 3, -12.5, len(epochs))
    # the checkpoint's ensemble is the one the replay's last epoch measured, on the same (all) labels
    for measured, replayed in zip(final["members"], result["timeline"][-1]["members"], strict=True):
        assert measured == pytest.approx(replayed)
    assert all(m["hidden_l1"] > 0 for m in final["members"])
    changed = reward_saturation.replay(cell, 700, {"reward.learning_rate": 1e-3})
    assert changed["epochs_matching_cell"] != result["epochs_matching_cell"]  # a different run is told apart


def test_bad_overrides_and_cells_are_refused(tmp_path):
    assert reward_saturation.parse_overrides(["warm_start.delta=0.05", "denoise.semantics=official"]) == {
        "warm_start.delta": 0.05, "denoise.semantics": "official"
    }
    with pytest.raises(SystemExit, match="--set takes key=value.*'delta'"):
        reward_saturation.parse_overrides(["delta"])
    with pytest.raises(SystemExit, match="has no work/config.json"):
        reward_saturation.main(["--cell", str(tmp_path)])
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "config.json").write_text("{}")
    (tmp_path / "work" / "epochs.csv").write_text("")
    with pytest.raises(SystemExit, match="has no record.json"):
        reward_saturation.main(["--final", "--cell", str(tmp_path)])
    with pytest.raises(SystemExit, match="a replay takes one --cell, got 2"):
        reward_saturation.main(["--cell", str(tmp_path), str(tmp_path)])
    with pytest.raises(SystemExit, match="--steps must be a positive number of env steps, got 0"):
        reward_saturation.main(["--cell", str(tmp_path), "--steps", "0"])

"""benchmarks/same_cells.py: what it counts as the same cell (every value but the timings)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "same_cells.py"
spec = importlib.util.spec_from_file_location("same_cells", SCRIPT)
same_cells = importlib.util.module_from_spec(spec)
spec.loader.exec_module(same_cells)


def test_timings_are_left_out_and_every_other_value_is_compared():
    sessions = [{"session": 1, "reward_seconds": 3, "tau_lower": 0.8}, {"session": 2, "steps_per_second": 4}]
    record = {"final": 749.2, "seconds": {"total": 2580.0}, "diagnostics": {"sessions": sessions}}
    assert same_cells.without_timing(record) == {
        "final": 749.2, "diagnostics": {"sessions": [{"session": 1, "tau_lower": 0.8}, {"session": 2}]}
    }
    other = {**record, "seconds": {"total": 2999.0}}  # another run's wall-clock only
    assert same_cells.differences(same_cells.without_timing(record), same_cells.without_timing(other)) == []
    changed = {"final": 749.2, "diagnostics": {"sessions": [{"session": 1, "tau_lower": 0.81}, {}]}, "new": 1}
    assert same_cells.differences(same_cells.without_timing(record), changed) == [
        "/diagnostics/sessions[0]/tau_lower: 0.8 != 0.81",
        "/diagnostics/sessions[1]/session: only at the first commit",
        "/new: only at the second commit",
    ]
    assert same_cells.differences([1, 2], [1, 2, 3]) == [": [1, 2] != [1, 2, 3]"]


def test_the_resume_bookkeeping_is_left_out_and_nothing_else_of_its_sections():
    earlier = {"algorithm_config": {"preset": "cpu"}, "resolved_config": {"run": {"checkpoint_every": 0}}}
    later = {
        "algorithm_config": {"preset": "cpu", "checkpoint_every": 10000},
        "resolved_config": {"run": {"checkpoint_every": 10000}}, "resumed": [], "resume_refused": None,
    }  # fmt: skip
    kept = {"algorithm_config": {"preset": "cpu"}, "resolved_config": {"run": {}}}
    assert same_cells.without_timing(later) == kept
    assert same_cells.differences(same_cells.without_timing(earlier), same_cells.without_timing(later)) == []
    assert same_cells.differences(
        same_cells.without_timing(earlier), same_cells.without_timing({**later, "algorithm_config": {}})
    ) == ["/algorithm_config/preset: only at the first commit"]


def test_the_resolved_cells_of_every_kind_of_algorithm_are_compared(tmp_path):
    # sac's agent has no rime_agent config, only the runner's config_dict(): both resolve, and differ.
    args = ["PbRL/Reacher-mistake0.3-v0", "smoke", "sac,pebble", "600"]
    resolved = subprocess.run(
        [sys.executable, "-c", same_cells.RESOLVE, *args],
        capture_output=True, text=True, check=True, cwd=tmp_path,
    ).stdout  # fmt: skip
    out = json.loads(resolved.splitlines()[-1])
    assert out["sac"]["protocol"]["total_steps"] == out["pebble"]["protocol"]["total_steps"] == 600
    assert out["sac"]["config"] and out["pebble"]["config"]
    assert same_cells.differences(out["sac"]["config"], out["pebble"]["config"])

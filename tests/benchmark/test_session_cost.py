"""benchmarks/session_cost.py --schedule: one learner's sessions, each training on every label held."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import session_cost  # noqa: E402


def test_a_schedule_adds_a_session_s_labels_and_trains_on_all_of_them():
    rows = session_cost.timed_schedule("Reacher", "rime", sessions=3, per_session=8, epochs=2, seed=0)
    assert [r["session"] for r in rows] == [1, 2, 3]
    assert [r["labels"] for r in rows] == [8, 16, 24]  # every label so far, as a run's sessions
    assert [r["epochs"] for r in rows] == [2, 2, 2]  # exactly --epochs, whatever the stopping rule


def test_a_schedule_s_minutes_are_its_first_sessions_at_the_preset_s_epochs():
    rows = [{"seconds": 6.0, "epochs": 3}, {"seconds": 12.0, "epochs": 3}, {"seconds": 30.0, "epochs": 3}]
    # The first two sessions, 2 s and 4 s an epoch, at 7 and 10 epochs each.
    assert session_cost.schedule_minutes(rows, 2, (7, 10)) == pytest.approx([42 / 60, 1.0])
    assert session_cost.schedule_minutes(rows, 3, (10,)) == pytest.approx([(2 + 4 + 10) * 10 / 60])

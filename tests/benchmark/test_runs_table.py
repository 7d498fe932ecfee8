"""The report's "what ran" section: the variant in words, the lr warm-up's regime, the epochs at ln 2."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from pbrl_envs.benchmark import runs_table
from pbrl_envs.benchmark.cell import write_json
from pbrl_envs.benchmark.report import write_report
from pbrl_envs.benchmark.runs_table import cell_folder, epoch_losses, epochs_at_ln2, regime, variant

ENV = "PbRL/Button-press-mistake0.3-v0"
GRID = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "sweep_grid_cpu" / "cells"


def config(algo: str, *, new: bool, ws: bool, schedule: str, **sections) -> dict:
    """A resolved rime_agent config as a record holds it: before issue 40 (``new=False``) or after."""
    reward = {"stop_accuracy": 0.98, "min_epochs": 7, "max_epochs": 10, "warmup_epochs": 17, "loss": "ce"}
    if schedule == "pebble":
        reward.update(stop_accuracy=0.97, min_epochs=1, warmup_epochs=0)
    warm = {"enabled": ws, "delta": 1e-8, "reset_critic": None}
    pretrain = {"knn_k": 5, "log_distance": True}
    if new:
        warm["target"] = sections.pop("target", "official")
        pretrain = {"knn_k": 5, "log_distance": warm["target"] == "paper", "updates_after_pretraining": 100}
    return {
        "algo": algo, "pretrain": pretrain, "warm_start": warm, "reward": reward,
        "denoise": {"semantics": "official", "lower_bound": ws, "upper_bound": ws, "adt": False},
        "feedback": {"total": 1000, "per_session": 100}, **sections,
    }  # fmt: skip


def record(algo: str, resolved: dict | None, seed: int = 0, epochs: int = 10, sessions: int = 10) -> dict:
    diag = [{"session": k, "epochs": epochs, "labels": 100 * k} for k in range(1, sessions + 1)]
    work = f"cells/{algo}__PbRL_Button-press-mistake0.3-v0__seed{seed}/work"
    found = {"cell": {"algo": algo, "env_id": ENV, "seed": seed}, "pbrl": True,
             "diagnostics": {"sessions": diag}, "started": f"t{seed}", "finished": f"u{seed}",
             "algorithm_config": {"work_dir": work}}  # fmt: skip
    return found if resolved is None else {**found, "resolved_config": resolved}


OLD_PEBBLE = config("pebble", new=False, ws=False, schedule="rime")
NEW_PEBBLE = config("pebble", new=True, ws=False, schedule="pebble")
OFFICIAL = config("rime", new=True, ws=True, schedule="rime")
PAPER = config("rime", new=False, ws=True, schedule="rime")


def cells(groups: dict, folders=()) -> dict[str, list[str]]:
    """Each row's cells by algo (the ``| ... |`` line split), from the section as rendered."""
    lines = runs_table.runs_table(groups, [ENV], list(dict.fromkeys(a for _, a in groups)), list(folders))
    rows = [line.strip("| ").split(" | ") for line in lines if line.startswith(f"| {ENV} ")]
    return {row[1]: row[2:] for row in rows}


def test_the_variant_in_words_tells_the_old_pebble_from_the_new_and_the_two_warm_starts():
    assert variant(OLD_PEBBLE) == "RIME's schedule, components off (pebble before issue 40)"
    assert variant(NEW_PEBBLE) == "PEBBLE (train_PEBBLE.py: 0.97 stop, no warm-up)"
    assert variant(OFFICIAL) == "RIME, official warm start"
    assert variant(PAPER) == "RIME, paper's warm start (rime before issue 40)"
    assert variant(config("rime-paper-ws", new=True, ws=True, schedule="rime", target="paper")) == (
        "RIME, paper's warm start"
    )
    assert variant(config("rime-components-off", new=True, ws=False, schedule="rime")) == (
        "RIME's schedule, components off"
    )
    adt = config("pebble-adt", new=True, ws=False, schedule="pebble")
    adt["denoise"]["adt"] = True
    assert variant(adt) == "PEBBLE (train_PEBBLE.py: 0.97 stop, no warm-up) + ADT"
    ablation = config("rime-ws-only", new=True, ws=True, schedule="rime")
    ablation["denoise"].update(lower_bound=False, upper_bound=False)
    assert variant(ablation) == "RIME ablation: official warm start"


def test_a_row_says_the_knn_reward_stop_rule_warm_up_regime_labels_and_updates():
    row = cells({(ENV, "pebble"): [record("pebble", NEW_PEBBLE)],
                 (ENV, "pebble (old)"): [record("pebble", OLD_PEBBLE)],
                 (ENV, "rime"): [record("rime", OFFICIAL)]})  # fmt: skip
    # cells, variant, k-NN, stop, warm-up, full lr from, labels, updates, epochs at ln 2
    assert row["pebble"][2:] == ["raw", "0.97, 1–10", "none", "none", "1,000 (100 × 10)", "100", "–"]
    assert row["pebble (old)"][2:] == [
        "log", "0.98, 7–10", "17", "session 2, new labels 50%", "1,000 (100 × 10)", "1", "–",
    ]  # fmt: skip
    assert row["rime"][1:3] == ["RIME, official warm start", "raw"]


def test_the_regime_is_the_session_whose_epochs_first_train_at_the_full_rate():
    assert regime(35, [10] * 5) == 4  # epochs 0-34 warm up; epoch 35 is session 4's
    assert regime(20, [10] * 5) == 3  # epoch 20 is session 3's first
    assert regime(17, [10] * 10) == 2
    assert regime(0, [10]) == 1
    assert regime(100, [10] * 3) is None
    slow = config("rime", new=True, ws=True, schedule="rime")
    slow["reward"]["warmup_epochs"] = 35
    runs = [record("rime", slow, seed) for seed in (0, 1)] + [record("rime", slow, 2, epochs=7)]
    # seeds 0, 1: session 4 (400 labels, 100 new); seed 2 at 7 epochs a session: epoch 35 is session 6's
    assert cells({(ENV, "rime"): runs})["rime"][5] == "session 4.7 (4–6), new labels 22%"
    never = config("rime", new=True, ws=True, schedule="rime")
    never["reward"]["warmup_epochs"] = 500
    assert cells({(ENV, "rime"): [record("rime", never)]})["rime"][5] == "not reached (100 epochs)"


def test_a_row_whose_cells_differ_says_mixed_with_the_seeds():
    runs = [record("pebble", OLD_PEBBLE, 0), record("pebble", OLD_PEBBLE, 1), record("pebble", NEW_PEBBLE, 2)]
    row = cells({(ENV, "pebble"): runs})["pebble"]
    assert row[0] == "3"
    assert row[1] == (
        "mixed: RIME's schedule, components off (pebble before issue 40) (seeds 0, 1); "
        "PEBBLE (train_PEBBLE.py: 0.97 stop, no warm-up) (seed 2)"
    )
    assert row[2] == "mixed: log (seeds 0, 1); raw (seed 2)"
    assert row[5] == "mixed: session 2, new labels 50% (seeds 0, 1); none (seed 2)"
    assert row[6] == "1,000 (100 × 10)"  # the same in every cell: not mixed
    assert row[7] == "mixed: 1 (seeds 0, 1); 100 (seed 2)"


def test_records_without_rime_agents_resolved_config_have_no_row():
    assert runs_table.runs_table({(ENV, "sac"): [record("sac", None)]}, [ENV], ["sac"], []) == []
    other = {**record("PrefSAC", None), "resolved_config": {"algo": "PrefSAC", "lr": 1e-3}}
    row = cells({(ENV, "sac"): [record("sac", None)], (ENV, "PrefSAC"): [other],
                 (ENV, "rime"): [record("rime", OFFICIAL), record("rime", None, 1)]})  # fmt: skip
    assert list(row) == ["rime"] and row["rime"][0] == "1"


def write_epochs(cell: Path, losses: list[float]) -> None:
    (cell / "work").mkdir(parents=True)
    write_json(cell / "record.json", {})
    with open(cell / "work" / "epochs.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["session", "step", "epoch", "learning_rate", "accuracy", "loss", "batches"])
        for epoch, loss in enumerate(losses):
            writer.writerow([epoch // 2 + 1, 1000, epoch, 3e-4, 0.5, loss, 1])


def test_epochs_at_ln2_are_counted_from_each_cells_epochs_csv(tmp_path):
    # within 1e-3 of ln 2 = 0.693147: the first, second and fourth
    write_epochs(tmp_path / "cells" / "rime__PbRL_Button-press-mistake0.3-v0__seed0",
                 [0.6931, 0.69315, 0.5, 0.694, 0.6942])  # fmt: skip
    write_epochs(tmp_path / "cells" / "rime__PbRL_Button-press-mistake0.3-v0__seed1", [0.4, 0.3])
    assert epochs_at_ln2(epoch_losses(tmp_path / "cells" / "rime__PbRL_Button-press-mistake0.3-v0__seed0")
                         .values()) == 3  # fmt: skip
    runs = [record("rime", OFFICIAL, seed) for seed in (0, 1, 2)]  # seed 2 has no folder
    assert (
        cells({(ENV, "rime"): runs}, [tmp_path])["rime"][-1] == "3 of 7 (1 of 2 cells); 1 without epochs.csv"
    )
    assert cells({(ENV, "rime"): runs[:2]}, [tmp_path])["rime"][-1] == "3 of 7 (1 of 2 cells)"
    assert cells({(ENV, "rime"): runs})["rime"][-1] == "–"  # no folder to look in


def test_a_cell_of_the_same_name_in_two_folders_is_found_by_its_times(tmp_path):
    name = "rime__PbRL_Button-press-mistake0.3-v0__seed0"
    for folder, started in (("new", "t0"), ("old", "t-old")):
        (tmp_path / folder / "cells" / name).mkdir(parents=True)
        write_json(tmp_path / folder / "cells" / name / "record.json", {"started": started, "finished": "u0"})
    folders = [tmp_path / "old", tmp_path / "new"]
    assert cell_folder(record("rime", OFFICIAL), folders) == tmp_path / "new" / "cells" / name
    old = {**record("rime", PAPER), "started": "t-old"}
    assert cell_folder(old, folders) == tmp_path / "old" / "cells" / name
    assert cell_folder({**old, "started": "elsewhere"}, folders) is None


@pytest.mark.skipif(not GRID.is_dir(), reason="needs the committed sweep_grid_cpu cells")
def test_the_report_shows_each_folders_cells_with_their_epochs_at_ln2(tmp_path):
    """Issue 17's Button-press rime seed 2 trained 85 of its 100 epochs at ln 2; beside it a copy of it
    with other times and a healthy epochs.csv, in a folder included as ``before``: each row its own."""
    name = "rime__PbRL_Button-press-mistake0.3-v0__seed2"
    shutil.copytree(GRID / name, tmp_path / "grid" / "cells" / name)
    copy = tmp_path / "before" / "cells" / name
    shutil.copytree(GRID / name, copy)
    found = json.loads((copy / "record.json").read_text())
    write_json(copy / "record.json", {**found, "started": "2026-01-01T00:00:00+00:00"})
    with open(copy / "work" / "epochs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(copy / "work" / "epochs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows({**row, "loss": "0.3"} for row in rows)
    text = write_report(
        tmp_path / "grid", repetitions=50, include=[f"before={tmp_path / 'before'}"]
    ).read_text()
    section = text.split("## What each algorithm ran (rime_agent cells)")[1].split("\n## ")[0]
    lines = [line for line in section.splitlines() if line.startswith(f"| {ENV} ")]
    assert len(lines) == 2
    assert lines[0].startswith(
        f"| {ENV} | rime | 1 | RIME, paper's warm start (rime before issue 40) | log |"
    )
    assert lines[0].endswith("| 85 of 100 (1 of 1 cells) |")
    assert lines[1].startswith(f"| {ENV} | rime (before) | 1 |") and lines[1].endswith(
        "| 0 of 100 (0 of 1 cells) |"
    )


def test_the_modules_examples_run():
    import doctest

    result = doctest.testmod(runs_table, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

"""The report on records whose numbers are known, checked against values computed by hand."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pbrl_envs.benchmark import cli, paper
from pbrl_envs.benchmark.cell import write_json
from pbrl_envs.benchmark.report import write_report
from pbrl_envs.benchmark.stats import iqm, probability_of_improvement


def fake_record(algo: str, teacher: str, eps: float, seed: int, final: float, pbrl: bool = True) -> dict:
    """A record as run_cell writes it, for Walker-walk, with a two-point curve ending at ``final``."""
    return {
        "cell": {"algo": algo, "env_id": f"PbRL/Walker-walk-{teacher}-v0", "seed": seed},
        "status": "finished", "pbrl": pbrl, "metric": "return", "final": final,
        "curve": [{"step": 0, "value": 0.0}, {"step": 1000, "value": final}], "steps": 1000,
        "feedback_used": 100 if pbrl else 0, "feedback_budget": 1000, "task": "Walker-walk",
        "suite": "dm_control", "episode_length": 1000, "teacher": teacher, "eps_mistake": eps,
        "plan": {"preset": "cpu"}, "protocol": {"eval_every": 500, "eval_episodes": 10},
        "diagnostics": {"sessions": [{"trusted_frac": 0.5 + 0.1 * seed, "trust_precision": 0.8,
                                      "tau_lower": 3.0}, {"tau_lower": 0.9 + 0.1 * seed}]}
        if algo == "rime" else None,
        "environment": {"git_commit": "0123456789abcdef"},
    }  # fmt: skip


FINALS = {
    ("rime", "mistake0.3"): [700.0, 500.0, 900.0, 600.0],
    ("pebble", "mistake0.3"): [400.0, 300.0, 450.0, 500.0],
    ("rime", "mistake0.1"): [900.0, 850.0, 800.0, 950.0],
    ("pebble", "mistake0.1"): [750.0, 700.0, 800.0, 650.0],
    ("sac", "mistake0.1"): [960.0, 950.0, 940.0, 970.0],
}


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("report")
    for (algo, teacher), finals in FINALS.items():
        for seed, final in enumerate(finals):
            record = fake_record(algo, teacher, float(teacher[7:]), seed, final, pbrl=algo != "sac")
            folder = out / "cells" / f"{algo}__{teacher}__seed{seed}"
            folder.mkdir(parents=True)
            write_json(folder / "record.json", record)
    path = write_report(out, seed=0, repetitions=300)
    return out, path.read_text()


def row(text: str, section: str, start: str) -> str:
    """The first line starting with ``start`` in the section whose heading starts with ``section``."""
    body = text.split(f"## {section}")[1].split("\n## ")[0]
    return next(line for line in body.splitlines() if line.startswith(start))


def test_mean_and_std_match_hand_values(report):
    _, text = report
    line = row(text, "Final", "| PbRL/Walker-walk-mistake0.3-v0 |")
    # rime: mean 675, sample std sqrt(((25)^2 + 175^2 + 225^2 + 75^2) / 3) = 170.78; pebble: 412.5 +- 85.39
    assert "675.0 ± 170.8 (n=4)" in line and "412.5 ± 85.4 (n=4)" in line
    assert "955.0 ± 12.9 (n=4) †" in row(text, "Final", "| PbRL/Walker-walk-mistake0.1-v0 |")
    assert row(text, "Final", "| env |") == "| env | pebble | rime | sac |"
    assert "† not PbRL" in text


def test_iqm_and_probability_of_improvement_match_hand_values(report):
    _, text = report
    # IQM of four runs: the mean of the middle two. rime at 0.3: (600 + 700) / 2.
    assert iqm(np.array(FINALS[("rime", "mistake0.3")])) == 650.0
    assert "| 650.0 [" in row(text, "IQM", "| PbRL/Walker-walk-mistake0.3-v0 |")
    # P(rime > pebble) per env: 15 of 16 pairs win and one ties (500 vs 500 at 0.3, 800 vs 800 at 0.1), so
    # 15.5 / 16 on both, and their mean.
    expected = 15.5 / 16
    x = np.array([FINALS[("rime", "mistake0.1")], FINALS[("rime", "mistake0.3")]]).T
    y = np.array([FINALS[("pebble", "mistake0.1")], FINALS[("pebble", "mistake0.3")]]).T
    assert probability_of_improvement(x, y) == pytest.approx(expected)
    assert row(text, "Probability", "| rime | pebble |").startswith(f"| rime | pebble | {expected:.2f} [")
    with pytest.raises(StopIteration):  # sac is not PbRL: left out
        row(text, "Probability", "| sac |")
    # Aggregated, normalised by the 1000-step episode: IQM of rime's 8 runs / 1000.
    both = np.array([FINALS[("rime", "mistake0.1")], FINALS[("rime", "mistake0.3")]]).T / 1000
    assert f"{iqm(both):.3f} [" in row(text, "IQM", "| IQM (normalised) |")
    # sac ran one of the two envs: its aggregate is over that one, and the envs row says so.
    assert row(text, "IQM", "| | ") == "| | pebble | rime | sac |"
    sac = np.array([FINALS[("sac", "mistake0.1")]]).T / 1000
    assert row(text, "IQM", "| IQM (normalised) |").split(" | ")[-1].startswith(f"{iqm(sac):.3f} [")
    assert row(text, "IQM", "| envs |") == "| envs | 2 | 2 | 1 |"


def test_diagnostics_and_the_paper_numbers(report):
    _, text = report
    assert row(text, "Denoising", "| PbRL/Walker-walk-mistake0.3-v0 | rime | 8 | 0.650 |")  # trusted_frac
    line = row(text, "Next to the paper", "| PbRL/Walker-walk-mistake0.3-v0 | rime |")
    assert "675.0 ± 170.8 (4 seeds, preset cpu, 1,000 steps)" in line
    assert "741 ± 139 (5 runs, the component-analysis table)" in line
    assert "749 ± 123" in row(text, "Next to the paper", "| PbRL/Walker-walk-mistake0.1-v0 | pebble |")
    assert paper.paper_result("sac", "Walker-walk", "mistake0.1") is None


def test_the_last_sessions_tau_lower_against_the_papers_convergence_value(report):
    _, text = report
    # seeds 0-3 end at 0.9, 1.0, 1.1, 1.2 (their first sessions' 3.0 is not the last): median 1.05
    line = row(text, "Lower threshold", "| PbRL/Walker-walk-mistake0.3-v0 | rime |")
    assert line == "| PbRL/Walker-walk-mistake0.3-v0 | rime | 1.050 | 0.900, 1.000, 1.100, 1.200 | 0.972 |"
    assert "| pebble |" not in text.split("## Lower threshold")[1].split("\n## ")[0]  # reports none


def test_the_paper_main_table_next_to_our_pooled_mistake_cells(report):
    _, text = report
    # rime pooled over eps 0.1 and 0.3: mean 6200 / 8 = 775, sample std sqrt(180000 / 7) = 160.4
    line = row(text, "Next to the paper's main table", "| Walker-walk | rime |")
    assert line == "| Walker-walk | rime | 775.0 ± 160.4 (8 runs; eps 0.1, 0.3) | 837.79 ± 133.49 (10 runs) |"
    assert "| 568.8 ± " in row(text, "Next to the paper's main table", "| Walker-walk | pebble |")
    assert "| Walker-walk | sac |" not in text.split("## Next to the paper's main table")[1]
    assert paper.paper_average("mrn", "Hammer") == paper.PaperResult(6.35, 9.55, 10, paper._MAIN)
    assert paper.paper_average("rune", "Reacher") is None


def test_probability_of_improvement_per_env(report):
    _, text = report
    # At mistake 0.3, pebble [400, 300, 450, 500] against rime [700, 500, 900, 600]: one tie of 16 pairs,
    # so P(pebble > rime) = 0.5 / 16; at 0.1, pebble [750, 700, 800, 650] against rime [900, 850, 800,
    # 950]: the 800s tie, every other pair loses: 0.5 / 16 too. Each pair once, in the report's order.
    for teacher in ("mistake0.3", "mistake0.1"):
        line = row(text, "Probability of improvement per env", f"| PbRL/Walker-walk-{teacher}-v0 |")
        assert line.startswith(f"| PbRL/Walker-walk-{teacher}-v0 | pebble | rime | {0.5 / 16:.2f} [")
        assert line.endswith("| 4 / 4 |")
    assert "| rime | pebble |" not in text.split("## Probability of improvement per env")[1]


def write_cells(folder: Path, algo: str, teacher: str, finals) -> None:
    for seed, final in enumerate(finals):
        cell = folder / "cells" / f"{algo}__{teacher}__seed{seed}"
        cell.mkdir(parents=True)
        write_json(cell / "record.json", fake_record(algo, teacher, float(teacher[7:]), seed, final))


def test_a_report_joins_the_records_of_other_folders_tagged_or_as_they_are(tmp_path, capsys):
    grid, reused, before = tmp_path / "grid", tmp_path / "reused", tmp_path / "before"
    write_cells(grid, "rime", "mistake0.1", [900.0, 800.0])
    write_cells(reused, "rime", "mistake0.3", [700.0, 500.0])  # a row run once, in its own folder
    write_cells(before, "rime", "mistake0.3", [300.0, 100.0])  # the same cells from an older version
    text = write_report(grid, repetitions=50, include=[reused, f"before={before}"]).read_text()
    assert text.startswith("# Benchmark report: grid\n\n6 finished cells.")
    assert f"- `{reused}`: 2 cells\n- `{before}`: 2 cells, algorithms tagged `(before)`" in text
    assert row(text, "Final", "| env |") == "| env | rime | rime (before) |"
    final = {t: row(text, "Final", f"| PbRL/Walker-walk-{t}") for t in ("mistake0.3", "mistake0.1")}
    assert "| 600.0 ± 141.4 (n=2) | 200.0 ± 141.4 (n=2) |" in final["mistake0.3"]
    assert "| 850.0 ± 70.7 (n=2) | – |" in final["mistake0.1"]
    assert row(text, "Probability of improvement per env", "| PbRL/Walker-walk-mistake0.3-v0 |").startswith(
        "| PbRL/Walker-walk-mistake0.3-v0 | rime | rime (before) | 1.00 ["
    )
    # Untagged, the older cells are the same cells as the reused ones: refused, naming both folders.
    both = f"{reused} and {before} both hold rime on PbRL/Walker-walk-mistake0.3-v0, seed 0; include one of"
    with pytest.raises(ValueError, match=both + " them as TAG=DIR"):
        write_report(grid, include=[reused, before])
    assert cli.main(["report", str(grid), "--with", str(tmp_path / "nowhere")]) == 2
    assert "nowhere: no such sweep folder to include (give DIR or TAG=DIR)" in capsys.readouterr().err
    assert cli.main(["report", str(grid), "--with", f"={before}"]) == 2
    assert f"empty tag in '={before}'; give DIR or TAG=DIR" in capsys.readouterr().err
    assert cli.main(["report", str(grid), "--with", str(reused), "--with", f"old={before}"]) == 0
    assert "| rime | rime (old) |" in (grid / "report.md").read_text()


def overhead_file(path: Path, sac: float, agent: float, parts: dict | None = None) -> Path:
    """An ``agent_overhead.py --out`` file with the given seconds."""
    data = {"command": "python benchmarks/agent_overhead.py", "env": "PbRL/Walker-walk-mistake0.3-v0",
            "algo": "rime", "steps": 120000, "sac_seconds": sac, "rime_seconds": agent}  # fmt: skip
    path.write_text(json.dumps(data if parts is None else {**data, "parts_seconds": parts}))
    return path


def test_the_agent_overhead_against_sac_and_its_target(tmp_path, capsys):
    write_cells(tmp_path, "rime", "mistake0.3", [700.0, 500.0])
    before = overhead_file(tmp_path / "old.json", 1000.0, 1200.0)  # an older file: no parts recorded
    parts = {"sac_updates": 1700.0, "reward_training": 455.0, "knn": 40.0, "queries": 11.0, "env_steps": 64.0}
    after = overhead_file(tmp_path / "official.json", 1900.0, 2470.0, parts)
    text = write_report(tmp_path, repetitions=20, overhead=[f"before={before}", after]).read_text()
    assert row(text, "Agent overhead", "| before |") == (
        "| before | PbRL/Walker-walk-mistake0.3-v0 | rime | 120,000 | 1000 | 1200 | 1.200 | – |"
    )
    # 2470 / 1900 = 1.3 is over the target; the four largest parts, as shares of the agent's 2470 s.
    assert row(text, "Agent overhead", "| official.json |") == (
        "| official.json | PbRL/Walker-walk-mistake0.3-v0 | rime | 120,000 | 1900 | 2470 | **1.300** (over "
        "1.25) | sac_updates 1700 (69%), reward_training 455 (18%), env_steps 64 (3%), knn 40 (2%) |"
    )
    assert "Agent overhead" not in write_report(tmp_path, repetitions=20).read_text()
    # Bad files are refused, naming the file and the fault, and the report already there is left as it is.
    written = (tmp_path / "report.md").read_text()
    bad = tmp_path / "bad.json"
    cases = {
        "{not json": f"{bad} is not JSON",
        "[1, 2]": f"{bad} holds a list; an agent_overhead.py --out file holds an object",
        json.dumps({"env": "e", "algo": "rime", "steps": 10, "sac_seconds": 1.0}):
            "field 'rime_seconds' is None",
        json.dumps({"env": "e", "algo": "rime", "steps": 10, "sac_seconds": 0, "rime_seconds": 1.0}):
            "sac_seconds is 0; it must be a positive number of seconds",
        json.dumps({"env": "e", "algo": "rime", "steps": 10, "sac_seconds": 1.0, "rime_seconds": 2.0,
                    "parts_seconds": {"knn": "slow"}}): "parts_seconds is {'knn': 'slow'}",
    }  # fmt: skip
    for content, message in cases.items():
        bad.write_text(content)
        assert cli.main(["report", str(tmp_path), "--overhead", str(bad)]) == 2
        assert message in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path), "--overhead", str(tmp_path / "nowhere.json")]) == 2
    assert "nowhere.json: no such overhead file (give FILE or TAG=FILE)" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path), "--overhead", f"={after}"]) == 2
    assert f"empty tag in '={after}'; give FILE or TAG=FILE" in capsys.readouterr().err
    assert (tmp_path / "report.md").read_text() == written
    assert cli.main(["report", str(tmp_path), "--overhead", f"new={after}"]) == 0
    assert "| new | PbRL/Walker-walk-mistake0.3-v0 |" in (tmp_path / "report.md").read_text()


def test_the_first_sessions_flips_against_the_later_ones(tmp_path):
    sessions = [
        [{"labels": 100, "flipped_frac": 0.1, "flip_accuracy": 0.5},  # 10 flips, 5 right: net 0
         {"labels": 200, "flipped_frac": 0.05, "flip_accuracy": 0.8},  # 10 flips, net 6
         {"labels": 300, "flipped_frac": 0.0, "flip_accuracy": None}],  # none
        [{"labels": 100, "flipped_frac": 0.21, "flip_accuracy": 2 / 3},  # 21 flips, net 7
         {"labels": 200, "flipped_frac": 0.1, "flip_accuracy": 0.75}],  # 20 flips, net 10
    ]  # fmt: skip
    for seed, runs in enumerate(sessions):
        record = fake_record("rime", "mistake0.3", 0.3, seed, 500.0) | {"diagnostics": {"sessions": runs}}
        folder = tmp_path / "cells" / f"rime__mistake0.3__seed{seed}"
        folder.mkdir(parents=True)
        write_json(folder / "record.json", record)
    never = fake_record("pebble", "mistake0.3", 0.3, 0, 400.0)
    never["diagnostics"] = {"sessions": [{"labels": 100, "flipped_frac": 0.0, "flip_accuracy": None}] * 2}
    (tmp_path / "cells" / "pebble__mistake0.3__seed0").mkdir()
    write_json(tmp_path / "cells" / "pebble__mistake0.3__seed0" / "record.json", never)
    text = write_report(tmp_path, repetitions=50).read_text()
    assert "| pebble |" not in text.split("## Flips of the first")[1].split("\n## ")[0]  # it never flips
    # Session 1: (10 + 21) / 2 flipped, (0 + 7) / 2 net; later, per session: seed 0 (10 + 0) / 2 flipped,
    # (6 + 0) / 2 net; seed 1 20 and 10; their means 12.5 and 6.5.
    line = row(text, "Flips of the first feedback session", "| PbRL/Walker-walk-mistake0.3-v0 |")
    assert line == "| PbRL/Walker-walk-mistake0.3-v0 | rime | 2 | 15.5 | 3.5 | 12.5 | 6.5 |"


def test_the_paper_cells_of_the_trade_off_tables_say_their_feedback_volume(tmp_path):
    for algo, final in (("rime", 30.0), ("pebble", 10.0)):
        record = fake_record(algo, "mistake0.2", 0.2, 0, final)
        record.update(task="Hammer", suite="metaworld", metric="success_rate", episode_length=500)
        record["cell"]["env_id"] = "PbRL/Hammer-mistake0.2-v0"
        (tmp_path / "cells" / f"{algo}__hammer__seed0").mkdir(parents=True)
        write_json(tmp_path / "cells" / f"{algo}__hammer__seed0" / "record.json", record)
    text = write_report(tmp_path, repetitions=50).read_text()
    line = row(text, "Next to the paper", "| PbRL/Hammer-mistake0.2-v0 | rime |")
    assert line.endswith("| 41.2 ± 48 (5 runs, the error-rate trade-off table, 20,000 labels) |")
    # one seed, not "1 seeds"; and no "± 0.0": one run has no spread to show
    assert "| 30.0 (1 seed, preset cpu, 1,000 steps) |" in line
    final = row(text, "Final performance", "| PbRL/Hammer-mistake0.2-v0 |")
    assert "| 30.0 (n=1) |" in final and "| 10.0 (n=1) |" in final and "±" not in final
    assert row(text, "Next to the paper's main table", "| Hammer | rime |").startswith(
        "| Hammer | rime | 30.0 (1 run; eps 0.2) |"
    )
    # Quadruped at 0.3: PEBBLE's number at the protocol's 4000 labels (2N), not the robust-methods table's 125
    assert paper.paper_result("pebble", "Quadruped-walk", "mistake0.3") == paper.PaperResult(
        165.0, 35.0, 5, "the feedback-volume trade-off table", 4000
    )
    assert paper.paper_result("rime", "Walker-walk", "mistake0.3").mean == 741.0  # not the N table's 493


def test_the_true_reward_upper_bound_is_drawn_in_every_panel_of_its_task():
    from pbrl_envs.benchmark.figures import curve_panels

    groups = {}
    for teacher in ("mistake0.1", "mistake0.3"):
        for algo in ("rime", "pebble"):
            runs = [fake_record(algo, teacher, float(teacher[7:]), s, 500.0 + 100 * s) for s in range(2)]
            groups[(runs[0]["cell"]["env_id"], algo)] = runs
    sac = []
    for seed, final in enumerate((900.0, 960.0)):  # 2000 steps, on the oracle id
        record = fake_record("sac", "oracle", 0.0, seed, final, pbrl=False)
        record["curve"] = [{"step": 0, "value": 0.0}, {"step": 1000, "value": final - 100}, {"step": 2000,
                           "value": final}]  # fmt: skip
        sac.append(record)
    groups[("PbRL/Walker-walk-oracle-v0", "sac")] = sac
    hammer = {**fake_record("sac", "mistake0.2", 0.2, 0, 40.0, pbrl=False), "task": "Hammer"}
    groups[("PbRL/Hammer-mistake0.2-v0", "sac")] = [hammer]
    panels = curve_panels(groups)
    # Walker's sac sits in both PbRL panels, cut to their 1000 steps: the mean of 800 and 860 there; no
    # panel of its own. Hammer's has no PbRL runs beside it: its own panel, whole.
    walker = [("Walker-walk", "mistake0.1"), ("Walker-walk", "mistake0.3")]
    assert sorted(panels) == [("Hammer", "mistake0.2"), *walker]
    for teacher in ("mistake0.1", "mistake0.3"):
        curves = {c.algo: c for c in panels["Walker-walk", teacher]}
        assert list(curves) == ["rime", "pebble", "sac"] and not curves["sac"].pbrl
        assert curves["sac"].steps.tolist() == [0, 1000] and curves["sac"].mean.tolist() == [0.0, 830.0]
        assert curves["sac"].std[1] == pytest.approx(np.std([800, 860], ddof=1))
        assert curves["rime"].mean.tolist() == [0.0, 550.0] and curves["rime"].label == "rime"
    (upper,) = panels["Hammer", "mistake0.2"]
    assert upper.steps.tolist() == [0, 1000] and upper.label == "sac (true reward, not PbRL)"


def test_the_curves_figure_puts_a_row_per_task_and_leaves_no_empty_column():
    from pbrl_envs.benchmark.figures import _pyplot, curve_figure, panel_layout

    groups = {}
    for teacher, eps in (("oracle", 0.0), ("mistake0.3", 0.3)):
        runs = [fake_record("rime", teacher, eps, s, 500.0 + 100 * s) for s in range(2)]
        groups[(runs[0]["cell"]["env_id"], "rime")] = runs
    hammer = []
    for seed, final in enumerate((0.0, 100.0)):  # success rates 0 and 100: mean 50, std 70.7
        record = fake_record("rime", "mistake0.2", 0.2, seed, final)
        record.update(task="Hammer", metric="success_rate")
        record["cell"] = {**record["cell"], "env_id": "PbRL/Hammer-mistake0.2-v0"}
        hammer.append(record)
    groups[("PbRL/Hammer-mistake0.2-v0", "rime")] = hammer
    fig, axes = curve_figure(groups)
    # Walker's two teachers in row 0 (by mistake rate), Hammer's one in row 1 from the left; the task x
    # teacher grid of the paper would be 2 x 3 with 3 empty panels.
    assert axes.shape == (2, 2)
    assert [ax.get_title() for ax in axes.flat] == ["Walker-walk, oracle", "Walker-walk, mistake0.3",
                                                    "Hammer, mistake0.2", ""]  # fmt: skip
    assert not axes[1, 1].get_visible() and all(ax.get_visible() for ax in axes.flat[:3])
    band = axes[1, 0].collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == 0.0 and band.max() == 100.0  # 50 ± 70.7 clipped to the rate's range
    walker = axes[0, 1].collections[0].get_paths()[0].vertices[:, 1]
    assert walker.max() == pytest.approx(550.0 + np.std([500, 600], ddof=1))  # a return is not clipped
    _pyplot().close(fig)
    # where every task ran the same teachers, a column per teacher, as in the paper
    eps = {"mistake0.1": 0.1, "mistake0.3": 0.3}
    keys = [("A", "mistake0.3"), ("B", "mistake0.1"), ("A", "mistake0.1"), ("B", "mistake0.3")]
    same = panel_layout(keys, eps)
    assert same == {("A", "mistake0.1"): (0, 0), ("A", "mistake0.3"): (0, 1), ("B", "mistake0.1"): (1, 0),
                    ("B", "mistake0.3"): (1, 1)}  # fmt: skip


def test_each_pbrl_cell_against_its_tasks_true_reward_upper_bound(report):
    _, text = report
    # sac ran at mistake 0.1 only; it is the upper bound of every Walker-walk env: 955 at step 1000.
    # rime at 0.3: 675 / 955 = 70.7%; pebble at 0.1: 725 / 955 = 75.9%.
    line = row(text, "Against the upper bound", "| PbRL/Walker-walk-mistake0.3-v0 | rime |")
    assert line.endswith("| rime | 675.0 | sac 955.0 ± 12.9 (n=4) at 1,000 | 0.0 | 71% |")
    assert row(text, "Against the upper bound", "| PbRL/Walker-walk-mistake0.1-v0 | pebble |").endswith(
        "| 725.0 | sac 955.0 ± 12.9 (n=4) at 1,000 | 0.0 | 76% |"
    )
    assert "| sac |" not in text.split("## Against the upper bound")[1].split("\n## ")[0]


def test_the_upper_bound_table_shows_the_untrained_policy_the_bound_started_from(tmp_path):
    # sac starts at 100 and 140 (mean 120) and ends at 130 and 110: a bound that learned nothing
    runs = (("sac", 0, 100.0, 130.0), ("sac", 1, 140.0, 110.0), ("rime", 0, 0.0, 60.0))
    for algo, seed, start, final in runs:
        record = fake_record(algo, "mistake0.3", 0.3, seed, final, pbrl=algo != "sac")
        record["curve"][0]["value"] = start
        (tmp_path / "cells" / f"{algo}__s{seed}").mkdir(parents=True)
        write_json(tmp_path / "cells" / f"{algo}__s{seed}" / "record.json", record)
    text = write_report(tmp_path, repetitions=50).read_text()
    line = row(text, "Against the upper bound", "| PbRL/Walker-walk-mistake0.3-v0 | rime |")
    assert line.endswith("| rime | 60.0 | sac 120.0 ± 14.1 (n=2) at 1,000 | 120.0 | 50% |")
    # a bound with no evaluation at step 0 has no untrained value to show
    for seed in (0, 1):
        path = tmp_path / "cells" / f"sac__s{seed}" / "record.json"
        record = json.loads(path.read_text())
        record["curve"] = record["curve"][1:]
        write_json(path, record)
    text = write_report(tmp_path, repetitions=50).read_text()
    line = row(text, "Against the upper bound", "| PbRL/Walker-walk-mistake0.3-v0 | rime |")
    assert line.endswith("(n=2) at 1,000 | – | 50% |")


def test_figures_are_written(report):
    out, _ = report
    for name in ("curves.png", "final_vs_error_rate.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_aggregates_say_when_they_cut_an_algorithms_runs_to_its_smallest_seed_count(tmp_path):
    seeds = {("rime", "mistake0.3"): 4, ("rime", "mistake0.1"): 2, ("pebble", "mistake0.3"): 3,
             ("pebble", "mistake0.1"): 3, ("surf", "mistake0.3"): 3, ("surf", "mistake0.1"): 1}  # fmt: skip
    for algo in ("rime", "pebble", "surf"):
        for teacher in ("mistake0.3", "mistake0.1"):
            for seed in range(seeds[(algo, teacher)]):
                folder = tmp_path / "cells" / f"{algo}__{teacher}__seed{seed}"
                folder.mkdir(parents=True)
                write_json(
                    folder / "record.json", fake_record(algo, teacher, float(teacher[7:]), seed, 500.0)
                )
    text = write_report(tmp_path, seed=0, repetitions=50).read_text()
    note = ("- rime uses its first 2 runs of each env (PbRL/Walker-walk-mistake0.1-v0: 2, "
            "PbRL/Walker-walk-mistake0.3-v0: 4)")  # fmt: skip
    notes = text.split("## IQM")[1].split("\n## ")[0]
    assert note in notes
    assert "- surf uses its first 1 run of each env (" in notes  # not "1 runs"
    assert "- pebble uses" not in text


def test_probability_of_improvement_keeps_every_run_of_envs_with_different_seed_counts(tmp_path):
    finals = {("rime", "mistake0.3"): [700, 500, 900, 600], ("pebble", "mistake0.3"): [400, 650, 800],
              ("rime", "mistake0.1"): [900, 800], ("pebble", "mistake0.1"): [850, 700, 800]}  # fmt: skip
    for (algo, teacher), values in finals.items():
        write_cells(tmp_path, algo, teacher, [float(v) for v in values])
    text = write_report(tmp_path, repetitions=50).read_text()
    # 0.3: 7 of 12 pairs; 0.1: 4.5 of 6 (800 ties 800); their mean 2/3. Cut to each env's first 2 runs it
    # would be 0.75.
    assert row(text, "Probability", "| rime | pebble |").startswith("| rime | pebble | 0.67 [")
    line = row(text, "Probability of improvement per env", "| PbRL/Walker-walk-mistake0.3-v0 |")
    assert line.startswith(f"| PbRL/Walker-walk-mistake0.3-v0 | pebble | rime | {5 / 12:.2f} [")
    assert line.endswith("| 3 / 4 |")


def test_only_mistake_teachers_lie_on_the_error_rate_axis():
    from pbrl_envs.benchmark.figures import _on_mistake_axis

    assert _on_mistake_axis("oracle") and _on_mistake_axis("mistake0.3")
    assert not any(_on_mistake_axis(t) for t in ("skip0.1", "equal0.1", "myopic0.9", "mistake0.1_skip0.1"))


def test_report_of_an_empty_folder_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "holds no finished cell" in capsys.readouterr().err


def test_cli_errors_and_sweep_files(tmp_path, capsys):
    assert cli.main(["run", "--algos", "sac", "--envs", "PbRL/Reacher-oracle-v0"]) == 2
    assert "missing seeds, out" in capsys.readouterr().err
    assert cli.main(["run", "--algos", "sac", "--envs", "PbRL/Reacher-oracle-v0", "--seeds", "0", "--out",
                     str(tmp_path), "--set", "rime:reward.max_epochs=3"]) == 2  # fmt: skip
    assert "settings for 'rime', which is not among the algos ['sac']" in capsys.readouterr().err
    assert cli.main(["run", "--algos", "sac", "--envs", "x", "--seeds", "0", "--out", str(tmp_path),
                     "--set", "sac-no-colon"]) == 2  # fmt: skip
    assert "bad --set 'sac-no-colon'" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('algos = ["sac"]\nenvz = ["PbRL/Reacher-oracle-v0"]\n')
    assert cli.main(["run", "--sweep", str(bad)]) == 2
    assert "unknown key(s) ['envz']" in capsys.readouterr().err
    assert cli.main(["list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    sac = "upper bound: SB3 SAC on the true reward (not PbRL)  [pbrl_envs.benchmark.sac:sac]"
    width = max(len(line.split()[0]) for line in listed)  # the names are padded to the longest
    assert f"{'sac':<{width}} {sac}" in listed
    assert not [line for line in listed if ":class:" in line or "``" in line]  # no docstring markup
    rime = next(line for line in listed if line.startswith("rime "))
    assert rime.startswith(f"{'rime':<{width}} RIME: warm start + denoising discriminator (lower and upper")


def test_a_sweep_file_runs_like_the_options(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'algos = "sac"\nenvs = ["PbRL/Reacher-oracle-v0"]\nseeds = "0"\npreset = "smoke"\nsteps = 220\n'
        f'eval_every = 110\neval_episodes = 1\nworkers = 1\nout = "{tmp_path / "out"}"\n'
        "[overrides.sac]\nbatch_size = 32\n"
    )
    assert cli.main(["run", "--sweep", str(sweep), "--quiet", "--steps", "330"]) == 0
    assert "1 finished, 0 failed, 0 skipped" in capsys.readouterr().out
    record = json.loads(next((tmp_path / "out").glob("cells/*/record.json")).read_text())
    assert record["steps"] == 330 and record["resolved_config"]["batch_size"] == 32  # the option won
    assert [p["step"] for p in record["curve"]] == [0, 110, 220, 330]
    assert cli.main(["status", str(tmp_path / "out")]) == 0
    assert "1 finished" in capsys.readouterr().out


def test_the_legend_of_a_figure_covers_no_axis_whatever_rows_it_takes(tmp_path):
    from pbrl_envs.benchmark.figures import _pyplot, save_with_legend_below

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(7.2, 2.8), squeeze=False)
    for ax in axes.flat:
        for i in range(7):  # 7 labels at 5 a row: two rows of legend
            ax.plot([0, 1], [i, i + 1], label=f"algorithm {i}")
        ax.set_xlabel("env steps")
    save_with_legend_below(fig, axes, tmp_path / "f.png")
    renderer = fig.canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    assert legend.height > 0
    for ax in axes.flat:
        assert not legend.overlaps(ax.get_tightbbox(renderer)), "the legend covers an axis or its labels"
    plt.close(fig)


def test_the_figures_docstring_examples_run():
    import doctest

    from pbrl_envs.benchmark import figures

    result = doctest.testmod(figures)
    assert result.attempted > 0 and result.failed == 0


def write_records(out: Path, records: list[dict]) -> None:
    for record in records:
        cell = record["cell"]
        folder = out / "cells" / f"{cell['algo'].replace(':', '-').replace('/', '_')}__{cell['seed']}"
        folder.mkdir(parents=True)
        write_json(folder / "record.json", record)


def with_labels(record: dict, charged: int, budget: int = 1000, refused: int = 0, skipped: int = 0) -> dict:
    labels = {"budget": budget, "charged": charged, "asked": charged + refused, "skipped": skipped,
              "refused": refused}  # fmt: skip
    return {**record, "labels": labels, "feedback_used": charged, "total_steps": record["steps"]}


def test_the_report_flags_a_comparison_whose_budgets_differ_by_more_than_5_percent(tmp_path):
    # rime used 60 labels, the outside algorithm 1000 (issue 20's smoke grid before the runner set budgets).
    records = [with_labels(fake_record("rime", "mistake0.3", 0.3, s, 500.0 + s), 60) for s in range(2)]
    records += [with_labels(fake_record("x.py:Outside", "mistake0.3", 0.3, s, 300.0 + s), 1000, refused=40)
                for s in range(2)]  # fmt: skip
    write_records(tmp_path, records)
    text = write_report(tmp_path, seed=0, repetitions=50).read_text()
    checks = text.split("## Fairness checks")[1].split("\n## ")[0]
    assert ("‡ **Unequal budgets on PbRL/Walker-walk-mistake0.3-v0**: the labels charged (mean over seeds) "
            "are rime 60, Outside 1,000, more than 5% apart") in checks  # fmt: skip
    assert "Outside on PbRL/Walker-walk-mistake0.3-v0 asked 80 labels beyond its budget" in checks
    assert "Every compared cell used the same budget" not in text
    assert row(text, "Final", "| PbRL/Walker-walk-mistake0.3-v0 ‡ |")
    assert row(text, "Probability", "| rime | Outside |").endswith("‡ | 1 |")
    assert row(text, "Labels", "| PbRL/Walker-walk-mistake0.3-v0 | Outside |") == (
        "| PbRL/Walker-walk-mistake0.3-v0 | Outside | 2 | 1,000 | 1,000 | 1,040 | 0 | 40 |"
    )


@pytest.mark.parametrize(("other", "flagged"), [(951, False), (950, False), (949, True)])
def test_the_5_percent_line(tmp_path, other, flagged):
    records = [with_labels(fake_record("rime", "mistake0.3", 0.3, 0, 500.0), 1000),
               with_labels(fake_record("pebble", "mistake0.3", 0.3, 0, 400.0), other)]  # fmt: skip
    write_records(tmp_path, records)
    text = write_report(tmp_path, seed=0, repetitions=20).read_text()
    assert ("Unequal budgets" in text) is flagged
    assert ("Every compared cell used the same budget" in text) is not flagged


def test_equal_budgets_say_so_and_seeds_that_differ_show_their_range(tmp_path):
    records = [
        with_labels(fake_record("rime", "mistake0.3", 0.3, s, 500.0), 1000, skipped=s) for s in range(3)
    ]
    records += [with_labels(fake_record("pebble", "mistake0.3", 0.3, s, 400.0), 990 + s) for s in range(3)]
    records += [with_labels(fake_record("sac", "mistake0.3", 0.3, 0, 900.0, pbrl=False), 0)]
    write_records(tmp_path, records)
    text = write_report(tmp_path, seed=0, repetitions=20).read_text()
    assert "- Every compared cell used the same budget: on each env, the PbRL algorithms' labels" in text
    assert row(text, "Labels", "| PbRL/Walker-walk-mistake0.3-v0 | pebble |") == (
        "| PbRL/Walker-walk-mistake0.3-v0 | pebble | 3 | 1,000 | 991.0 (990–992) | 991.0 (990–992) | 0 | 0 |"
    )
    assert "| rime | 3 | 1,000 | 1,000 | 1,000 | 1.0 (0–2) | 0 |" in text
    assert "| sac † | 1 |" in text and "‡" not in text  # sac asks nothing and is not compared


def test_a_cell_whose_algorithm_took_other_than_the_steps_asked_is_flagged(tmp_path):
    ppo = with_labels(fake_record("ppo", "mistake0.3", 0.3, 1, 500.0), 1000)
    ppo = {**ppo, "steps": 1024, "total_steps": 1000}
    write_records(tmp_path, [ppo, with_labels(fake_record("ppo", "mistake0.3", 0.3, 0, 400.0), 1000)])
    text = write_report(tmp_path, seed=0, repetitions=20).read_text()
    assert ("- **Steps**: ppo on PbRL/Walker-walk-mistake0.3-v0 took other than the 1,000 env steps asked "
            "(seed 1: 1,024)") in text  # fmt: skip
    assert "seed 0" not in text.split("**Steps**")[1].split("\n")[0]


def test_the_paper_text_describes_the_preset_that_ran(tmp_path):
    smoke = {**fake_record("rime", "mistake0.3", 0.3, 0, 50.0), "plan": {"preset": "smoke"},
             "resolved_config": {"sac": {"net_arch": [64, 64], "batch_size": 64}}}  # fmt: skip
    write_records(tmp_path, [smoke])
    text = write_report(tmp_path, seed=0, repetitions=20).read_text()
    paper = text.split("## Next to the paper")[1]
    assert "ours: a `smoke`-preset run of 1,000 env steps, SAC [64, 64], batch 64" in paper
    assert "`cpu`" not in paper


def test_status_and_report_work_from_another_folder(tmp_path, monkeypatch, capsys):
    """A sweep of a file algorithm named relative to the folder it was started from."""
    repo = Path(__file__).resolve().parents[2]
    algo = "tests/benchmark/bench_helpers.py:ZeroPolicy"
    monkeypatch.chdir(repo)
    out = tmp_path / "out"
    assert cli.main(["run", "--algos", algo, "--envs", "PbRL/Reacher-mistake0.3-v0", "--seeds", "0",
                     "--preset", "smoke", "--steps", "200", "--eval-every", "100", "--eval-episodes", "1",
                     "--workers", "1", "--out", str(out), "--quiet",
                     "--set", f"{algo}:labels=3"]) == 0  # fmt: skip
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)  # elsewhere: the relative path no longer resolves from here
    assert cli.main(["status", str(out)]) == 0
    status = capsys.readouterr().out
    assert "finished  tests_benchmark_bench_helpers.py-ZeroPolicy__PbRL_Reacher-mistake0.3-v0__seed0" in (
        status
    )
    assert cli.main(["report", str(out)]) == 0 and (out / "report.md").exists()
    assert json.loads((out / "sweep.json").read_text())["root"] == str(repo)
    record = json.loads(next(out.glob("cells/*/record.json")).read_text())
    assert record["algorithm_config"]["overrides"] == {"labels": 3} and record["labels"]["charged"] == 3
    assert cli.main(["status", str(tmp_path / "nothing")]) == 2
    assert "holds no sweep" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        ("path/to/algo.py:Class:key=3", ("path/to/algo.py:Class", "key", 3)),
        ("my_pkg.mod:make:lr=1e-3", ("my_pkg.mod:make", "lr", 1e-3)),
        ("rime:reward.max_epochs=10", ("rime", "reward.max_epochs", 10)),
        ("rime:run.root=a=b:c", ("rime", "run.root", "a=b:c")),  # the value may hold '=' and ':'
    ],
)
def test_set_splits_at_the_last_colon_before_the_equals_sign(item, expected):
    assert cli.parse_set(item) == expected


@pytest.mark.parametrize("bad", ["rime-no-colon=3", "rime:key", ":key=3", "rime:=3"])
def test_a_bad_set_names_itself(bad):
    with pytest.raises(ValueError, match=f"bad --set '{bad}': use ALGO:KEY=VALUE"):
        cli.parse_set(bad)


def test_set_accepts_the_report_s_short_name_of_a_file_algorithm():
    args = cli._parser().parse_args([
        "run", "--algos", "rime,examples/third_party_algorithm.py:PrefSAC", "--envs", "e", "--seeds", "0",
        "--out", "o", "--set", "PrefSAC:epochs=5", "--set", "rime:reward.max_epochs=2",
    ])  # fmt: skip
    assert cli._settings(args)["overrides"] == {
        "examples/third_party_algorithm.py:PrefSAC": {"epochs": 5},
        "rime": {"reward.max_epochs": 2},
    }


def test_cells_of_one_row_that_met_different_teacher_noise_are_flagged(tmp_path):
    new = {**with_labels(fake_record("rime", "mistake0.3", 0.3, 0, 500.0), 1000), "teacher_seed": 42}
    old = with_labels(fake_record("pebble", "mistake0.3", 0.3, 0, 400.0), 1000)  # before teacher seeds
    same = {**with_labels(fake_record("pebble", "mistake0.3", 0.3, 1, 400.0), 1000), "teacher_seed": 7}
    write_records(tmp_path, [new, old, same, {**new, "cell": {**new["cell"], "seed": 1}, "teacher_seed": 7}])
    text = write_report(tmp_path, seed=0, repetitions=20).read_text()
    assert ("- **Teacher noise**: on PbRL/Walker-walk-mistake0.3-v0, seed 0, the algorithms met different "
            "teacher seeds (pebble unrecorded, rime 42)") in text  # fmt: skip
    assert "seed 1, the algorithms met" not in text


def test_where_a_cells_time_goes_shares_of_the_reported_parts_and_the_runner_s_evaluation(tmp_path):
    parts = {"sac_updates": 300.0, "reward_training": 150.0, "env_steps": 100.0, "knn": 0.0}
    for seed, scale in enumerate((1, 2)):  # the same shares, 10 and 20 minutes
        record = fake_record("rime", "mistake0.3", 0.3, seed, 500.0)
        record["seconds"] = {"total": 600.0 * scale, "eval": 60.0 * scale}
        record["diagnostics"]["seconds"] = {k: v * scale for k, v in parts.items()}
        other = {
            **fake_record("pebble", "mistake0.3", 0.3, seed, 400.0),
            "seconds": {"total": 300.0, "eval": 3.0},
        }
        for r in (record, other):
            folder = tmp_path / "cells" / f"{r['cell']['algo']}__seed{seed}"
            folder.mkdir(parents=True)
            write_json(folder / "record.json", r)
    text = write_report(tmp_path, repetitions=50).read_text()
    header = row(text, "Where a cell's time goes", "| env | algo | cells | minutes |")
    columns = "sac_updates | reward_training | env_steps | other | runner eval"
    assert header == f"| env | algo | cells | minutes | {columns} |"
    assert row(text, "Where", "| PbRL/Walker-walk-mistake0.3-v0 | rime |") == (
        "| PbRL/Walker-walk-mistake0.3-v0 | rime | 2 | 15.0 | 50% | 25% | 17% | 8% | 10% |"
    )  # knn took no time: no column; other = (600 - 550) / 600
    assert row(text, "Where", "| PbRL/Walker-walk-mistake0.3-v0 | pebble |") == (
        "| PbRL/Walker-walk-mistake0.3-v0 | pebble | 2 | 5.0 | – | – | – | – | 1% |"
    )  # reports no parts


def iqm_cells(text: str, env: str) -> dict[str, str]:
    """The IQM table's cells of ``env``'s row, by algorithm."""
    header = row(text, "IQM", "| env |").strip("|").split("|")[1:]
    cells = row(text, "IQM", f"| {env} |").strip("|").split("|")[1:]
    return {algo.strip(): cell.strip() for algo, cell in zip(header, cells, strict=True)}


def test_an_interval_depends_only_on_its_own_runs_whatever_else_the_report_holds(tmp_path):
    rng = np.random.default_rng(3)
    runs = {algo: [float(v) for v in rng.uniform(100, 900, 8).round()] for algo in ("rime", "pebble")}
    alone, joined = tmp_path / "alone", tmp_path / "joined"
    for folder in (alone, joined):
        for algo, finals in runs.items():
            write_cells(folder, algo, "mistake0.3", finals)
    # Another env whose rows the report writes first, and another algorithm on the same env.
    for algo in ("rime", "pebble"):
        write_cells(joined, algo, "mistake0.1", [float(v) for v in rng.uniform(100, 900, 5).round()])
    write_cells(joined, "surf", "mistake0.3", [float(v) for v in rng.uniform(100, 900, 6).round()])
    first = write_report(alone, seed=7, repetitions=200).read_text()
    second = write_report(joined, seed=7, repetitions=200).read_text()
    env = "PbRL/Walker-walk-mistake0.3-v0"
    assert row(second, "IQM", "| PbRL/Walker-walk-mistake0.1-v0 |")  # written before the 0.3 row
    before, after = iqm_cells(first, env), iqm_cells(second, env)
    assert before["rime"] != before["pebble"] and "[" in before["rime"]
    assert {a: after[a] for a in before} == before
    # P(pebble > rime) on the 0.3 env alone: the one-env aggregate there, the per-env row here.
    alone_p = row(first, "Probability", "| pebble | rime |").split("|")[3].strip()
    joined_p = row(second, "Probability of improvement per env", f"| {env} | pebble | rime |")
    assert joined_p.split("|")[4].strip() == alone_p
    # Another seed draws other intervals (the seed is used, not ignored).
    other = write_report(alone, seed=8, repetitions=200).read_text()
    assert iqm_cells(other, env) != before


@pytest.mark.parametrize(("option", "value"), [("seed", -1), ("seed", True), ("repetitions", 0)])
def test_a_bad_bootstrap_setting_is_refused_before_anything_is_written(tmp_path, option, value):
    write_cells(tmp_path, "rime", "mistake0.3", [700.0, 500.0])
    with pytest.raises(ValueError, match=f"the bootstrap's {option} must be an int >= ., got {value}"):
        write_report(tmp_path, **{option: value})
    assert not (tmp_path / "report.md").exists()

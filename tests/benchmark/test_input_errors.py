"""``pbrl-bench`` on bad input: invalid records, broken algorithm files, sweep files of wrong types."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from bench_helpers import FAST_ENV, target

from pbrl_envs.benchmark.cell import Cell, RunPlan, write_json
from pbrl_envs.benchmark.cli import main
from pbrl_envs.benchmark.sweep import Sweep, cell_state, load_records

TINY = RunPlan(preset="smoke", steps=200, eval_every=100, eval_episodes=1)


def one_line_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith("pbrl-bench: error: ")
    return lines[0]


# ------------------------------------------------------------------------------------- records
def test_an_invalid_record_is_listed_by_status_rerun_and_left_out_of_the_report(tmp_path, capsys):
    out = tmp_path / "out"
    sweep = Sweep([target("ZeroPolicy")], [FAST_ENV], [0, 1, 2, 3], TINY)
    assert sweep.run(out, workers=2, progress=False).finished == 4
    cells = sweep.cells
    paths = [out / "cells" / c.key / "record.json" for c in cells]
    good = json.loads(paths[3].read_text())
    paths[0].write_text("")  # a disk that filled up
    paths[1].write_text(paths[1].read_text()[:300])  # a copy cut short
    paths[2].write_text(json.dumps({k: v for k, v in good.items() if k != "final"}))  # an edit
    assert [cell_state(out, c) for c in cells] == ["invalid", "invalid", "invalid", "finished"]

    assert main(["status", str(out)]) == 0
    status = capsys.readouterr().out.splitlines()
    assert status[0] == f"invalid   {cells[0].key}  ({paths[0]}: empty; a rerun runs it again)"
    assert status[1].startswith(f"invalid   {cells[1].key}  ({paths[1]}: not JSON")
    assert status[2] == f"invalid   {cells[2].key}  ({paths[2]}: no 'final'; a rerun runs it again)"
    assert status[3] == f"finished  {cells[3].key}" and status[4] == "1 finished, 3 invalid"

    assert main(["report", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"pbrl-bench: left out {paths[0]}: empty" in captured.err
    assert f"pbrl-bench: left out {paths[2]}: no 'final'" in captured.err
    report = (out / "report.md").read_text()
    assert "Left out: 3 record(s)" in report and f"`cells/{cells[2].key}/record.json`: no 'final'" in report
    assert "1 finished cells" in report and len(load_records(out)) == 1

    rerun = sweep.run(out, workers=2, progress=False)
    assert (rerun.finished, rerun.skipped) == (3, 1)
    assert [cell_state(out, c) for c in cells] == ["finished"] * 4
    assert paths[0].with_name("record.json.invalid").read_text() == ""  # kept for a look
    assert paths[3].read_text() == json.dumps(good, indent=2) + "\n"  # the good one was not rerun


def test_a_record_of_another_cell_is_invalid(tmp_path):
    out = tmp_path / "out"
    sweep = Sweep([target("ZeroPolicy")], [FAST_ENV], [0, 1], TINY)
    sweep.run(out, workers=2, progress=False)
    first, second = (out / "cells" / c.key / "record.json" for c in sweep.cells)
    second.write_text(first.read_text())
    assert cell_state(out, sweep.cells[1]) == "invalid"
    assert [r["cell"]["seed"] for r in load_records(out)] == [0]


def test_records_are_fsynced_then_renamed_then_the_directory_is_fsynced(tmp_path, monkeypatch):
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", f"{src} -> {dst}"))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    path = tmp_path / "record.json"
    write_json(path, {"final": float("nan")})
    tmp = Path(events[0][1])  # pbrl_envs.atomic.atomic_path's hidden temporary next to the record
    assert tmp.parent == tmp_path and tmp.name.startswith(".record.") and tmp.name.endswith(".part.json")
    assert events == [("fsync", str(tmp)), ("replace", f"{tmp} -> {path}"), ("fsync", str(tmp_path))]
    assert not tmp.exists()
    assert json.loads(path.read_text()) == {"final": None}


# ----------------------------------------------------------------------------- algorithm files
@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("raise RuntimeError('no GPU here')\n", "RuntimeError: no GPU here"),
        ("import sys\nsys.exit(3)\n", "it called sys.exit(3) while being imported"),
        ("def broken(:\n    pass\n", "SyntaxError at line 1: "),
        ("x = {}['missing']\n", "KeyError: 'missing'"),
        ("import no_such_package_here\n", "ModuleNotFoundError: No module named 'no_such_package_here'"),
    ],
    ids=["raises", "sys.exit", "syntax", "keyerror", "import"],
)
def test_an_algos_file_that_fails_on_import_is_one_line_naming_it(tmp_path, capsys, source, message):
    algo = tmp_path / "my_algo.py"
    algo.write_text(source)
    argv = [
        "run",
        "--algos",
        f"{algo}:Algo",
        "--envs",
        FAST_ENV,
        "--seeds",
        "0",
        "--out",
        str(tmp_path / "o"),
    ]
    error = one_line_error(argv, capsys)
    assert f"algorithm '{algo}:Algo': cannot import module '{algo}': {message}" in error
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------------- sweep files
BAD_FIELDS = [
    ("workers", "0", "an int >= 1"),
    ("workers", "-2", "an int >= 1"),
    ("workers", '"2"', "an int >= 1"),
    ("workers", "1.5", "an int >= 1"),
    ("workers", "true", "an int >= 1"),
    ("steps", "true", "an int >= 1"),
    ("steps", "0", "an int >= 1"),
    ("steps", '"100"', "an int >= 1"),
    ("steps", "2.5", "an int >= 1"),
    ("eval_every", "-1", "an int >= 0"),
    ("eval_every", "false", "an int >= 0"),
    ("eval_episodes", "0", "an int >= 1"),
    ("threads", "0", "an int >= 1"),
    ("threads", '"1"', "an int >= 1"),
    ("device", '"gpu"', "a torch device"),
    ("device", "1", "a torch device"),
    ("device", '"cuda:x"', "a torch device"),
    ("preset", '"huge"', "one of smoke, demo, cpu, paper"),
    ("preset", "1", "one of"),
    ("backend", '"slurm"', "one of local, ray"),
    ("cpus_per_cell", "0", "a number > 0"),
    ("cpus_per_cell", '"1"', "a number > 0"),
    ("gpus_per_cell", "-1", "a number >= 0"),
    ("gpus_per_cell", "true", "a number >= 0"),
    ("ray_address", "5", "a non-empty string"),
    ("out", "5", "a non-empty string"),
    ("out", '""', "a non-empty string"),
    ("algos", "5", "a non-empty list of names"),
    ("algos", "[]", "a non-empty list of names"),
    ("algos", "[1]", "a non-empty list of names"),
    ("envs", "7", "a non-empty list of names"),
    ("seeds", "true", "a range such as '0-4'"),
    ("seeds", "-1", "a range such as '0-4'"),
    ("seeds", '"a-b"', "a range such as '0-4'"),
    ("heldout_pairs", "-1", "an int >= 0"),
    ("heldout_pairs", "true", "an int >= 0"),
    ("env_kwargs", '"x"', "a table of keyword arguments"),
    ("env_kwargs", "[1]", "a table of keyword arguments"),
    ("overrides", "[1]", "a table of tables"),
    ("overrides", "{ rime = 1 }", "a table of tables"),
]
BASE = {"algos": f'["{target("ZeroPolicy")}"]', "envs": f'["{FAST_ENV}"]', "seeds": '"0"', "steps": "200"}


@pytest.mark.parametrize(
    ("field", "value", "allowed"), BAD_FIELDS, ids=[f"{f}={v}" for f, v, _ in BAD_FIELDS]
)
def test_a_sweep_file_field_of_the_wrong_type_or_range_is_refused_naming_it(
    tmp_path, capsys, field, value, allowed
):
    out = tmp_path / "out"
    settings = {**BASE, "out": f'"{out}"', "eval_every": "100", "eval_episodes": "1", field: value}
    path = tmp_path / "sweep.toml"
    path.write_text("".join(f"{key} = {text}\n" for key, text in settings.items()))
    error = one_line_error(["run", "--sweep", str(path), "--quiet"], capsys)
    assert f"{path}: {field} must be {allowed}" in error and error.endswith(f", got {_toml(value)!r}")
    assert not out.exists()


def _toml(text: str):
    import tomllib

    return tomllib.loads(f"v = {text}")["v"]


@pytest.mark.parametrize(
    ("option", "value", "allowed"),
    [
        ("--workers", "0", "an int >= 1"),
        ("--steps", "0", "an int >= 1"),
        ("--device", "gpu", "a torch device"),
        ("--heldout-pairs", "-1", "an int >= 0"),
    ],
)
def test_a_bad_option_value_is_refused_naming_the_option(tmp_path, capsys, option, value, allowed):
    argv = [
        "run",
        "--algos",
        target("ZeroPolicy"),
        "--envs",
        FAST_ENV,
        "--seeds",
        "0",
        "--out",
        str(tmp_path),
    ]
    error = one_line_error([*argv, option, value], capsys)
    assert f"{option} must be {allowed}" in error


def test_a_sweep_file_that_is_not_toml_is_refused_naming_it(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text("algos = [rime\n")
    assert f"{path} is not valid TOML" in one_line_error(["run", "--sweep", str(path)], capsys)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("{'seeds': [0]}", "not JSON: Expecting property name enclosed in double quotes: line 1 column 2"),
        ("", "not JSON: Expecting value: line 1 column 1"),
        ("[1, 2]", "a list, not a JSON object"),
        ('{"algos": ["sac"], "envs": "PbRL/Reacher-oracle-v0", "seeds": [0], "plan": {}}',
         "key 'envs' is a string, expected a list"),
        ('{"algos": ["sac"], "envs": [], "seeds": [0]}', "key 'plan' is missing, expected an object"),
    ],
)  # fmt: skip
def test_a_damaged_sweep_json_is_refused_naming_it(tmp_path, capsys, text, problem):
    (tmp_path / "sweep.json").write_text(text)
    message = f"{tmp_path / 'sweep.json'} is not a sweep definition ({problem}"
    run = ["run", "--algos", "sac", "--envs", FAST_ENV, "--seeds", "0", "--out", str(tmp_path)]
    for argv in (["status", str(tmp_path)], ["report", str(tmp_path)], run):
        assert message in one_line_error(argv, capsys), argv
    assert main(["reward", "status", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    # An object without a key of this track's grid is the other track's sweep, and the reward track says so.
    assert err.count("\n") == 1 and (message in err or "holds an RL-track sweep" in err), err


def test_the_sweep_files_in_the_repository_pass_the_checks():
    import argparse

    from pbrl_envs.benchmark.cli import _load_sweep_file, _load_toml
    from pbrl_envs.reward_track.cli import _settings

    sweeps = sorted((Path(__file__).parents[2] / "benchmarks" / "sweeps").glob("*.toml"))
    assert sweeps
    for path in sweeps:
        if "learners" in _load_toml(path):  # a reward-track sweep: pbrl-bench reward run's checks
            assert _settings(argparse.Namespace(sweep=path, set=[]))["teachers"]
        else:
            assert _load_sweep_file(path)["algos"]


def test_a_bool_is_not_a_step_count_for_a_run_plan():
    with pytest.raises(ValueError, match="steps must be a positive int or None, got True"):
        RunPlan(steps=True)
    assert Cell("sac", FAST_ENV, 0).key == "sac__PbRL_Reacher-mistake0.3-v0__seed0"


def test_the_modules_examples_run():
    import doctest

    from pbrl_envs.benchmark import paper, records, report, session_tables, settings, sweep

    for module in (paper, records, report, session_tables, settings, sweep):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0


# ------------------------------------------------------------------------------------ progress
def test_progress_in_a_log_is_a_line_per_cell_and_a_bar_only_on_a_terminal(capsys, monkeypatch):
    import io
    import sys

    from pbrl_envs.benchmark.sweep import Progress

    display = Progress(2, enabled=True)  # capsys's stderr is not a terminal, like a log file
    display.show(2)
    display.done(failed=False, key="sac__a__seed0")
    display.done(failed=True, key="sac__a__seed1")
    display.close()
    err = capsys.readouterr().err
    assert "\r" not in err
    assert err.splitlines() == [
        "pbrl-bench: cell sac__a__seed0 finished (1/2 ended, 0 failed)",
        "pbrl-bench: cell sac__a__seed1 failed (2/2 ended, 1 failed)",
    ]
    quiet = Progress(2, enabled=False)
    quiet.done(failed=False, key="x")
    quiet.close()
    assert capsys.readouterr().err == ""

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    bar = Progress(1, enabled=True)
    bar.done(failed=False, key="x")
    bar.close()
    drawn = terminal.getvalue()
    assert "\r" in drawn and "1/1" in drawn and "pbrl-bench: cell" not in drawn

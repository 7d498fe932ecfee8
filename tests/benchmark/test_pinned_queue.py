"""benchmarks/pinned_queue.sh: sweeps run from clones pinned at a commit; finished cells never run again.

The queue runs real (tiny) sac cells through `pbrl-bench` from a clone of this repository's HEAD, with this
working tree's two scripts, in a scratch checkout made by `git clone`.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = ("pinned_queue.sh", "sync_cells.sh")
VENV = Path(sys.prefix)  # the environment running the tests has pbrl-bench
SWEEP = """algos = ["sac"]
envs = ["PbRL/Reacher-mistake0.3-v0"]
seeds = "0"
preset = "smoke"
steps = 600
eval_every = 300
out = "results/queue_test"
workers = 1
"""
CELL = "cells/sac__PbRL_Reacher-mistake0.3-v0__seed{}"


def _git(*args: str, cwd: Path) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    """A clone of this repository's HEAD with this tree's queue scripts and an untracked sweep file."""
    root = tmp_path / "checkout"
    _git("clone", "-q", str(REPO), str(root), cwd=tmp_path)
    for name in SCRIPTS:
        shutil.copy2(REPO / "benchmarks" / name, root / "benchmarks" / name)
    (root / "q.toml").write_text(SWEEP)
    return root


def _queue(checkout: Path, text: str, pinned: Path) -> subprocess.CompletedProcess:
    queue = checkout / "queue.txt"
    queue.write_text(text)
    return subprocess.run(
        ["bash", str(checkout / "benchmarks" / "pinned_queue.sh"), str(queue), str(VENV)],
        cwd=checkout, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PINNED_DIR": str(pinned)},
    )  # fmt: skip


def test_a_commit_line_runs_from_its_own_clone_and_a_finished_cell_is_never_run_again(checkout, tmp_path):
    head = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    done = _queue(checkout, f"# the grid\n{head[:7]} q.toml\n", pinned)
    assert done.returncode == 0, done.stderr
    clone = pinned / head[:12]
    assert _git("rev-parse", "HEAD", cwd=clone) == head
    assert (clone / "q.toml").read_text() == SWEEP  # copied in: the pin lacks it
    first = checkout / "results/queue_test" / CELL.format(0) / "record.json"  # copied back to the checkout
    record = json.loads(first.read_text())
    assert record["status"] == "finished"
    assert record["environment"]["git_commit"] == head and record["environment"]["git_dirty"] is False
    before = first.read_bytes()

    # A clone that lacks seed 0 (a fresh one, next session) and holds a killed attempt of seed 1.
    shutil.rmtree(clone / "results/queue_test" / CELL.format(0))
    killed = clone / "results/queue_test" / CELL.format(1) / "work"
    killed.mkdir(parents=True)
    (killed / "metrics.csv").write_text("step,value\n999,1\n")
    again = _queue(checkout, f"{head} q.toml --seeds 0-1\n", pinned)
    assert again.returncode == 0, again.stderr
    # this pin's runner continues killed cells, so the queue keeps them for it; sac cannot resume, so the
    # runner sets the attempt aside and runs the cell from the start
    assert "keeping unfinished cells" in again.stdout and "removing unfinished" not in again.stdout
    assert (clone / "results/queue_test" / CELL.format(0) / "record.json").read_bytes() == before  # not rerun
    assert first.read_bytes() == before
    second = checkout / "results/queue_test" / CELL.format(1)
    assert json.loads((second / "record.json").read_text())["status"] == "finished"
    cell = clone / "results/queue_test" / CELL.format(1)
    assert (cell / "earlier-attempt" / "metrics.csv").exists()
    assert not (cell / "work" / "metrics.csv").exists()


def test_a_relative_pinned_dir_still_runs_the_pins_code(checkout, tmp_path):
    # A commit only the scratch checkout has: the record names it only if the clone's code ran (a
    # relative PINNED_DIR once left PYTHONPATH naming nothing inside the clone, so the venv's code ran).
    _git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "--allow-empty", "-m", "pin",
         cwd=checkout)  # fmt: skip
    pin = _git("rev-parse", "HEAD", cwd=checkout)
    assert pin != _git("rev-parse", "HEAD", cwd=REPO)
    done = _queue(checkout, f"{pin[:7]} q.toml\n", Path("../side"))  # relative to the checkout
    assert done.returncode == 0, done.stderr
    assert _git("rev-parse", "HEAD", cwd=tmp_path / "side" / pin[:12]) == pin
    record = json.loads((checkout / "results/queue_test" / CELL.format(0) / "record.json").read_text())
    assert record["environment"]["git_commit"] == pin


def test_at_a_pin_whose_runner_cannot_resume_the_queue_removes_unfinished_cells(checkout, tmp_path):
    cell_py = checkout / "pbrl_envs" / "benchmark" / "cell.py"
    text = cell_py.read_text()
    assert "\nRESUMES_KILLED_CELLS = True\n" in text  # HEAD's runner resumes; this pin's must not
    cell_py.write_text(text.replace("\nRESUMES_KILLED_CELLS = True\n", "\nRESUMES_KILLED_CELLS = False\n"))
    _git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "a pin before resume", cwd=checkout)
    old = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    killed = pinned / old[:12] / "results/queue_test" / CELL.format(0) / "work"
    _git("clone", "-q", str(checkout), str(pinned / old[:12]), cwd=tmp_path)
    killed.mkdir(parents=True)
    (killed / "metrics.csv").write_text("step,value\n999,1\n")
    done = _queue(checkout, f"{old} q.toml\n", pinned)
    assert done.returncode == 0, done.stderr
    assert "removing unfinished" in done.stdout and "keeping unfinished" not in done.stdout
    assert not killed.parent.joinpath("earlier-attempt").exists()  # deleted, not set aside
    assert json.loads((killed.parent / "record.json").read_text())["status"] == "finished"


def test_a_clone_whose_run_rewrote_its_committed_sweep_json_is_run_again_but_a_changed_record_is_refused(
    checkout, tmp_path
):
    head = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    assert _queue(checkout, f"{head} q.toml\n", pinned).returncode == 0
    # the results come back to the checkout and are committed there, sweep.json naming the first clone
    _git("add", "q.toml", "results", cwd=checkout)
    _git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "results", cwd=checkout)
    pin = _git("rev-parse", "HEAD", cwd=checkout)
    first = _queue(checkout, f"{pin} q.toml\n", pinned)
    assert first.returncode == 0, first.stderr
    assert "1 skipped (done before)" in first.stdout
    clone = pinned / pin[:12]
    assert _git("status", "--porcelain", "--untracked-files=no", cwd=clone) == (
        "M results/queue_test/sweep.json"  # the run wrote its own clone's root there
    )
    again = _queue(checkout, f"{pin} q.toml\n", pinned)  # the next session's queue
    assert again.returncode == 0, again.stderr
    assert "1 skipped (done before)" in again.stdout
    record = clone / "results/queue_test" / CELL.format(0) / "record.json"
    record.write_text(record.read_text().replace('"finished"', '"edited"', 1))
    edited = _queue(checkout, f"{pin} q.toml\n", pinned)
    assert edited.returncode == 2
    assert "has changed tracked files" in edited.stderr


def test_a_bad_line_stops_the_queue_before_anything_runs(checkout, tmp_path):
    head = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    bad = _queue(checkout, f"{head} q.toml\nnosuchpin q.toml\n", pinned)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"pinned_queue: {checkout}/queue.txt:2: nosuchpin is neither a clone's folder nor a commit of "
        f"{checkout}"
    ]
    assert not pinned.exists()  # the good first line made no clone
    assert _queue(checkout, f"{head} missing.toml\n", pinned).stderr.strip() == (
        f"pinned_queue: {checkout}/queue.txt:1: no missing.toml at {head[:12]} nor in {checkout}"
    )
    clone = pinned / head[:12]
    _git("clone", "-q", str(checkout), str(clone), cwd=tmp_path)
    (clone / "README.md").write_text("edited\n")
    edited = _queue(checkout, f"{head} q.toml\n", pinned)
    assert edited.returncode == 2
    assert "has changed tracked files" in edited.stderr
    assert not (clone / "results").exists()


def test_an_exec_line_runs_the_clones_code_resumes_a_folder_and_is_skipped_once_its_file_is_here(
    checkout, tmp_path
):
    head = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    clone = pinned / head[:12]
    where = "python -c 'import pbrl_envs, sys; print(pbrl_envs.__file__, sys.prefix)' > out/where.txt"
    (checkout / "out/log").mkdir(parents=True)
    (checkout / "out/log/runs.txt").write_text("run 1\n")  # an earlier session's part of the work
    queue = f"{head} exec out/where.txt mkdir -p out && {where}\n"
    ran = _queue(checkout, queue + f"{head} exec out/log echo run 2 >> out/log/runs.txt\n", pinned)
    assert ran.returncode == 0, ran.stderr
    module, prefix = (checkout / "out/where.txt").read_text().split()
    assert module == f"{clone}/pbrl_envs/__init__.py" and prefix == str(VENV)  # the clone's code, the venv
    assert (checkout / "out/log/runs.txt").read_text() == "run 1\nrun 2\n"  # seeded, resumed, copied back
    (checkout / "out/where.txt").write_text("kept\n")
    again = _queue(checkout, queue, pinned)
    assert "done before: out/where.txt" in again.stdout
    assert (checkout / "out/where.txt").read_text() == "kept\n"
    bad = _queue(checkout, f"{head} exec /tmp/x.json python x.py\n", pinned)
    assert bad.returncode == 2
    assert bad.stderr.strip() == (
        f"pinned_queue: {checkout}/queue.txt:1: an exec line is PIN exec OUTPUT COMMAND (OUTPUT relative "
        "to the clone)"
    )


def test_a_running_queue_is_not_disturbed_by_an_edit_of_its_script(checkout, tmp_path):
    """A queue runs for hours while the checkout changes; bash must not read the edited script mid-run."""
    head = _git("rev-parse", "HEAD", cwd=checkout)
    pinned = tmp_path / "pinned"
    started, release = tmp_path / "started", tmp_path / "release"
    wait = f"touch {started}; while [ ! -f {release} ]; do sleep 0.1; done; echo done > out.txt"
    queue = checkout / "queue.txt"
    second = f"{head} exec out2.txt bash -c 'echo 2 > out2.txt'"
    queue.write_text(f"{head} exec out.txt bash -c '{wait}'\n{second}\n")
    script = checkout / "benchmarks" / "pinned_queue.sh"
    process = subprocess.Popen(
        ["bash", str(script), str(queue), str(VENV)], cwd=checkout, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PINNED_DIR": str(pinned)},
    )  # fmt: skip
    try:
        for _ in range(600):
            if started.exists() or process.poll() is not None:
                break
            time.sleep(0.1)
        assert started.exists(), process.communicate()
        lines = script.read_text().splitlines(keepends=True)
        edit = "# an edit made while the queue runs: every byte after it moves\n" * 40
        script.write_text(lines[0] + edit + "".join(lines[1:]).replace("queue done", "queue finished"))
        release.touch()
        out, err = process.communicate(timeout=300)
    finally:
        process.kill()
    assert process.returncode == 0, err
    assert "queue done" in out and "queue finished" not in out  # the text it started with, to its end
    assert (checkout / "out.txt").read_text() == "done\n" and (checkout / "out2.txt").read_text() == "2\n"

"""`make demo`'s output and the README's copy of it have the same shape: the same kinds of lines in the same
order, and the same columns. A tiny run (the ``smoke`` preset) stands in for the demo's."""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "rime_demo.py"
SESSION_HEADER = next(
    line.split('"')[1] for line in DEMO.read_text().splitlines() if line.startswith("SESSION_HEADER = ")
)  # read from the demo's source: examples/ is not a package on the path

KINDS = [
    ("title", r"\S.* side by side on PbRL/\S+, preset \w+, seed \d+"),
    ("progress", r"\[\s*\d+s\] \S+\s+(\d+ steps, pre-training until step \d+, .*|session \d+, step \d+: .*"
     r"|eval at step \d+: .*)"),
    ("blank", r""),
    ("legend", r"\S+'s sessions \(label acc: .*|precision: .*|acc: flips that undid .*"),
    ("session header", re.escape(SESSION_HEADER) + r"(\s+\S+)+"),
    ("session", r"\s+\d+\s+\d+\s+\d+(\s+(\d+\.\d%|-|\d+\.\d{3})){8,}"),
    ("evaluation header", r"evaluation \(\w+, deterministic episodes on a separate env\)"),
    ("evaluation columns", r"  step(\s+\S+)+"),
    ("evaluation", r"\s*\d+(\s+-?\d+\.\d|\s+nan)+"),
    ("time", r"time \S+: .*\(total \d+s\)"),
    ("wall clock", r"wall clock: \d+s side by side"),
    ("run directory", r"run directory: .*"),
]  # fmt: skip


def kind(line: str) -> str:
    """The kind of one output line, or an error naming it."""
    for name, pattern in KINDS:
        if re.fullmatch(pattern, line):
            return name
    raise AssertionError(f"a line of no known kind: {line!r}")


def shape(text: str) -> list[str]:
    """The kinds of ``text``'s lines, runs of one kind collapsed (the README's run has more sessions)."""
    kinds = [kind(line) for line in text.splitlines()]
    return [k for i, k in enumerate(kinds) if i == 0 or k != kinds[i - 1]]


def readme_block() -> str:
    """The README's copy of the demo's output: the code block that starts with the demo's title line."""
    fences = re.findall(r"^```(\w*)\n(.*?)^```$", (ROOT / "README.md").read_text(), flags=re.S | re.M)
    found = [block for lang, block in fences if not lang and re.match(KINDS[0][1], block.splitlines()[0])]
    assert len(found) == 1, "the README has no (or more than one) copy of the demo's output"
    return found[0]


def columns(text: str, name: str) -> set[int]:
    """The number of columns of every line of kind ``name``."""
    return {len(line.split()) for line in text.splitlines() if kind(line) == name}


def test_the_readme_copy_of_the_demo_has_the_shape_of_a_real_run(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    result = subprocess.run(
        [sys.executable, str(DEMO), "--preset", "smoke", "--run-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    run, readme = result.stdout, readme_block()
    assert shape(run) == shape(readme)
    for name in ("session", "session header", "evaluation", "evaluation columns"):
        assert columns(run, name) == columns(readme, name), name
    assert (tmp_path / "rime" / "curve.png").exists() and (tmp_path / "pebble" / "curve.png").exists()
    assert any("flipped" in line for line in run.splitlines() if line.startswith("[")), "no session line"


def test_a_demo_with_an_unknown_algorithm_says_so_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, str(DEMO), "--algos", "rime,nope"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "--algos 'rime,nope': give distinct names from rime, pebble" in result.stderr

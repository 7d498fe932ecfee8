"""How long the test suite takes: the old one-core run of every test beside ``make test``'s run.

Issue 42's target: ``make test`` within 5 minutes on 2 cores, within 8 with two CPU-burning processes
beside it. Speed targets live here, never as wall-clock assertions in the tests. This runs, one after the
other, in the repository root:

- ``before``: ``python -m pytest -p no:xdist -m 'slow or not slow'``: every test in one process, as
  ``make test`` ran before issue 42 (no slow set, no xdist);
- ``after``: ``make test``'s pytest command (``-n WORKERS --dist loadgroup``; addopts leave out the slow
  set);

and writes, per run, the command, wall-clock seconds, passed/failed/skipped counts, the slowest tests, and
the machine's load average sampled every 15 s while it ran (other processes count: say what they were with
``--load``). Run (about 40 minutes on a loaded 2-core machine; ``--only after`` for the new run alone):

    python benchmarks/test_suite_time.py --load "two RL cells of the grid beside it" \\
        --out benchmarks/results/test_suite_time.json

``--import LABEL=LOG[,SECONDS]`` records the output of a run made by hand instead (its command given by
``--command LABEL=...``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
WORKERS = min(os.cpu_count() or 1, 4)
COMMANDS = {
    "before": [sys.executable, "-m", "pytest", "-p", "no:xdist", "-p", "no:cacheprovider", "-q",
               "-m", "slow or not slow", "--durations=60"],
    "after": [sys.executable, "-m", "pytest", "-n", str(WORKERS), "--dist", "loadgroup", "-p",
              "no:cacheprovider", "-q", "--durations=60"],
}  # fmt: skip
SUMMARY = re.compile(r"^=* ?(\d+ \w+.*?) in ([\d.]+)s", flags=re.M)
COUNT = re.compile(r"(\d+) (passed|failed|skipped|deselected|errors?|xfailed|xpassed)")
DURATION = re.compile(r"^([\d.]+)s (call|setup|teardown)\s+(\S+)")


def machine() -> dict[str, Any]:
    """nproc, the CPU model and the memory of this machine."""
    model = next(
        (line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
         if line.startswith("model name")), platform.processor(),
    )  # fmt: skip
    memory = next(line.split()[1] for line in Path("/proc/meminfo").read_text().splitlines()
                  if line.startswith("MemTotal"))  # fmt: skip
    return {"nproc": os.cpu_count(), "cpu_model": model, "memory_gib": round(int(memory) / 2**20, 1),
            "python": platform.python_version()}  # fmt: skip


def parse(output: str) -> dict[str, Any]:
    """Counts, pytest's own seconds and the slowest tests of a ``pytest -q --durations=N`` output."""
    summary = [m for m in SUMMARY.finditer(output)]
    counts: dict[str, int] = {}
    pytest_seconds = None
    if summary:
        last = summary[-1]
        pytest_seconds = float(last.group(2))
        for number, kind in COUNT.findall(last.group(1)):
            counts[kind.rstrip("s") if kind.startswith("error") else kind] = int(number)
    slowest = [
        {"seconds": float(m.group(1)), "phase": m.group(2), "test": m.group(3)}
        for m in map(DURATION.match, output.splitlines()) if m
    ]  # fmt: skip
    failed = sorted(set(re.findall(r"^FAILED (\S+)", output, flags=re.M)))
    return {"counts": counts, "pytest_seconds": pytest_seconds, "failed": failed, "slowest": slowest}


class LoadSampler(threading.Thread):
    """``/proc/loadavg``'s 1-minute figure every ``every`` seconds until stopped."""

    def __init__(self, every: float = 15.0):
        super().__init__(daemon=True)
        self.every, self.samples, self.stopped = every, [], threading.Event()

    def run(self) -> None:
        while not self.stopped.is_set():
            self.samples.append(float(Path("/proc/loadavg").read_text().split()[0]))
            self.stopped.wait(self.every)


def load_summary(samples: list[float]) -> dict[str, Any]:
    if not samples:
        return {}
    ordered = sorted(samples)
    return {"samples": len(samples), "min": ordered[0], "median": ordered[len(ordered) // 2],
            "max": ordered[-1]}  # fmt: skip


def run(label: str, logs: Path | None) -> dict[str, Any]:
    """Run ``COMMANDS[label]`` in the repository root; its record (its output in ``logs/LABEL.log``)."""
    sampler = LoadSampler()
    sampler.start()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    result = subprocess.run(COMMANDS[label], cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    sampler.stopped.set()
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
        (logs / f"{label}.log").write_text(result.stdout + result.stderr)
    return {
        "command": "python " + " ".join(COMMANDS[label][1:]),
        "exit_status": result.returncode,
        "wall_seconds": round(seconds, 1),
        "cpu_seconds": round(cpu, 1),  # pytest's and every process it waited for, user + system
        "load_average_1min": load_summary(sampler.samples),
        **parse(result.stdout),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(COMMANDS), help="run this one alone")
    parser.add_argument("--load", default="", help="what else ran on the machine meanwhile")
    parser.add_argument("--import", dest="imports", action="append", default=[],
                        metavar="LABEL=LOG[,SECONDS]", help="record a run made by hand")  # fmt: skip
    parser.add_argument("--command", action="append", default=[], metavar="LABEL=COMMAND",
                        help="the command of an --import'ed run")  # fmt: skip
    parser.add_argument("--out", type=Path, help="write the JSON here (default: print it)")
    parser.add_argument("--logs", type=Path, help="keep each run's output in this folder")
    args = parser.parse_args(argv)
    commands = dict(item.split("=", 1) for item in args.command)
    runs: dict[str, Any] = {}
    for item in args.imports:
        label, _, rest = item.partition("=")
        log, _, seconds = rest.partition(",")
        record = parse(Path(log).read_text())
        runs[label] = {"command": commands.get(label, ""), "wall_seconds": float(seconds) if seconds else
                       record["pytest_seconds"], **record}  # fmt: skip
    if not args.imports:
        for label in [args.only] if args.only else list(COMMANDS):
            runs[label] = run(label, args.logs)
    result = {"machine": machine(), "load": args.load, "runs": runs}
    text = json.dumps(result, indent=2) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0 if all(r.get("exit_status", 0) == 0 for r in runs.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

"""How long ``import pbrl_envs`` takes in a fresh interpreter, next to the imports it cannot avoid.

Each of ``--runs`` rounds starts fresh processes for ``import pbrl_envs`` and for its own dependencies
alone (``import numpy, gymnasium``), interleaved so that machine noise hits both alike, and times the
import inside the process (``time.perf_counter`` around it; interpreter start-up excluded). It prints the
medians and the median per-round ratio: what pbrl_envs adds on top of what any Gymnasium env pays.
(The test suite only checks that the import loads no simulator; timing lives here, not in a test.) Run:

    .venv/bin/python benchmarks/import_time.py --runs 15 --out benchmarks/results/import_time.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

IMPORTS = {"pbrl_envs": "import pbrl_envs", "numpy+gymnasium": "import numpy, gymnasium"}


def seconds(statement: str) -> float:
    code = f"import time; t = time.perf_counter(); {statement}; print(time.perf_counter() - t)"
    return float(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    times: dict[str, list[float]] = {name: [] for name in IMPORTS}
    for _ in range(args.runs):
        for name, statement in IMPORTS.items():
            times[name].append(seconds(statement))
    medians = {name: statistics.median(values) for name, values in times.items()}
    ratio = statistics.median(
        a / b for a, b in zip(times["pbrl_envs"], times["numpy+gymnasium"], strict=True)
    )
    for name, value in medians.items():
        print(f"import {name:<16} median {1000 * value:7.1f} ms  (min {1000 * min(times[name]):.1f} ms)")
    print(f"pbrl_envs / (numpy + gymnasium): {ratio:.3f}")
    if args.out:
        result = {
            "command": "python " + " ".join(sys.argv), "date": time.strftime("%Y-%m-%d %H:%M"),
            "platform": platform.platform(), "cpus": os.cpu_count(), "load_average": os.getloadavg(),
            "median_seconds": medians, "ratio_median": ratio, "seconds": times,
        }  # fmt: skip
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

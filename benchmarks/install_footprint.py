"""Install footprints: site-packages of the core install against the extras, each in a fresh venv.

Each variant is ``pip install -c constraints.txt -e ".[EXTRAS]"`` into a new venv (from the package
registry, at the lock's versions); the size is the venv's ``site-packages`` on disk, less an empty venv's
(pip and what ``venv`` puts there itself). ``all+test`` is what ``make`` installs. The JSON is written
after each variant, so a run cut short keeps what it measured.

    python benchmarks/install_footprint.py --out benchmarks/results/install_footprint.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"
VARIANTS = {
    "core": "", "core+mujoco": "[mujoco]", "dmc": "[dmc]", "agent+dmc": "[agent,dmc]", "all": "[all]",
    "all+test": "[all,test]",
}  # fmt: skip


def site_packages_bytes(env: Path) -> int:
    """Bytes of every file under the venv's site-packages."""
    total = 0
    for folder in env.glob("lib/python*/site-packages"):
        for path, _, names in os.walk(folder):
            total += sum(os.lstat(os.path.join(path, n)).st_size for n in names)
    return total


def main() -> None:
    """Install each variant into a fresh venv and print its size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", nargs="*", default=list(VARIANTS), help="which of " + ", ".join(VARIANTS)
    )
    parser.add_argument("--out", type=Path, help="write the numbers as JSON here")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        baseline = Path(tmp) / "empty"
        venv.EnvBuilder(with_pip=True).create(baseline)
        empty = site_packages_bytes(baseline)
        for name in args.variants:
            env = Path(tmp) / name.replace("+", "_")
            venv.EnvBuilder(with_pip=True).create(env)
            started = time.perf_counter()
            subprocess.run(
                [str(env / "bin/python"), "-m", "pip", "install", "--quiet", "-c", str(LOCK),
                 "-e", f"{ROOT}{VARIANTS[name]}"], check=True, capture_output=True,
            )  # fmt: skip
            size = site_packages_bytes(env) - empty
            results[name] = {"extras": VARIANTS[name] or "(none)", "site_packages_mb": round(size / 2**20, 1),
                             "install_seconds": round(time.perf_counter() - started, 1)}  # fmt: skip
            row = results[name]
            print(f"{name:<12} {row['site_packages_mb']:>8.1f} MB  ({row['install_seconds']} s)", flush=True)
            if args.out:
                write(args.out, results)


def write(out: Path, results: dict[str, dict[str, object]]) -> None:
    """The measurements so far, with the command and where they were taken."""
    record = {
        "command": f"python benchmarks/install_footprint.py --out {out}",
        "date": datetime.date.today().isoformat(),
        "python": platform.python_version(),
        "machine": f"{os.cpu_count()} cores, {platform.machine()}",
        "note": "site-packages of a fresh venv after pip install -c constraints.txt -e .[EXTRAS], minus an "
        "empty venv's (pip itself); install_seconds include downloads from the package registry",
        "variants": results,
    }
    out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()

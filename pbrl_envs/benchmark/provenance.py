"""Where a record was made: the package versions, Python, the platform and the git commit of the tree.

Every result record holds :func:`provenance` (the names import from :mod:`pbrl_envs.benchmark.cell` too;
``benchmarks/pinned_queue.sh`` asks a pin's clone for its ``git_state`` there).
"""

from __future__ import annotations

import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

PACKAGES = (
    "pbrl-envs", "gymnasium", "mujoco", "dm-control", "metaworld", "shimmy", "gymnasium-robotics",
    "stable-baselines3", "torch", "numpy",
)  # fmt: skip
"""Packages whose versions every record holds."""


def provenance() -> dict[str, Any]:
    """Package versions, Python, platform and the git commit of the working tree (if it is one)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions, "python": platform.python_version(), "platform": platform.platform(),
        "host": platform.node(), **git_state(),
    }  # fmt: skip


def git_state(where: Path | None = None) -> dict[str, Any]:
    """The commit of the git tree holding ``where`` (default: this package) and whether it differs from it.

    A sweep's ``sweep.json`` is left out of ``git_dirty``: every run rewrites it (the tree's root, the
    seeds run), so a committed one differs after the first run in a clone, while the code is the commit's.
    """
    here = where or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ":/",
             ":(top,exclude,glob)**/sweep.json"],
            cwd=here, capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit, "git_dirty": bool(dirty)}

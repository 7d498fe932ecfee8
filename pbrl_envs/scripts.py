"""The console scripts of ``pyproject.toml``: each CLI's ``main``, run through one catch of missing extras.

Each imports its CLI only when run (:func:`pbrl_envs.extras.run_console_script`), so that ``rime-train``
without the ``[agent]`` extra, or ``pbrl-label serve`` without ``[human]``, prints one line naming the
extra and its ``pip install`` instead of a traceback.
"""

from __future__ import annotations

from pbrl_envs.extras import run_console_script


def pbrl_envs() -> int:
    """``pbrl-envs``: :func:`pbrl_envs.cli.main`."""
    return run_console_script("pbrl-envs", "pbrl_envs.cli:main")


def rime_train() -> int:
    """``rime-train``: :func:`rime_agent.cli.main`."""
    return run_console_script("rime-train", "rime_agent.cli:main")


def pbrl_bench() -> int:
    """``pbrl-bench``: :func:`pbrl_envs.benchmark.cli.main`."""
    return run_console_script("pbrl-bench", "pbrl_envs.benchmark.cli:main")


def pbrl_label() -> int:
    """``pbrl-label``: :func:`pbrl_envs.human.cli.main`."""
    return run_console_script("pbrl-label", "pbrl_envs.human.cli:main")

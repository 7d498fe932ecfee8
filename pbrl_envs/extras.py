"""The optional parts of the package, and the error that names the extra to install when one is missing.

``pip install pbrl-envs`` installs the env family with NumPy and Gymnasium only. Each simulator suite, the
agent, the labelling app, the benchmark runner's figures, Gymnasium's video recorder, the Minari export,
crowd-kit's aggregators and the runner's Ray backend are extras (``pip install 'pbrl-envs[dmc,agent]'``);
:data:`EXTRAS` maps each to the modules it brings.

Whatever uses an extra checks for it first (:func:`require`, :func:`needs`), on import (``rime_agent``,
``pbrl_envs.wrappers.LearnedRewardVecEnv``, the labelling server) or on use (``gym.make`` of a task, a
figure, an export), and raises :class:`MissingExtra`, one line naming the extra and its ``pip install``.
The console scripts run their CLI through :func:`run_console_script`, which prints that line alone
(``rime-train: error: ...``, exit status 2), with no traceback.

Example:
    >>> from pbrl_envs.extras import EXTRAS, MissingExtra, require
    >>> require("core", ("numpy",), "this example")  # present: nothing happens
    >>> try:
    ...     require("dmc", ("no_such_module",), "Walker-walk")
    ... except MissingExtra as error:
    ...     print(error)
    Walker-walk needs the [dmc] extra: pip install 'pbrl-envs[dmc]' (missing module 'no_such_module')
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import sys
from collections.abc import Callable, Iterable, Iterator

import gymnasium as gym

EXTRAS: dict[str, tuple[str, ...]] = {
    "mujoco": ("mujoco", "imageio"),
    "dmc": ("mujoco", "dm_control", "shimmy"),
    "metaworld": ("mujoco", "metaworld"),
    "robotics": ("mujoco", "gymnasium_robotics"),
    "agent": ("torch", "stable_baselines3", "tensorboard", "tqdm", "matplotlib"),
    "human": ("mujoco", "PIL", "imageio_ffmpeg", "starlette", "uvicorn"),
    "bench": ("matplotlib", "tqdm"),
    "video": ("moviepy",),
    "minari": ("minari", "h5py"),
    "ray": ("ray",),
    "crowd": ("crowdkit", "pandas"),
}
"""Each extra of ``pyproject.toml`` and the top-level modules that show it is installed."""

SUITE_EXTRAS: dict[str, str] = {
    "dm_control": "dmc",
    "metaworld": "metaworld",
    "gymnasium_mujoco": "mujoco",
    "gymnasium_robotics": "robotics",
}
"""The extra each simulator suite (:data:`pbrl_envs.suites.SOURCES`) needs."""


class MissingExtra(gym.error.DependencyNotInstalled, ModuleNotFoundError):
    """An optional part of ``pbrl-envs`` is used without its extra installed.

    Both an ``ImportError`` and Gymnasium's ``DependencyNotInstalled``, so either kind of handler catches it.
    """

    def __init__(self, extra: str, what: str, missing: str) -> None:
        super().__init__(
            f"{what} needs the [{extra}] extra: pip install 'pbrl-envs[{extra}]' (missing module {missing!r})"
        )
        self.extra = extra
        self.missing = missing


def missing_modules(modules: Iterable[str]) -> list[str]:
    """The names among ``modules`` that cannot be imported (found without importing them)."""
    absent = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent package that is missing, or a stub with no spec
            found = False
        if not found:
            absent.append(name)
    return absent


def require(extra: str, modules: Iterable[str] | None, what: str) -> None:
    """Raise :class:`MissingExtra` naming ``extra`` unless every module of it is installed.

    Args:
        extra: The extra's name, e.g. ``"dmc"``.
        modules: The modules to look for (default: :data:`EXTRAS` of ``extra``).
        what: What needs them, for the message (e.g. ``"PbRL/Walker-walk-oracle-v0"``).
    """
    absent = missing_modules(EXTRAS[extra] if modules is None else modules)
    if absent:
        raise MissingExtra(extra, what, absent[0])


@contextlib.contextmanager
def needs(extra: str, what: str) -> Iterator[None]:
    """Check ``extra``, and turn an import error raised inside into :class:`MissingExtra` naming it.

    Catches ``ModuleNotFoundError`` and Gymnasium's ``DependencyNotInstalled``, for imports deep inside a
    suite (one of the suite's own dependencies may be the missing one).
    """
    require(extra, None, what)
    try:
        yield
    except MissingExtra:
        raise
    except ModuleNotFoundError as error:
        raise MissingExtra(extra, what, error.name or str(error)) from error
    except gym.error.DependencyNotInstalled as error:
        raise MissingExtra(extra, what, str(error)) from error


def run_console_script(prog: str, main: str | Callable[[], int]) -> int:
    """Run a CLI's ``main`` (``"module:function"``, imported here, or the function) as the script ``prog``.

    A :class:`MissingExtra` raised while importing or running it is printed as one line,
    ``{prog}: error: {message}``, and the exit status is 2: importing ``rime_agent.cli`` without the
    ``[agent]`` extra fails before its ``main`` could catch anything, so the catch is here, outside it.
    """
    try:
        if isinstance(main, str):
            module, _, name = main.partition(":")
            main = getattr(importlib.import_module(module), name)
        return main()
    except MissingExtra as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2

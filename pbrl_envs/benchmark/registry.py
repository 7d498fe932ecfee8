"""Algorithms by name: the ``pbrl_envs.algorithms`` entry-point group, or ``module:attr``.

A package registers its algorithms in its ``pyproject.toml``::

    [project.entry-points."pbrl_envs.algorithms"]
    my-algo = "my_package.module:make_my_algo"

and ``pbrl-bench run --algos my-algo`` finds it once the package is installed. Without registering,
``--algos my_package.module:make_my_algo`` (any importable ``module:attr``) works too, and so does a file:
``--algos path/to/algo.py:MyAlgo``. This package
registers ``sac`` (SB3 SAC on the true reward, the upper bound); rime_agent registers ``rime``,
``pebble`` and the ablations and baselines.

Example:
    >>> from pbrl_envs.benchmark.registry import available_algorithms, load_algorithm
    >>> {"rime", "pebble", "sac"} <= set(available_algorithms())
    True
    >>> load_algorithm("sac").reveals_reward
    True
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import sys
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any

from pbrl_envs.benchmark.algorithm import AlgorithmFactory
from pbrl_envs.extras import MissingExtra

ENTRY_POINT_GROUP = "pbrl_envs.algorithms"


def available_algorithms() -> dict[str, str]:
    """Every registered short name and the ``module:attr`` it points at, sorted by name."""
    return registered(ENTRY_POINT_GROUP)


def registered(group: str) -> dict[str, str]:
    """Every short name of the entry-point ``group`` and the ``module:attr`` it points at, sorted by name."""
    found = {ep.name: ep.value for ep in entry_points(group=group)}
    return dict(sorted(found.items()))


def describe(factory: AlgorithmFactory) -> str:
    """An algorithm's one-line description: the factory's ``description``, else its docstring's first line.

    Docstring markup is dropped (a role's target stays, the inline-code quotes go), so that
    ``pbrl-bench list`` shows plain text.

    Example:
        >>> describe(load_algorithm("sac"))
        'upper bound: SB3 SAC on the true reward (not PbRL)'
        >>> def make(env, seed, config):
        ...     '''Build :class:`~my_package.MyAgent` (``my-algo``).'''
        >>> describe(make)
        'Build MyAgent (my-algo).'
    """
    text = getattr(factory, "description", None) or (inspect.getdoc(factory) or "").strip()
    if not text:
        return "(no description: give the factory a docstring)"
    return plain_text(text.splitlines()[0])


_ROLE = re.compile(r":[\w.:-]+:`(~?)([^`]+)`")


def plain_text(line: str) -> str:
    """``line`` without reStructuredText roles and inline-code quotes."""
    line = _ROLE.sub(lambda m: m[2].rpartition(".")[2] if m[1] else m[2], line)
    return line.replace("``", "")


def load_algorithm(name: str, root: str | Path | None = None) -> AlgorithmFactory:
    """The factory named ``name``: a registered short name, an importable ``module:attr`` or a file.

    Args:
        name: The ``--algos`` value.
        root: The folder a relative ``path/to/algo.py:Attr`` is found in (default: the current folder);
            a sweep records the one it was started from.

    Raises:
        ValueError: If ``name`` is neither, listing the registered names.
    """
    return load_entry(name, ENTRY_POINT_GROUP, "algorithm", root)


def load_entry(name: str, group: str, kind: str, root: str | Path | None = None) -> Any:
    """The callable named ``name`` in the entry-point ``group``, an importable ``module:attr`` or a file.

    :func:`load_algorithm` is this for the algorithms; the reward-learning track finds its learners with
    it (:mod:`pbrl_envs.reward_track.learner`). ``kind`` names what is looked up in the errors.

    Raises:
        ValueError: If ``name`` is none of the three, cannot be imported or is not callable (one line).
        pbrl_envs.extras.MissingExtra: Its module needs an extra that is not installed (named).
    """
    names = registered(group)
    target = names.get(name, name)
    if ":" not in target:
        allowed = ", ".join(names)
        raise ValueError(f"unknown {kind} {name!r}; registered: {allowed} (or give module:attr)")
    module_name, _, attr = target.rpartition(":")
    try:
        if module_name.endswith(".py"):
            module = _import_file(Path(root or ".") / module_name)
        else:
            module = importlib.import_module(module_name)
    except MissingExtra as error:  # not a broken module: the extra to install, named
        raise MissingExtra(error.extra, f"{kind} {name!r}", error.missing) from None
    except (Exception, SystemExit) as error:  # noqa: BLE001  (a user's module may raise anything on import)
        raise ValueError(
            f"{kind} {name!r}: cannot import module {module_name!r}: {_import_failure(error)}"
        ) from None
    factory = module
    for part in attr.split("."):
        factory = getattr(factory, part, None)
        if factory is None:
            raise ValueError(f"{kind} {name!r}: module {module_name!r} has no attribute {attr!r}")
    if not callable(factory):
        raise ValueError(f"{kind} {name!r}: {target} is not callable")
    return factory


def _import_failure(error: BaseException) -> str:
    """One line saying why an import failed: where a syntax error is, what ``sys.exit`` was given."""
    if isinstance(error, SyntaxError):
        return f"SyntaxError at line {error.lineno}: {error.msg}"
    if isinstance(error, SystemExit):
        return f"it called sys.exit({error.code!r}) while being imported"
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else type(error).__name__


def _import_file(path: Path) -> ModuleType:
    """The module in the Python file at ``path`` (loaded once per process)."""
    file = path.resolve()
    if not file.is_file():
        raise ImportError(f"no such file: {file}")
    name = f"pbrl_algorithm_{abs(hash(str(file)))}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module

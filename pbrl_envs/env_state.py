"""Saving and restoring a whole env stack: the ``PbRLEnv`` and the wrappers around it that keep run state.

An algorithm that checkpoints saves the env it was given with :func:`save_env_state` and restores it with
:func:`load_env_state`. The ``PbRLEnv`` at the bottom goes to ``env.npz`` (:meth:`PbRLEnv.save_state`);
every wrapper above it that keeps state of its own (one with ``save_wrapper_state`` and
``load_wrapper_state``, the :class:`StatefulWrapper` protocol) writes its own files into the same folder.
The benchmark runner's evaluation wrapper is one (its curve and evaluation env so far): so a checkpoint of
the algorithm is a checkpoint of the whole cell, whatever wrapper the algorithm runs under.

Restore into a freshly built stack of the same ids and wrappers, then reset the env without a seed to
continue the run. A refused file raises ``ValueError`` naming it; a stack that raised is discarded, not
reused (as the agent it belongs to).

Example:
    >>> import tempfile, gymnasium as gym, pbrl_envs
    >>> from pbrl_envs import load_env_state, save_env_state
    >>> env = gym.make("PbRL/Reacher-mistake0.3-v0")
    >>> _ = env.reset(seed=0)
    >>> for _ in range(50):
    ...     _ = env.step(env.action_space.sample())
    >>> folder = tempfile.mkdtemp()
    >>> save_env_state(env, folder)
    >>> again = gym.make("PbRL/Reacher-mistake0.3-v0")
    >>> load_env_state(again, folder)
    >>> again.unwrapped.state_dict()["episode"] == env.unwrapped.state_dict()["episode"]
    True
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, runtime_checkable

import gymnasium as gym

ENV_FILE = "env.npz"
"""The ``PbRLEnv``'s state file in a checkpoint folder."""


@runtime_checkable
class StatefulWrapper(Protocol):
    """A wrapper whose run state a checkpoint must hold besides the env's."""

    def save_wrapper_state(self, folder: Path) -> None:
        """Write this wrapper's state into ``folder`` (files of names of its own; atomically each)."""
        ...

    def load_wrapper_state(self, folder: Path) -> None:
        """Restore what :meth:`save_wrapper_state` wrote; check it all before applying any of it.

        Raises:
            ValueError: A file is missing or refused; the message names it.
        """
        ...


def stateful_wrappers(env: gym.Env) -> Iterator[StatefulWrapper]:
    """The wrappers of ``env`` (outermost first) that keep state of their own."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, StatefulWrapper):
            yield env
        env = env.env


def save_env_state(env: gym.Env, folder: str | os.PathLike[str]) -> None:
    """Write the state of ``env``'s ``PbRLEnv`` and of each stateful wrapper around it into ``folder``."""
    folder = Path(folder)
    env.unwrapped.save_state(str(folder / ENV_FILE))
    for wrapper in stateful_wrappers(env):
        wrapper.save_wrapper_state(folder)


def load_env_state(env: gym.Env, folder: str | os.PathLike[str]) -> None:
    """Restore what :func:`save_env_state` wrote into a fresh stack of the same env and wrappers.

    Raises:
        FileNotFoundError: ``folder`` has no ``env.npz``.
        ValueError: A file is refused (the message names it).
    """
    folder = Path(folder)
    env.unwrapped.load_state(str(folder / ENV_FILE))
    for wrapper in stateful_wrappers(env):
        wrapper.load_wrapper_state(folder)

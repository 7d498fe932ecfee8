"""The small interface every simulator suite is adapted to, and the suite-specific adapters' loader.

A :class:`Simulator` is the raw task with its true reward, flat ``float32`` observations and no episode
limit of its own: :class:`pbrl_envs.PbRLEnv` owns truncation, history and the teacher, so that every
suite behaves the same way behind it.
"""

from __future__ import annotations

import abc
import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pbrl_envs.suites.spec import TaskSpec


class Simulator(abc.ABC):
    """A raw task: ``reset``/``step`` with the true reward, flat float32 observations, seeded RNG state.

    Every adapter keeps the suite's Gymnasium env in ``_env``; its RNG, rendering and closing are shared.
    """

    _env: gym.Env
    """The suite's Gymnasium env (for dm_control, shimmy's compatibility env)."""

    observation_space: spaces.Box
    """Flat ``float32`` observations."""
    action_space: spaces.Box
    """``float32`` actions."""
    reports_success: bool = False
    """Whether :meth:`step` returns a success flag (Meta-World and Fetch do)."""

    @abc.abstractmethod
    def reset(self, seed: int | None) -> np.ndarray:
        """Start an episode; a seed reseeds the simulator's own RNG first. Returns the first observation."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """Apply ``action``; return (observation, true reward, terminated, success)."""

    def rng(self) -> np.random.Generator | np.random.RandomState:
        """The RNG the simulator draws initial states from (dm_control's is a ``RandomState``)."""
        return self._env.np_random

    def render(self) -> np.ndarray | None:
        """Render the current frame (``rgb_array``), if a render mode was given."""
        return self._env.render()

    def close(self) -> None:
        """Release the simulator."""
        self._env.close()

    def get_rng_state(self) -> str:
        """The simulator RNG's position, as JSON, so a restored run draws what it would have drawn."""
        rng = self.rng()
        if isinstance(rng, np.random.RandomState):
            name, keys, pos, has_gauss, cached = rng.get_state()
            return json.dumps({"RandomState": [name, keys.tolist(), pos, has_gauss, cached]})
        return json.dumps({"Generator": rng.bit_generator.state})

    def set_rng_state(self, state: str) -> None:
        """Restore a position saved by :meth:`get_rng_state`."""
        decoded: dict[str, Any] = json.loads(state)
        rng = self.rng()
        if "RandomState" in decoded and isinstance(rng, np.random.RandomState):
            name, keys, pos, has_gauss, cached = decoded["RandomState"]
            rng.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
        elif "Generator" in decoded and isinstance(rng, np.random.Generator):
            rng.bit_generator.state = decoded["Generator"]
        else:
            raise ValueError(
                f"saved RNG state {list(decoded)} does not fit this simulator's {type(rng).__name__}"
            )


def flat_box(dim: int) -> spaces.Box:
    """An unbounded flat float32 Box of ``dim`` entries."""
    return spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)


def float32_box(space: spaces.Box) -> spaces.Box:
    """The same bounds as ``space``, as float32."""
    return spaces.Box(space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32)


def make_simulator(spec: TaskSpec, render_mode: str | None = None, **kwargs: Any) -> Simulator:
    """Build the simulator of ``spec``; ``kwargs`` go to the suite's own constructor.

    The suite is imported here, not before, so that ``import pbrl_envs`` stays free of simulators.
    """
    if spec.source == "dm_control":
        from pbrl_envs.suites.dm_control_sim import DMControlSimulator

        domain, task = spec.native_id.split("/")
        return DMControlSimulator(domain, task, render_mode=render_mode, **kwargs)
    if spec.source == "metaworld":
        from pbrl_envs.suites.metaworld_sim import MetaWorldSimulator

        return MetaWorldSimulator(spec.native_id, render_mode=render_mode, **kwargs)
    from pbrl_envs.suites.gymnasium_sim import GymnasiumSimulator

    return GymnasiumSimulator(spec.native_id, render_mode=render_mode, **kwargs)

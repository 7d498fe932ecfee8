"""DeepMind Control Suite tasks, through shimmy's dm_control compatibility layer."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from pbrl_envs.suites.simulator import Simulator, flat_box, float32_box


class DMControlSimulator(Simulator):
    """A ``dm_control.suite`` task with its observation dict flattened.

    Observation order: the task's own ``observation_spec()`` order (the order dm_control's
    ``get_observation`` builds its ``OrderedDict`` in, and the one BPref's dmc2gym flattens in), each entry
    raveled in C order. For ``walker/walk`` that is ``orientations`` (14), ``height`` (1), ``velocity`` (9).
    Actions are the suite's own (``[-1, 1]`` for every suite task). No action repeat.

    Seeding, spaces and rendering use shimmy's ``DmControlCompatibilityV0``; steps call the wrapped
    ``dm_env`` directly and flatten its ``OrderedDict``, because shimmy's ``step`` copies the observation
    dict on every step, which would cost about 10% of a fast task's step time.
    """

    def __init__(
        self,
        domain: str,
        task: str,
        render_mode: str | None = None,
        render_kwargs: dict[str, Any] | None = None,
        **task_kwargs: Any,
    ) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from dm_control import suite
        from shimmy.dm_control_compatibility import DmControlCompatibilityV0

        # LQR draws its model's stiffness and damping at load, from this generator (None: the global one):
        # a fixed one makes the task the same in every process. Other domains draw only at reset.
        random = np.random.RandomState(0) if domain == "lqr" else None
        self._dm_env = suite.load(domain, task, task_kwargs={"random": random, **task_kwargs})
        # camera 0, as clips use (physics.render's own default is the free camera, far from the body).
        render_kwargs = {"width": 320, "height": 240, "camera_id": self.clip_camera, **(render_kwargs or {})}
        self._env = DmControlCompatibilityV0(
            self._dm_env, render_mode=render_mode, render_kwargs=render_kwargs
        )
        observation_spec = self._dm_env.observation_spec()
        self.observation_keys: tuple[str, ...] = tuple(observation_spec)
        """The order the observation dict is flattened in."""
        dim = sum(int(np.prod(observation_spec[key].shape)) for key in self.observation_keys)
        self.observation_space = flat_box(dim)
        self.action_space = float32_box(self._env.action_space)

    clip_camera = 0
    """Every suite domain's first camera (Walker's and Cheetah's side view, Quadruped's global view)."""

    def mujoco(self) -> tuple[Any, Any]:  # noqa: D102
        physics = self._dm_env.physics
        return physics.model.ptr, physics.data.ptr

    def _flatten(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        # Entries are arrays or NumPy scalars; ``.ravel()`` handles both and is faster than ``np.ravel``.
        return np.concatenate([observation[key].ravel() for key in self.observation_keys], dtype=np.float32)

    def reset(self, seed: int | None) -> np.ndarray:  # noqa: D102
        if seed is not None:
            # RandomState takes seeds below 2**32; larger ones (any Gymnasium seed) are hashed down.
            small = seed if seed < 2**32 else int(np.random.SeedSequence(seed).generate_state(1)[0])
            self._env.np_random = np.random.RandomState(small)
        return self._flatten(self._dm_env.reset().observation)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:  # noqa: D102
        timestep = self._dm_env.step(action)
        terminated = timestep.last() and timestep.discount == 0
        return self._flatten(timestep.observation), float(timestep.reward or 0.0), bool(terminated), False

"""Meta-World v3 single tasks (MT1), with object and goal positions re-randomised at every reset."""

from __future__ import annotations

from typing import Any

import numpy as np

from pbrl_envs.suites.simulator import Simulator, flat_box, float32_box


class MetaWorldSimulator(Simulator):
    """One Meta-World v3 task, seeded reproducibly.

    Meta-World's seeding has well-known traps (Metaworld#350, #461, #496): ``reset(seed=...)`` is ignored,
    and unless ``seeded_rand_vec`` is set the object and goal positions come from the *global*
    ``np.random``. This adapter therefore sets ``_freeze_rand_vec = False`` (new positions at every reset,
    as BPref and RIME do), ``seeded_rand_vec = True`` (drawn from the env's own ``np_random``), and seeds
    through ``env.seed(seed)``, which reseeds ``np_random`` and the spaces. The observation is the standard
    39-dim one with the goal hidden (``_partially_observable``, as in BPref/RIME); ``reward_function_version``
    defaults to Meta-World's ``"v2"``.
    """

    reports_success = True
    clip_camera = "corner"

    def __init__(
        self,
        native_id: str,
        render_mode: str | None = None,
        camera_name: str | None = None,
        width: int = 320,
        height: int = 240,
        **env_kwargs: Any,
    ) -> None:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        env_class = ALL_V3_ENVIRONMENTS[native_id]
        self._env = env_class(
            render_mode=render_mode,
            camera_name=self.clip_camera if camera_name is None else camera_name,
            width=width,
            height=height,
            **env_kwargs,
        )
        self._env._freeze_rand_vec = False
        self._env._set_task_called = True
        self._env.seeded_rand_vec = True
        self.observation_space = flat_box(int(self._env.observation_space.shape[0]))
        self.action_space = float32_box(self._env.action_space)

    def reset(self, seed: int | None) -> np.ndarray:  # noqa: D102
        if seed is not None:
            self._env.seed(seed)
        observation, _ = self._env.reset()
        return np.asarray(observation, dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:  # noqa: D102
        observation, reward, _, _, info = self._env.step(action)
        return np.asarray(observation, dtype=np.float32), float(reward), False, bool(info["success"])

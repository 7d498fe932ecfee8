"""Gymnasium MuJoCo v5 tasks and gymnasium-robotics Fetch tasks."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from pbrl_envs.suites.simulator import Simulator, flat_box, float32_box

FETCH_OBSERVATION_KEYS: tuple[str, ...] = ("observation", "achieved_goal", "desired_goal")
"""The order goal-conditioned (Fetch) observation dicts are flattened in."""


class GymnasiumSimulator(Simulator):
    """A Gymnasium-registered MuJoCo task, built bare (no ``TimeLimit`` or checker wrappers).

    Dict observations (the Fetch tasks) are flattened in :data:`FETCH_OBSERVATION_KEYS` order. The native
    ``info`` dict is not passed on, because its reward terms (``reward_forward``, ``reward_ctrl`` ...) would
    reveal the hidden reward; only Fetch's ``is_success`` is kept.

    Args:
        native_id: The Gymnasium id.
        render_mode: ``"rgb_array"`` or ``None``.
        reward: ``"module:function"`` of a reward ``f(observation, action)`` replacing the env's own,
            evaluated on the observation the action was taken in.
        env_kwargs: Keyword arguments of the env's constructor.
    """

    def __init__(
        self, native_id: str, render_mode: str | None = None, reward: str | None = None, **env_kwargs: Any
    ) -> None:
        if native_id.startswith("Fetch"):
            # Its import prints a notice about the Adroit tasks' rewards, which do not concern Fetch.
            with contextlib.redirect_stderr(io.StringIO()):
                import gymnasium_robotics

            gym.register_envs(gymnasium_robotics)
        spec = gym.spec(native_id)
        kwargs = {**spec.kwargs, **env_kwargs}
        if render_mode is not None:
            kwargs = {"width": 320, "height": 240, **kwargs, "render_mode": render_mode}
        self._env = load_env_creator(spec.entry_point)(**kwargs)
        space = self._env.observation_space
        self._dict_keys: tuple[str, ...] | None = None
        if isinstance(space, gym.spaces.Dict):
            self._dict_keys = FETCH_OBSERVATION_KEYS
            dim = sum(int(np.prod(space[key].shape)) for key in self._dict_keys)
        else:
            dim = int(np.prod(space.shape))
        self.reports_success = self._dict_keys is not None
        self.observation_space = flat_box(dim)
        self.action_space = float32_box(self._env.action_space)
        self._reward: Callable[[np.ndarray, np.ndarray], float] | None = (
            None if reward is None else load_env_creator(reward)
        )
        self._observation: np.ndarray | None = None

    def configure_camera(self, camera: Any, model: Any) -> None:
        """The env's ``default_camera_config``, tracking the body it names (``trackbodyid``).

        Gymnasium's own renderer (``env.render()``) applies the same settings but keeps the camera free, so
        its frames stay put while the body moves away; clips follow the body, which is what a person judging
        a segment needs to see.
        """
        import mujoco

        renderer = getattr(self._env.unwrapped, "mujoco_renderer", None)
        config = dict(getattr(renderer, "default_cam_config", None) or {})
        mujoco.mjv_defaultFreeCamera(model, camera)
        for key, value in config.items():
            if isinstance(value, np.ndarray):
                getattr(camera, key)[:] = value
            else:
                setattr(camera, key, value)
        if "trackbodyid" in config:
            camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING

    def _flatten(self, observation: Any) -> np.ndarray:
        if self._dict_keys is None:
            return np.asarray(observation, dtype=np.float32).ravel()
        return np.concatenate([np.ravel(observation[key]) for key in self._dict_keys], dtype=np.float32)

    def reset(self, seed: int | None) -> np.ndarray:  # noqa: D102
        observation, _ = self._env.reset(seed=seed)
        self._observation = self._flatten(observation)
        return self._observation

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:  # noqa: D102
        observation, reward, terminated, _, info = self._env.step(action)
        if self._reward is not None:
            reward = self._reward(self._observation, action)
        success = bool(info.get("is_success", False))
        self._observation = self._flatten(observation)
        return self._observation, float(reward), bool(terminated), success

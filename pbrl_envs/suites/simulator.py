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
    _state_reader: tuple[Any, int, int] | None = None
    """``mj_getState``, the state bits and the state size, looked up at the first :meth:`physics_state`."""

    @abc.abstractmethod
    def reset(self, seed: int | None) -> np.ndarray:
        """Start an episode; a seed reseeds the simulator's own RNG first. Returns the first observation."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """Apply ``action``; return (observation, true reward, terminated, success)."""

    clip_camera: str | int | None = None
    """The camera clips of segments are rendered from: a model camera's name or id, or ``None`` for the
    suite's default view (:meth:`configure_camera`)."""

    def mujoco(self) -> tuple[Any, Any]:
        """The ``mujoco.MjModel`` and ``mujoco.MjData`` this simulator steps."""
        unwrapped = self._env.unwrapped
        return unwrapped.model, unwrapped.data

    def physics_state(self) -> np.ndarray:
        """What a frame is drawn from: ``qpos`` and the mocap bodies' poses, float64 ``(state_dim,)``.

        Recorded at every step when segments are to be shown to people, so that a clip is rendered later
        from these states and nothing is simulated twice.
        """
        model, data = self.mujoco()
        if self._state_reader is None:  # once: this runs at every step of a human run
            import mujoco

            spec = render_state_spec()
            self._state_reader = (mujoco.mj_getState, spec, mujoco.mj_stateSize(model, spec))
        get_state, spec, size = self._state_reader
        state = np.empty(size, dtype=np.float64)
        get_state(model, data, state, spec)
        return state

    def configure_camera(self, camera: Any, model: Any) -> None:
        """Point a ``mujoco.MjvCamera`` at the task the way the suite's own renderer does.

        The base version uses :attr:`clip_camera` when it names a model camera, and otherwise a free camera
        at MuJoCo's default view; the Gymnasium adapter applies the env's ``default_camera_config``.
        """
        import mujoco

        name_or_id = self.clip_camera
        if isinstance(name_or_id, str):
            name_or_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name_or_id)
        if name_or_id is not None and 0 <= name_or_id < model.ncam:
            camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            camera.fixedcamid = int(name_or_id)
        else:
            mujoco.mjv_defaultFreeCamera(model, camera)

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

    def checked_rng_state(self, state: Any) -> tuple[str, Any]:
        """A state saved by :meth:`get_rng_state`, decoded and tried on a scratch RNG of this kind.

        Raises:
            ValueError: The state is not such JSON, or does not fit this simulator's RNG.
        """
        rng = self.rng()
        try:
            decoded = json.loads(str(state.item() if isinstance(state, np.ndarray) else state))
            if not isinstance(decoded, dict):
                raise TypeError(f"a JSON {type(decoded).__name__}")
            if "RandomState" in decoded and isinstance(rng, np.random.RandomState):
                name, keys, pos, has_gauss, cached = decoded["RandomState"]
                checked = ("RandomState", (name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
                np.random.RandomState().set_state(checked[1])
                return checked
            if "Generator" in decoded and isinstance(rng, np.random.Generator):
                type(rng.bit_generator)().state = decoded["Generator"]
                return ("Generator", decoded["Generator"])
        except (ValueError, TypeError, KeyError, OverflowError) as error:
            raise ValueError(f"saved state field 'sim_rng' is not an RNG state ({error})") from None
        raise ValueError(
            f"saved state field 'sim_rng' holds {list(decoded)}, which does not fit this simulator's "
            f"{type(rng).__name__}"
        )

    def set_rng_state(self, state: Any) -> None:
        """Restore a position saved by :meth:`get_rng_state` (checked first: a bad one changes nothing)."""
        self.apply_rng_state(self.checked_rng_state(state))

    def apply_rng_state(self, checked: tuple[str, Any]) -> None:
        """Apply a state returned by :meth:`checked_rng_state`."""
        kind, value = checked
        if kind == "RandomState":
            self.rng().set_state(value)
        else:
            self.rng().bit_generator.state = value


def render_state_spec() -> int:
    """The ``mujoco.mjtState`` bits of :meth:`Simulator.physics_state` (positions and mocap poses)."""
    import mujoco

    return int(
        mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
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

    Raises:
        pbrl_envs.extras.MissingExtra: The suite is not installed; the message names the extra to install.
    """
    from pbrl_envs.extras import SUITE_EXTRAS, needs

    with needs(SUITE_EXTRAS[spec.source], f"task {spec.name} (a {spec.source} task)"):
        return _make(spec, render_mode, **kwargs)


def _make(spec: TaskSpec, render_mode: str | None, **kwargs: Any) -> Simulator:
    if spec.source == "dm_control":
        from pbrl_envs.suites.dm_control_sim import DMControlSimulator

        domain, task = spec.native_id.split("/")
        return DMControlSimulator(domain, task, render_mode=render_mode, **kwargs)
    if spec.source == "metaworld":
        from pbrl_envs.suites.metaworld_sim import MetaWorldSimulator

        return MetaWorldSimulator(spec.native_id, render_mode=render_mode, **kwargs)
    from pbrl_envs.suites.gymnasium_sim import GymnasiumSimulator

    return GymnasiumSimulator(
        spec.native_id, render_mode=render_mode, reward=spec.reward, **{**dict(spec.native_kwargs), **kwargs}
    )

"""Rendering segments to looping clips from recorded physics states, without simulating anything.

A :class:`ClipRenderer` owns a copy of the task's MuJoCo model and its own ``MjData``: for each recorded
state it sets the positions (``mj_setState``), runs the kinematics and draws one frame, so the training
simulator is never touched and no episode is re-simulated. Frames go straight into a clip file, a VP9
WebM by default (:mod:`pbrl_envs.human.encode`; the page loops it); a clip's frames are dropped as soon as
it is written.

Speed: shadows, reflections and multisampling are off. Together that made frames 3-5x faster here
(``benchmarks/clip_render.py`` measures it); people judging a backflip do not need soft shadows.
Headless machines need ``MUJOCO_GL=egl`` (set by default here when nothing else was chosen).

Example:
    >>> import gymnasium as gym, pbrl_envs
    >>> from pbrl_envs.human.render import ClipRenderer
    >>> env = gym.make("PbRL/Hopper-backflip-oracle-v0", record_physics=True).unwrapped
    >>> _ = env.reset(seed=0)
    >>> for _ in range(60):
    ...     _ = env.step(env.action_space.sample())
    >>> renderer = ClipRenderer.for_env(env, width=64, height=48)
    >>> renderer.frames(env.segment_physics(0)).shape
    (50, 48, 64, 3)
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.human.encode import CLIP_FORMATS, write_webm, write_webp
from pbrl_envs.suites.simulator import Simulator, render_state_spec


@dataclass(frozen=True)
class ClipConfig:
    """How clips look.

    Attributes:
        width: Frame width in pixels.
        height: Frame height in pixels.
        fps: Playback frames per second (one frame per env step). 25 shows a 50-step segment in 2 s;
            browsers slow down frames shorter than 20 ms, so real time (125 fps on Hopper) is not possible.
        format: ``"webm"`` (VP9 video, at most 146 KiB a 50-step clip) or ``"webp"`` (animated WebP,
            540 KiB a Hopper clip at 320x240; needs no ffmpeg). Also the clip files' extension.
        crf: VP9 quality for ``"webm"``, 0-63: lower is sharper and bigger (about 6% a step).
        max_kbps: The bitrate budget of a ``"webm"`` clip in kbit/s (``None``: none). 600 holds a 2 s clip
            (50 steps at 25 fps) to 146 KiB: a clip over it is encoded again at a higher ``crf``.
        quality: WebP quality for ``"webp"``, 0-100.
        shadows: Draw shadows and reflections (3-5x slower with multisampling).
    """

    width: int = 320
    height: int = 240
    fps: float = 25.0
    format: str = "webm"
    crf: int = 32
    max_kbps: float | None = 600.0
    quality: int = 75
    shadows: bool = False

    def __post_init__(self) -> None:
        """Refuse sizes and rates that cannot make a clip."""
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 8 <= value <= 2048:
                raise ValueError(f"clip {name} must be an int in [8, 2048], got {value!r}")
        if not 1.0 <= float(self.fps) <= 50.0:
            raise ValueError(
                f"clip fps must be in [1, 50] (browsers slow down faster frames), got {self.fps!r}"
            )
        if self.format not in CLIP_FORMATS:
            raise ValueError(f"clip format must be one of {', '.join(CLIP_FORMATS)}, got {self.format!r}")
        for name, top in (("crf", 63), ("quality", 100)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
                raise ValueError(f"clip {name} must be an int in [0, {top}], got {value!r}")
        budget = self.max_kbps
        if budget is not None and (
            isinstance(budget, bool) or not isinstance(budget, int | float) or not 10 <= budget <= 100_000
        ):
            raise ValueError(f"clip max_kbps must be None or in [10, 100000] kbit/s, got {budget!r}")

    @property
    def suffix(self) -> str:
        """The clip files' extension, e.g. ``".webm"``."""
        return "." + self.format


class ClipRenderer:
    """Draws frames of one task's model from recorded states, offscreen.

    Args:
        simulator: The env's simulator (its model is copied; its camera set-up is reused).
        config: Size, rate and quality.
    """

    def __init__(self, simulator: Simulator, config: ClipConfig | None = None) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self.config = config or ClipConfig()
        model, _ = simulator.mujoco()
        self._model = copy.deepcopy(model)
        visual = self._model.vis
        visual.global_.offwidth = max(visual.global_.offwidth, self.config.width)
        visual.global_.offheight = max(visual.global_.offheight, self.config.height)
        if not self.config.shadows:
            visual.quality.offsamples = 0
        self._data = mujoco.MjData(self._model)
        self._spec = render_state_spec()
        self._state_size = mujoco.mj_stateSize(self._model, self._spec)
        try:
            self._renderer = mujoco.Renderer(self._model, self.config.height, self.config.width)
        except Exception as error:  # MuJoCo raises plain Exceptions for GL failures
            raise RuntimeError(
                f"could not open an offscreen OpenGL context ({error}); on a headless machine set "
                "MUJOCO_GL=egl before anything imports mujoco"
            ) from error
        if not self.config.shadows:
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
                self._renderer.scene.flags[flag] = False
        self._simulator = simulator

    @classmethod
    def for_env(cls, env: Any, **config: Any) -> ClipRenderer:
        """A renderer for a :class:`pbrl_envs.PbRLEnv` (its simulator and task)."""
        return cls(env.simulator, ClipConfig(**config))

    def frames(self, states: np.ndarray) -> np.ndarray:
        """uint8 ``(T, height, width, 3)``: one frame per row of ``states`` (``(T, state_dim)``)."""
        import mujoco

        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self._state_size:
            raise ValueError(
                f"states must have shape (T, {self._state_size}) for this model, got {states.shape}"
            )
        # A fresh camera for every clip: a tracking camera follows its body with smoothing, so reusing one
        # would make a clip's first frames depend on the clip drawn before it.
        camera = mujoco.MjvCamera()
        self._simulator.configure_camera(camera, self._model)
        out = np.empty((len(states), self.config.height, self.config.width, 3), dtype=np.uint8)
        for t, state in enumerate(states):
            mujoco.mj_setState(self._model, self._data, state, self._spec)
            mujoco.mj_forward(self._model, self._data)
            self._renderer.update_scene(self._data, camera=camera)
            out[t] = self._renderer.render()
        return out

    def write_clip(self, states: np.ndarray, path: str | Path) -> Path:
        """Render ``states`` into a looping clip at ``path``, in the configured format, written whole.

        ``path`` should end in :attr:`ClipConfig.suffix`: the server sends a clip's type by its extension.
        """
        config = self.config
        frames = self.frames(states)
        if config.format == "webm":
            return write_webm(frames, path, fps=config.fps, crf=config.crf, max_kbps=config.max_kbps)
        return write_webp(frames, path, fps=config.fps, quality=config.quality)

    def close(self) -> None:
        """Release the OpenGL context."""
        self._renderer.close()

"""The ``human`` teacher: each queried pair is rendered to two clips, queued for people, and waited for.

``gym.make("PbRL/Hopper-backflip-human-v0")`` (or ``teacher="human"`` on any task) answers
:meth:`pbrl_envs.PbRLEnv.query` with labels given in ``pbrl-label serve``. The env records each step's
physics state, so clips are drawn from recorded states when a query arrives; the pairs go into the
labelling directory's SQLite store, and ``query()`` blocks until every pair is answered (left, right,
equal or skip) or the timeout expires. The budget is charged as for the scripted teachers, and a query that
times out charges nothing: asking the same pairs again (a retry, or a run resumed from a checkpoint)
finds them in the store and takes whatever labels were given meanwhile, without asking twice.

Example:
    >>> import gymnasium as gym, pbrl_envs, tempfile
    >>> settings = {"label_dir": tempfile.mkdtemp(), "timeout_s": 0.1}
    >>> env = gym.make("PbRL/Hopper-backflip-human-v0", human=settings)
    >>> env.unwrapped.teacher_name, env.unwrapped.human.config.timeout_s
    ('human', 0.1)
"""

from __future__ import annotations

import os
import secrets
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from pbrl_envs.extras import require
from pbrl_envs.human.render import ClipConfig, ClipRenderer
from pbrl_envs.human.store import LabelStore, NewPair, check_name, new_pair_id

DEFAULT_LABEL_DIR = "pbrl_labels"
"""The labelling directory when neither ``label_dir`` nor ``$PBRL_LABEL_DIR`` says otherwise."""


_SIDE_STREAM = 0x51DE5
"""Mixed into the side coin's seed, so it is independent of the teacher's other draws."""


class HumanFeedbackTimeout(TimeoutError):
    """Some pairs of a query were still unlabelled when the timeout expired. Nothing was charged."""


@dataclass(frozen=True)
class HumanConfig:
    """Where the human teacher's pairs go and how long a query waits for them.

    Attributes:
        label_dir: The labelling directory; ``None`` reads ``$PBRL_LABEL_DIR``, else ``pbrl_labels``.
        run_name: This run's name in the directory; ``None`` draws a random one (kept across checkpoints).
        labeller: Only this labeller sees the run's pairs (the paper gives each labeller their own runs).
        algorithm: Kept with the run for export, never shown on the page (e.g. ``"rime"``).
        timeout_s: Seconds a query waits for its labels before raising :class:`HumanFeedbackTimeout`.
        poll_s: Seconds between looks at the store while waiting.
        announce: Print to stderr what the run is waiting for, and how to label it.
        randomise_sides: Show each pair's first segment on the left or the right by a coin keyed on the
            teacher seed and the pair, against people's bias for one side; answers are turned back.
        clips: How clips are rendered (:class:`pbrl_envs.human.render.ClipConfig`, or its fields).
    """

    label_dir: str | None = None
    run_name: str | None = None
    labeller: str | None = None
    algorithm: str | None = None
    timeout_s: float = 3600.0
    poll_s: float = 0.2
    announce: bool = True
    randomise_sides: bool = True
    clips: ClipConfig = field(default_factory=ClipConfig)

    def __post_init__(self) -> None:
        """Validate names and times; fill the labelling directory; accept ``clips`` as a mapping."""
        if isinstance(self.clips, Mapping):
            object.__setattr__(self, "clips", ClipConfig(**self.clips))
        if self.label_dir is None:
            object.__setattr__(self, "label_dir", os.environ.get("PBRL_LABEL_DIR") or DEFAULT_LABEL_DIR)
        for name in ("run_name", "labeller"):
            if getattr(self, name) is not None:
                check_name(getattr(self, name), name)
        for name in ("timeout_s", "poll_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"human {name} must be a positive number of seconds, got {value!r}")

    @classmethod
    def coerce(cls, value: HumanConfig | Mapping[str, Any] | None) -> HumanConfig:
        """A config from itself, a mapping of its fields (as ``gym.make`` kwargs give it), or ``None``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"human must be a HumanConfig or a mapping of its fields, got {value!r}")
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise ValueError(f"unknown human teacher fields {unknown}; allowed: {sorted(allowed)}")
        return cls(**value)


class HumanTeacher:
    """Labels queries of one :class:`pbrl_envs.PbRLEnv` run through the labelling directory.

    Args:
        config: The teacher's settings.
        env_id: The env's id, kept with the run.
    """

    def __init__(self, config: HumanConfig, env_id: str) -> None:
        require("human", None, f"{env_id} (people as teachers)")
        self.config = config
        self.env_id = env_id
        self.run_name = config.run_name or f"run-{secrets.token_hex(6)}"
        """This run's name in the labelling directory."""
        self._store: LabelStore | None = None
        self._renderer: ClipRenderer | None = None

    @property
    def store(self) -> LabelStore:
        """The labelling directory, opened (and the run attached) at the first query."""
        if self._store is None:
            store = LabelStore(str(self.config.label_dir))
            info = {"algorithm": self.config.algorithm} if self.config.algorithm else {}
            store.open_run(self.run_name, self.env_id, labeller=self.config.labeller, info=info)
            self._store = store
        return self._store

    def label(self, env: Any, starts0: np.ndarray, starts1: np.ndarray) -> np.ndarray:
        """float32 ``(N,)`` labels for the pairs (0 left, 1 right, 0.5 equal, NaN skipped), after waiting.

        Args:
            env: The :class:`pbrl_envs.PbRLEnv` whose segments these are (its history, physics states and
                simulator are read; nothing is stepped).
            starts0: int64 ``(N,)`` first segments' step ids (already checked by the env).
            starts1: int64 ``(N,)`` second segments' step ids.

        Raises:
            HumanFeedbackTimeout: Some pairs were not answered within ``timeout_s``.
        """
        store = self.store
        pairs = list(zip(starts0.tolist(), starts1.tolist(), strict=True))
        unique = list(dict.fromkeys(pairs))
        found = store.find_pairs(self.run_name, [a for a, _ in unique], [b for _, b in unique])
        ids = {pair: row.pair_id for pair, row in zip(unique, found, strict=True) if row is not None}
        new = [pair for pair in unique if pair not in ids]
        if new:
            records = [self._render_pair(env, a, b) for a, b in new]
            store.add_pairs(self.run_name, store.last_session(self.run_name) + 1, records)
            ids.update({pair: record.pair_id for pair, record in zip(new, records, strict=True)})
        answers = self._wait([ids[pair] for pair in unique])
        by_pair = dict(zip(unique, answers, strict=True))
        return np.array([by_pair[pair] for pair in pairs], dtype=np.float32)

    def _render_pair(self, env: Any, start0: int, start1: int) -> NewPair:
        if self._renderer is None:
            self._renderer = ClipRenderer(env.simulator, self.config.clips)
        pair_id = new_pair_id()
        clips = []
        for side, start in enumerate((start0, start1)):
            name = f"{pair_id}-{side}{self.config.clips.suffix}"
            self._renderer.write_clip(env.segment_physics(start), self.store.clip_file(name))
            clips.append(name)
        segment0, segment1 = env.segment(start0), env.segment(start1)
        return NewPair(
            swapped=self._swapped(env.teacher_seed, start0, start1),
            pair_id=pair_id,
            start0=start0,
            start1=start1,
            clip0=clips[0],
            clip1=clips[1],
            observations0=segment0.observations,
            actions0=segment0.actions,
            observations1=segment1.observations,
            actions1=segment1.actions,
        )

    def _swapped(self, teacher_seed: int, start0: int, start1: int) -> bool:
        """Whether the page shows this pair's second segment on the left: a coin keyed on the pair."""
        if not self.config.randomise_sides:
            return False
        coin = np.random.default_rng([teacher_seed, _SIDE_STREAM, start0, start1])
        return bool(coin.random() < 0.5)

    def _wait(self, pair_ids: list[str]) -> list[float]:
        deadline = time.monotonic() + float(self.config.timeout_s)
        announced = False
        while True:
            rows = self.store.labels(pair_ids)
            missing = sum(not row.labelled for row in rows)
            if missing == 0:
                return [row.label for row in rows]
            if time.monotonic() >= deadline:
                raise HumanFeedbackTimeout(
                    f"{missing} of {len(rows)} pairs of run {self.run_name!r} are still unlabelled after "
                    f"{self.config.timeout_s:g} s. Label them with 'pbrl-label serve --dir "
                    f"{self.store.directory}', or give a longer human={{'timeout_s': ...}}. Nothing was "
                    "charged; asking the same pairs again takes the labels given meanwhile."
                )
            if self.config.announce and not announced:
                print(
                    f"[pbrl_envs] run {self.run_name!r} waits for {missing} labels: "
                    f"pbrl-label serve --dir {self.store.directory}",
                    file=sys.stderr,
                    flush=True,
                )
                announced = True
            time.sleep(min(float(self.config.poll_s), max(0.0, deadline - time.monotonic())))

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

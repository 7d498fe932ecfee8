"""The bounded record of an env's transitions that segments are cut from."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pbrl_envs.state import saved_array, saved_field, saved_int


@dataclass(frozen=True)
class Segment:
    """``H`` consecutive transitions of one episode, named by their step ids.

    Example:
        >>> import gymnasium as gym, pbrl_envs
        >>> env = gym.make("PbRL/Cartpole-swingup-oracle-v0")
        >>> _ = env.reset(seed=0)
        >>> for _ in range(60):
        ...     _ = env.step(env.action_space.sample())
        >>> segment = env.unwrapped.segment(5)
        >>> segment.observations.shape, segment.actions.shape, segment.step_ids[:3].tolist()
        ((50, 5), (50, 1), [5, 6, 7])
    """

    observations: np.ndarray
    """float32 ``(H, obs_dim)``: the observation each action was taken in."""
    actions: np.ndarray
    """float32 ``(H, act_dim)``."""
    step_ids: np.ndarray
    """int64 ``(H,)``: ``start, start + 1, ..., start + H - 1``."""


class History:
    """A ring buffer of the last ``capacity`` transitions, addressed by step id.

    Step ids count up from 0 over the env's run; the transition with id ``i`` lives in slot
    ``i % capacity`` until ``capacity`` newer ones overwrite it. Memory is fixed at construction:
    ``capacity * (obs_dim + act_dim + 3) * ~4`` bytes, plus ``capacity * physics_dim * 8`` when physics
    states are recorded (to render segments for people).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, physics_dim: int = 0) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"history_capacity must be a positive int, got {capacity!r}")
        self.capacity = int(capacity)
        self.observations = np.zeros((self.capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((self.capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros(self.capacity, dtype=np.float64)
        self.episodes = np.zeros(self.capacity, dtype=np.int64)
        self.physics: np.ndarray | None = (
            np.zeros((self.capacity, physics_dim), dtype=np.float64) if physics_dim else None
        )
        """float64 ``(capacity, physics_dim)``: the physics state each action was taken in, or ``None``."""
        self.num_steps = 0
        """Transitions recorded so far; the next step id."""
        self._endings: dict[int, tuple[np.ndarray, bool]] = {}
        """Per ended episode still held, in order: the observation its last step led to, and whether it
        terminated (else it was truncated). What a dataset of the held transitions needs to close them."""

    def restart(self) -> None:
        """Forget every transition: a new run starts at step id 0."""
        self.num_steps = 0
        self._endings = {}

    def end_episode(self, episode: int, observation: np.ndarray, terminated: bool) -> None:
        """Note how ``episode`` (whose last step was just appended) ended; forget episodes no longer held."""
        self._endings[int(episode)] = (np.array(observation, dtype=np.float32), bool(terminated))
        oldest = int(self.episodes[self.oldest_id % self.capacity])
        while self._endings and next(iter(self._endings)) < oldest:
            del self._endings[next(iter(self._endings))]

    def ending(self, episode: int) -> tuple[np.ndarray, bool] | None:
        """(final observation, terminated) of an ended episode that is still held, else ``None``."""
        return self._endings.get(int(episode))

    def empty_like(self) -> History:
        """An empty history of the same capacity and shapes."""
        physics_dim = 0 if self.physics is None else self.physics.shape[1]
        return History(self.capacity, self.observations.shape[1], self.actions.shape[1], physics_dim)

    @property
    def oldest_id(self) -> int:
        """The oldest step id still held."""
        return max(0, self.num_steps - self.capacity)

    def append(
        self,
        observation: np.ndarray,
        action: np.ndarray,
        reward: float,
        episode: int,
        physics: np.ndarray | None = None,
    ) -> int:
        """Record one transition (with its physics state, when they are recorded) and return its step id."""
        step_id = self.num_steps
        slot = step_id % self.capacity
        if self.physics is not None:
            self.physics[slot] = physics
        self.observations[slot] = observation
        self.actions[slot] = action
        self.rewards[slot] = reward
        self.episodes[slot] = episode
        self.num_steps = step_id + 1
        return step_id

    def check_starts(self, starts: np.ndarray, length: int, name: str) -> None:
        """Raise ``ValueError`` unless every start begins a held ``length``-step segment of one episode."""
        if starts.size == 0:
            return
        not_taken = starts > self.num_steps - length  # not ``starts + length``: that can overflow
        if not_taken.any():
            bad = int(starts[not_taken][0])
            raise ValueError(
                f"{name} contains {bad}: the segment {bad}..{bad + length - 1} has not been taken yet "
                f"(step ids so far: 0..{self.num_steps - 1})"
            )
        evicted = starts < self.oldest_id
        if evicted.any():
            bad = int(starts[evicted][0])
            raise ValueError(
                f"{name} contains {bad}, which is older than the history holds: ids below {self.oldest_id} "
                f"were evicted (history_capacity={self.capacity}); query segments from recent steps"
            )
        first = self.episodes[starts % self.capacity]
        last = self.episodes[(starts + length - 1) % self.capacity]
        crossing = first != last
        if crossing.any():
            bad = int(starts[crossing][0])
            raise ValueError(
                f"{name} contains {bad}: the segment {bad}..{bad + length - 1} crosses an episode boundary "
                f"(segments must lie inside one episode)"
            )

    def segment_starts(self, length: int) -> np.ndarray:
        """int64, ascending: every held start of a ``length``-step segment that lies inside one episode."""
        starts = np.arange(self.oldest_id, self.num_steps - length + 1, dtype=np.int64)
        first = self.episodes[starts % self.capacity]
        last = self.episodes[(starts + length - 1) % self.capacity]
        return starts[first == last]

    def slots(self, starts: np.ndarray, length: int) -> np.ndarray:
        """Buffer slots ``(N, length)`` of the segments starting at ``starts``."""
        return (starts[:, None] + np.arange(length)) % self.capacity

    def segment(self, start: int, length: int) -> Segment:
        """The segment of ``length`` steps starting at ``start`` (already checked)."""
        slots = self.slots(np.array([start]), length)[0]
        return Segment(
            observations=self.observations[slots].copy(),
            actions=self.actions[slots].copy(),
            step_ids=np.arange(start, start + length, dtype=np.int64),
        )

    def state_dict(self) -> dict[str, np.ndarray]:
        """The held transitions in id order, the step count, and how the held episodes that ended ended."""
        ids = np.arange(self.oldest_id, self.num_steps)
        slots = ids % self.capacity
        state = {
            "num_steps": np.asarray(self.num_steps),
            "observations": self.observations[slots],
            "actions": self.actions[slots],
            "rewards": self.rewards[slots],
            "episodes": self.episodes[slots],
        }
        if self.physics is not None:
            state["physics"] = self.physics[slots]
        ended = list(self._endings.items())
        state["ended_episodes"] = np.array([e for e, _ in ended], dtype=np.int64)
        state["final_observations"] = np.array(
            [obs for _, (obs, _) in ended], dtype=np.float32
        ).reshape(len(ended), self.observations.shape[1])
        state["terminated"] = np.array([t for _, (_, t) in ended], dtype=bool)
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved (into a history of any capacity that holds it).

        Every field is checked before anything is written, so a refused state leaves this history as it was.

        Raises:
            ValueError: A missing or inconsistent field, named as in the state file (``history/...``).
        """
        num_steps = saved_int(saved_field(state, "num_steps", "history/"), "history/num_steps", low=0)
        names = ["observations", "actions", "rewards", "episodes"]
        if self.physics is not None:
            if "physics" not in state:
                raise ValueError("the saved state has no physics states, which this env records for clips")
            names.append("physics")
        arrays = {}
        for name in names:
            mine = getattr(self, name)
            value = np.asarray(saved_field(state, name, "history/"))
            if value.ndim == mine.ndim and value.shape[1:] != mine.shape[1:]:
                what = "physics states" if name == "physics" else name
                raise ValueError(
                    f"saved {what} have shape {value.shape[1:]}, this env's are {mine.shape[1:]}"
                )
            kind = "i" if name == "episodes" else "f"
            arrays[name] = saved_array(value, f"history/{name}", kind, mine.shape[1:])
        lengths = {name: len(array) for name, array in arrays.items()}
        held = lengths["rewards"]
        if len(set(lengths.values())) > 1:
            raise ValueError(f"saved state fields history/* hold different numbers of steps: {lengths}")
        if held > num_steps or (num_steps and not held):
            raise ValueError(
                f"saved state field 'history/num_steps' is {num_steps}, but the history holds {held} steps "
                f"(at least 1 and at most num_steps when num_steps > 0)"
            )
        if held < min(num_steps, self.capacity):
            # A history holds every step until it is full, so fewer steps than num_steps mean a saved history
            # of exactly that capacity; a larger one here would claim the ids before them, never recorded.
            raise ValueError(
                f"saved state field 'history/num_steps' is {num_steps}, but the history holds only {held} "
                f"steps: a history holds every step until it is full, so this is one of history_capacity="
                f"{held}, and this env's is {self.capacity} (make the env with history_capacity <= {held})"
            )
        episodes = arrays["episodes"]
        if held and (episodes[0] < 0 or (np.diff(episodes) < 0).any()):
            raise ValueError("saved state field 'history/episodes' must be non-negative and non-decreasing")
        keep = min(held, self.capacity)
        slots = np.arange(num_steps - keep, num_steps) % self.capacity
        for name, array in arrays.items():
            getattr(self, name)[slots] = array[held - keep :]
        self.num_steps = num_steps
        # State files written before episode endings were kept have none: their episodes stay open.
        ended = np.asarray(state.get("ended_episodes", np.zeros(0, np.int64))).tolist()
        finals = state.get("final_observations", np.zeros((0, self.observations.shape[1]), np.float32))
        terminated = np.asarray(state.get("terminated", np.zeros(0, bool))).tolist()
        self._endings = {
            int(e): (np.array(obs, dtype=np.float32), bool(t))
            for e, obs, t in zip(ended, finals, terminated, strict=True)
        }

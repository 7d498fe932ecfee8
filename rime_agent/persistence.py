"""Checkpoints (everything a killed run needs to continue) and the saved-agent file of ``RIME.save``.

The functions are handed the agent (:class:`rime_agent.RIME`, which imports this module; nothing here
imports the agent): :class:`Checkpointed` names the attributes a checkpoint reads and writes.

A checkpoint folder holds ``meta.json`` (its step, sessions and labels), ``state.pt`` (networks,
optimisers, discriminator, counters, RNG states; tensors and plain values only, so it loads with
``weights_only=True``), ``buffer.npz`` (the replay buffer), ``preferences.npz`` (the labelled pairs) and
``env.npz``/``eval_env.npz``, written by the envs' own :meth:`pbrl_envs.PbRLEnv.save_state`, and the
files of any wrapper of the training env that keeps run state (:func:`pbrl_envs.save_env_state`: the
benchmark runner's evaluation schedule, so that a killed cell continues). Restoring
the env's state, then resetting it without a seed, continues its run: step ids carry on and no query is
charged twice.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np
import torch

from pbrl_envs import load_env_state, save_env_state
from rime_agent.config import RIMEConfig
from rime_agent.run_dir import RunDir
from rime_agent.sac import load_sac_state, sac_state

if TYPE_CHECKING:
    from stable_baselines3 import SAC

    from pbrl_envs import Evaluator, PbRLEnv
    from rime_agent.baselines.surf import SURF
    from rime_agent.buffer import PbRLReplayBuffer
    from rime_agent.intrinsic import StateEntropyReward
    from rime_agent.preferences import PreferenceDataset
    from rime_agent.reward_model import RewardEnsemble
    from rime_agent.reward_training import RewardTrainer
    from rime_agent.timing import Timers
    from rime_agent.warm_start import WarmStart

_COUNTERS = (
    "step",
    "episode",
    "sessions",
    "feedback_asked",
    "next_session",
    "next_checkpoint",
    "env_started",
)


class Checkpointed(Protocol):
    """What of the agent (:class:`rime_agent.RIME`) a checkpoint and the saved-agent file hold."""

    env_id: str
    env_kwargs: dict[str, Any]
    seed: int
    config: RIMEConfig
    step: int
    episode: int
    sessions: int
    feedback_asked: int
    next_session: int
    next_checkpoint: int
    env_started: bool
    obs: np.ndarray | None
    pbrl: PbRLEnv
    model: SAC
    buffer: PbRLReplayBuffer
    reward_model: RewardEnsemble
    trainer: RewardTrainer
    intrinsic: StateEntropyReward
    warm_start: WarmStart
    data: PreferenceDataset
    surf: SURF | None
    action_rng: np.random.Generator
    query_rng: np.random.Generator
    critic_gen: torch.Generator
    timers: Timers
    evaluator: Evaluator | None
    last_training: tuple[np.ndarray, np.ndarray] | None

    def build_evaluator(self) -> Evaluator:
        """The evaluator and its env, made on first use."""
        ...

    def set_phase(self) -> None:
        """The replay buffer's reward hooks for the current phase."""
        ...


AgentT = TypeVar("AgentT", bound=Checkpointed)


def _rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def _set_rng_state(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


def _tensors(arrays: tuple[np.ndarray, ...]) -> list[torch.Tensor]:
    return [torch.from_numpy(a) for a in arrays]


def agent_state(agent: Checkpointed) -> dict[str, Any]:
    """Everything of ``agent`` that changes during training, except the buffer, labels and envs."""
    return {
        "counters": {name: int(getattr(agent, name)) for name in _COUNTERS},
        "mid_episode": agent.obs is not None,
        "sac": sac_state(agent.model),
        "trainer": agent.trainer.state_dict(),
        "intrinsic": agent.intrinsic.state_dict(),
        "warm_start": agent.warm_start.state_dict(),
        "action_rng": _rng_state(agent.action_rng),
        "query_rng": _rng_state(agent.query_rng),
        "critic_gen": agent.critic_gen.get_state(),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "timers": agent.timers.state_dict(),
        "eval_started": agent.evaluator is not None and agent.evaluator.started,
        "last_training": None if agent.last_training is None else _tensors(agent.last_training),
        "unlabelled": None if agent.surf is None else agent.surf.pool.state_dict(),
    }


def save_checkpoint(agent: Checkpointed, run: RunDir) -> None:
    """Write a checkpoint of ``agent`` into ``run`` (atomically: a kill leaves the previous one)."""

    def write(folder: Path) -> None:
        meta = {"step": agent.step, "sessions": agent.sessions, "feedback_used": agent.pbrl.feedback_used}
        (folder / "meta.json").write_text(json.dumps(meta) + "\n")
        torch.save(agent_state(agent), folder / "state.pt")
        np.savez(folder / "buffer.npz", **agent.buffer.state_dict())
        np.savez(folder / "preferences.npz", **agent.data.state_dict())
        save_env_state(agent.env, folder)  # env.npz, and any stateful wrapper's (the runner's evaluation)
        if agent.evaluator is not None:
            agent.evaluator.env.unwrapped.save_state(str(folder / "eval_env.npz"))

    run.save_checkpoint(write)


def load_checkpoint(agent: Checkpointed, folder: Path) -> None:
    """Restore ``agent`` (freshly built from the run's config) from a checkpoint folder.

    Raises:
        ValueError: A file of the checkpoint is missing or damaged; the one-line message names it.
    """
    with _reading(folder / "state.pt"):
        state = torch.load(folder / "state.pt", weights_only=True)
        for name, value in state["counters"].items():
            setattr(agent, name, bool(value) if name == "env_started" else int(value))
        if state["mid_episode"]:
            agent.episode += 1  # the env resets into a new episode, so the interrupted one is closed here
        load_sac_state(agent.model, state["sac"])
        agent.trainer.load_state_dict(state["trainer"])
        agent.intrinsic.load_state_dict(state["intrinsic"])
        if "warm_start" in state:  # checkpoints from before the official warm start have none
            agent.warm_start.load_state_dict(state["warm_start"])
        _set_rng_state(agent.action_rng, state["action_rng"])
        _set_rng_state(agent.query_rng, state["query_rng"])
        agent.critic_gen.set_state(state["critic_gen"])
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        agent.timers.load_state_dict(state["timers"])
        if state.get("last_training") is not None:
            agent.last_training = tuple(m.numpy() for m in state["last_training"])  # type: ignore[assignment]
        if agent.surf is not None:
            agent.surf.pool.load_state_dict(state["unlabelled"])
    with _reading(folder / "buffer.npz"), np.load(folder / "buffer.npz") as data:
        agent.buffer.load_state_dict(dict(data))
    with _reading(folder / "preferences.npz"), np.load(folder / "preferences.npz") as data:
        agent.data.load_state_dict(dict(data))
    with _reading(folder / "env.npz"):  # the PbRLEnv's file of save_env_state
        load_env_state(agent.env, folder)
    agent.obs = None  # the next step resets the env without a seed, continuing its run
    if (folder / "eval_env.npz").exists():
        evaluator = agent.build_evaluator()
        with _reading(folder / "eval_env.npz"):
            evaluator.env.unwrapped.load_state(str(folder / "eval_env.npz"))
        evaluator.started = bool(state["eval_started"])
    agent.set_phase()


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn a missing ``path``, or any failure to read or apply it, into a one-line ``ValueError`` naming it.

    torch and numpy raise many kinds of error for a truncated file (``RuntimeError``, ``EOFError``,
    ``BadZipFile``, ``UnpicklingError``, ``KeyError`` for a missing entry): all of them mean the same here.
    """
    if not path.is_file():
        raise ValueError(f"checkpoint file {path} is missing: the checkpoint is incomplete")
    try:
        yield
    except Exception as error:  # noqa: BLE001  (see above; the file is named, the cause kept in one line)
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        if str(path.parent) in message:  # it names the file already (this one, or a wrapper's beside it)
            raise ValueError(message) from None
        raise ValueError(f"checkpoint file {path} is damaged ({type(error).__name__}: {message})") from None


def save_model_file(agent: Checkpointed, path: Path) -> None:
    """Write the trained agent (config, SAC, reward model) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "env_id": agent.env_id,
            "env_kwargs": json.dumps(agent.env_kwargs),
            "seed": agent.seed,
            "config": json.dumps(agent.config.to_dict()),
            "sac": sac_state(agent.model),
            "reward_model": agent.reward_model.state_dict(),
        },
        path,
    )


def load_model_file(cls: Callable[..., AgentT], path: Path, env: str | gym.Env | None = None) -> AgentT:
    """The agent saved by :func:`save_model_file`, built by ``cls`` (the agent class)."""
    data = torch.load(path, weights_only=True)
    config = RIMEConfig.from_dict(json.loads(data["config"]))
    kwargs = json.loads(data["env_kwargs"]) if env is None else {}
    agent = cls(env if env is not None else data["env_id"], config, seed=data["seed"], env_kwargs=kwargs)
    load_sac_state(agent.model, data["sac"])
    agent.reward_model.load_state_dict(data["reward_model"])
    return agent

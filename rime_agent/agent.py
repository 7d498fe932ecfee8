"""``RIME``: the PEBBLE pipeline with RIME's warm start and denoising discriminator, on SB3's SAC.

The loop of :meth:`RIME.learn`, one env step at a time::

    collect a step (random during the seed steps, then the policy)
    at the end of pre-training: reward from r_hat from now on; PEBBLE resets the critic
    every feedback.every steps while budget lasts: a feedback session
        draw candidate segment pairs from recent episodes -> select -> query the env (step ids)
        -> train the reward ensemble (discriminator: trust / flip; SURF: crops + pseudo-labels)
        -> relabel the replay buffer (RUNE: r_hat's mean and ensemble std)
    online: RUNE's bonus weight beta_t; every mrn.every steps MRN's bi-level reward update + relabel
    after the seed steps: one SAC gradient step
        (pre-training: on the k-NN entropy reward; RIME also warm-starts r_hat on it)
    evaluate / log / checkpoint (at episode ends) on schedule

The feedback session is :mod:`rime_agent.feedback_session`'s, RUNE's and MRN's steps are
:mod:`rime_agent.online_baselines`', and the schedule and the run's files :mod:`rime_agent.run_schedule`'s
(with the checkpoints of :mod:`rime_agent.persistence`): each is handed the agent and never imports it.

Example:
    >>> from rime_agent import RIME, RIMEConfig
    >>> cfg = RIMEConfig.preset("smoke").override({"run.progress_bar": False, "run.total_steps": 600,
    ...     "run.eval_every": 0, "feedback.every": 100, "feedback.total": 20, "run.tensorboard": False})
    >>> import tempfile
    >>> agent = RIME("PbRL/Reacher-mistake0.3-v0", cfg, seed=0, run_dir=tempfile.mkdtemp()).learn()
    >>> agent.step, agent.feedback_asked, agent.predict(agent.env.observation_space.sample()).shape
    (600, 20, (2,))
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.utils import get_device
from tqdm.auto import tqdm

from pbrl_envs import Evaluator, PbRLEnv, Protocol, TeacherConfig, bar_wanted
from rime_agent.baselines.surf import SURF, UnlabelledPairs
from rime_agent.config import RIMEConfig
from rime_agent.feedback_session import run_session
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.online_baselines import baseline_steps, mrn_update
from rime_agent.persistence import load_checkpoint, load_model_file, save_model_file
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.reward_training import build_reward_learner
from rime_agent.run_dir import RunDir, latest_checkpoint, set_aside_outputs
from rime_agent.run_schedule import diagnostics, finish, on_schedule, open_run
from rime_agent.sac import act, make_sac, reset_critic
from rime_agent.timing import Timers
from rime_agent.warm_start import WarmStart


def _remake_kwargs(env: gym.Env) -> dict[str, Any]:
    """JSON-ready ``gym.make`` keyword arguments that rebuild ``env`` from its id (for eval and resume)."""
    kwargs = dict(env.spec.kwargs) if env.spec is not None else {}
    kwargs.pop("task", None)
    if isinstance(kwargs.get("teacher"), TeacherConfig):
        kwargs["teacher"] = kwargs["teacher"].name
    if isinstance(kwargs.get("protocol"), Protocol):
        kwargs["protocol"] = dataclasses.asdict(kwargs["protocol"])
    if dataclasses.is_dataclass(kwargs.get("human")):
        kwargs["human"] = dataclasses.asdict(kwargs["human"])
    human = getattr(env.unwrapped, "human", None)
    if human is not None:  # a drawn run name must survive a resume before the first checkpoint
        kwargs["human"] = {**dict(kwargs.get("human") or {}), "run_name": human.run_name}
    return kwargs


def _seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return int(seed)


class RIME:
    """The reference RIME agent (and, by its switches, PEBBLE, the ablations and the robust baselines).

    Args:
        env: A ``PbRL/...`` env id, or an env made from one.
        config: The run's config (default: the ``cpu`` preset); ``None`` fields are resolved from the env.
        seed: The run's seed; every random stream (SB3, replay sampling, queries, reward model, envs) is
            derived from it, and seed 0 stays 0.
        run_dir: Where :meth:`learn` writes (default: a new folder under ``config.run.root``).
        env_kwargs: Keyword arguments of ``gym.make`` when ``env`` is an id (e.g. ``segment_length``).
    """

    def __init__(
        self,
        env: str | gym.Env,
        config: RIMEConfig | None = None,
        seed: int = 0,
        run_dir: str | Path | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.seed = _seed(seed)
        self.env = gym.make(env, **(env_kwargs or {})) if isinstance(env, str) else env
        if not isinstance(self.env.unwrapped, PbRLEnv):
            raise ValueError(f"RIME needs a PbRL/... env, got {type(self.env.unwrapped).__name__}")
        self.pbrl: PbRLEnv = self.env.unwrapped
        self.env_id = self.env.spec.id if self.env.spec is not None else str(env)
        self.env_kwargs = _remake_kwargs(self.env)
        base = config if config is not None else RIMEConfig.preset("cpu")
        self.config = cfg = resolve(base, self.pbrl.task, self.pbrl.protocol, self.pbrl.feedback_left)
        self.run_path = Path(run_dir) if run_dir is not None else None

        streams = np.random.SeedSequence(self.seed).spawn(7)  # the first six as before the seventh
        ints = [int(s.generate_state(1)[0]) for s in streams]
        self.action_rng = np.random.default_rng(streams[0])
        self.query_rng = np.random.default_rng(streams[1])
        self.torch_gen = torch.Generator().manual_seed(ints[2])
        self.critic_gen = torch.Generator().manual_seed(ints[3])
        self.eval_seed = ints[5]

        obs_dim, act_dim = self.env.observation_space.shape[0], self.env.action_space.shape[0]
        self.seed_steps = cfg.pretrain.seed_steps
        self.pretrain_end = cfg.pretrain.seed_steps + cfg.pretrain.unsupervised_steps
        self.device = get_device(cfg.run.device)
        # One thread unless run.threads says otherwise: torch's default (a thread per core) spins OpenMP
        # threads on cores that other runs share, and a run then slows from ~50 to ~1 step/s.
        threads = cfg.run.threads if cfg.run.threads is not None else 1 if self.device.type == "cpu" else None
        if threads is not None:
            torch.set_num_threads(threads)
        self.model = make_sac(
            self.env.observation_space, self.env.action_space, net_arch=cfg.sac.net_arch,
            learning_rate=cfg.sac.learning_rate, batch_size=cfg.sac.batch_size,
            buffer_size=cfg.sac.buffer_size or cfg.run.total_steps, learning_starts=cfg.pretrain.seed_steps,
            seed=self.seed, buffer_seed=ints[4], gamma=cfg.sac.gamma, tau=cfg.sac.tau,
            init_temperature=cfg.sac.init_temperature, device=self.device,
        )  # fmt: skip
        self.buffer = self.model.replay_buffer
        self.buffer.label_chunk = cfg.reward.relabel_chunk
        margin = cfg.surf.margin if cfg.surf.enabled else 0
        self.window = (margin, self.pbrl.segment_length + 2 * margin)
        """Steps stored before each queried segment, and per stored segment (SURF keeps a margin)."""
        self.surf = SURF(cfg.surf, UnlabelledPairs(self.buffer, self.window[1])) if cfg.surf.enabled else None
        self.reward_model, self.trainer = build_reward_learner(
            cfg, obs_dim, act_dim, self.torch_gen, self.surf
        )
        self.reward_model.to(self.device)
        self.intrinsic = StateEntropyReward(
            cfg.pretrain.knn_k, cfg.pretrain.knn_chunk, bool(cfg.pretrain.log_distance), cfg.warm_start.delta
        )
        self.warm_start = WarmStart(
            cfg.warm_start, self.trainer, self.intrinsic, self.buffer, np.random.default_rng(streams[6])
        )
        self.data = PreferenceDataset(self.window[1], obs_dim, act_dim)
        self.last_training: tuple[np.ndarray, np.ndarray] | None = None
        """The last session's (trained-on mask, flipped mask) over the labels (MRN's outer loss uses it)."""
        self.timers = Timers()
        self.step = self.episode = self.sessions = self.feedback_asked = 0
        self.next_session, self.next_checkpoint = self.pretrain_end, cfg.run.checkpoint_every
        self.env_started = False
        self.obs: np.ndarray | None = None
        self.recent: dict[str, list[float]] = {"train/episode_return": [], "train/warm_start_loss": []}
        self.warm_batch: tuple[torch.Tensor, ...] | None = None
        self.evaluator: Evaluator | None = None
        self.run: RunDir | None = None
        self.report: Callable[[str], None] | None = None
        """Called with a line per feedback session and per evaluation (``rime-train`` prints them)."""
        self.set_phase()

    # ------------------------------------------------------------------------------------ public
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action for ``obs`` (SB3's ``predict``; deterministic by default)."""
        return self.model.predict(obs, deterministic=deterministic)[0]

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """The members' mean reward ``(N,)`` float32 of transitions ``(N, obs_dim), (N, act_dim)``.

        Actions are the env's, as ``PbRLEnv.segments`` returns them (the agent's own are SB3's [-1, 1]
        scaled ones, so they are scaled here first). The benchmark runner scores it on held-out pairs.
        """
        scaled = self.model.policy.scale_action(np.asarray(act, dtype=np.float32)).astype(np.float32)
        return self.reward_model.predict_rewards(np.asarray(obs, dtype=np.float32), scaled)

    def reward_saturation(self, obs: np.ndarray, act: np.ndarray) -> float:
        """The share of the members' outputs on ``(N, .)`` transitions where tanh's slope is under 0.01.

        That is ``|z| > 3`` for the output's pre-activation ``z``, where a member's gradient is cut a
        hundredfold: an ensemble whose every output is saturated trains at loss ln 2 and learns nothing.
        """
        scaled = self.model.policy.scale_action(np.asarray(act, dtype=np.float32)).astype(np.float32)
        return self.reward_model.saturated_share(np.asarray(obs, dtype=np.float32), scaled)

    def learn(self, total_steps: int | None = None) -> RIME:
        """Train until ``total_steps`` (default: ``config.run.total_steps``) env steps; returns ``self``."""
        total = total_steps if total_steps is not None else self.config.run.total_steps
        run = open_run(self)
        self.wall = (time.time(), self.step)
        show = bar_wanted(self.config.run.progress_bar)
        bar = tqdm(total=total, initial=self.step, disable=not show, desc=self.config.algo, unit="step")
        while self.step < total:
            self._collect()
            if self.step == self.pretrain_end:
                self._end_pretraining()
            if self.step >= self.next_session and self.feedback_asked < self.config.feedback.total:
                self._feedback_session()
            if self.step > self.seed_steps:
                self._update()
            on_schedule(self, run)
            bar.update(1)
        bar.close()
        finish(self, run)
        return self

    def config_dict(self) -> dict[str, Any]:
        """The resolved config, JSON-ready (the benchmark runner records it)."""
        return self.config.to_dict()

    def diagnostics(self) -> dict[str, Any]:
        """What the run measured about itself (the benchmark runner records it).

        ``sessions``: the rows of ``sessions.csv`` (denoising diagnostics), as numbers where they are;
        ``seconds``: where the run's time went (:func:`rime_agent.timing.time_parts`, eval, checkpoints).
        """
        return diagnostics(self)

    def save(self, path: str | Path) -> None:
        """Save the trained agent (config, policy, critics, reward model) to one file for :meth:`load`."""
        save_model_file(self, Path(path))

    @classmethod
    def load(cls, path: str | Path, env: str | gym.Env | None = None) -> RIME:
        """An agent from :meth:`save` (on a fresh env of the saved id unless ``env`` is given)."""
        return load_model_file(cls, Path(path), env)

    @classmethod
    def resume(cls, run_dir: str | Path, restart: bool = False) -> RIME:
        """The agent of a (killed) run, restored from its last checkpoint; call :meth:`learn` to continue.

        Args:
            run_dir: The run's directory.
            restart: Train the run again from step 0 with its saved config instead: what it wrote before
                (logs, TensorBoard, checkpoints) is moved to ``run_dir/restart-N/``.

        Raises:
            ValueError: ``run_dir`` has no complete checkpoint (unless ``restart``), or a file of the
                checkpoint is missing or damaged (the message names it).
        """
        run_dir = Path(run_dir)
        folder = latest_checkpoint(run_dir)
        if restart:
            set_aside_outputs(run_dir)
            folder = None
        elif folder is None:
            raise ValueError(
                f"{run_dir} has no complete checkpoint to resume from (it was stopped before its first); "
                "restart it from step 0 with --restart (RIME.resume(..., restart=True)), which keeps its old "
                "logs in restart-N/"
            )
        meta = RunDir(run_dir, tensorboard=False).read_json("config.json")
        config = RIMEConfig.from_dict(meta["config"])
        agent = cls(meta["env_id"], config, seed=meta["seed"], run_dir=run_dir, env_kwargs=meta["env_kwargs"])
        if folder is not None:
            load_checkpoint(agent, folder)
        return agent

    def resume_from_checkpoint(self) -> int | None:
        """Continue this agent's run directory from its latest checkpoint, if it holds one; its step.

        For an agent built as the run was (the benchmark runner rebuilds a killed cell's agent this way):
        the run directory's ``config.json`` must name the same env, seed and config, else it is refused.
        ``None`` (and nothing changed) when there is no run directory or no complete checkpoint in it.
        Then call :meth:`learn`, which continues the logs from the checkpoint's step.

        Raises:
            ValueError: The run directory belongs to another run (the message names the field), or a
                file of the checkpoint is missing or damaged (the message names it).
        """
        if self.run_path is None or (folder := latest_checkpoint(self.run_path)) is None:
            return None
        path = self.run_path / "config.json"
        try:
            saved = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise ValueError(f"{path} cannot be read ({type(error).__name__}): not a run directory") from None
        mine = {"env_id": self.env_id, "env_kwargs": self.env_kwargs, "seed": self.seed}
        mine["config"] = self.config.to_dict()
        for key, value in json.loads(json.dumps(mine, default=list)).items():
            if not isinstance(saved, dict) or saved.get(key) != value:
                raise ValueError(f"{path} is another run's (its {key} differs from this agent's)")
        load_checkpoint(self, folder)
        return self.step

    # ------------------------------------------------------------------------------------- steps
    def _collect(self) -> None:
        if self.obs is None:
            self.obs, _ = self.env.reset(seed=None if self.env_started else self.seed)
            self.env_started = True
        if self.step < self.seed_steps:
            scaled = self.action_rng.uniform(-1.0, 1.0, self.env.action_space.shape).astype(np.float32)
        else:
            scaled = act(self.model, self.obs)
        with self.timers("env"):
            next_obs, _, terminated, truncated, info = self.env.step(self.model.policy.unscale_action(scaled))
        self.buffer.add_step(
            self.obs, next_obs, scaled, terminated or truncated, truncated and not terminated,
            info["step_id"], self.episode,
        )  # fmt: skip
        self.step += 1
        if terminated or truncated:
            self.recent["train/episode_return"].append(float(info["true_episode"]["r"]))  # logged only
            self.episode += 1
            self.obs = None
        else:
            self.obs = next_obs

    def set_phase(self) -> None:
        """Reward hooks for the current phase: k-NN entropy while pre-training, r_hat afterwards."""
        if self.step < self.pretrain_end:
            self.buffer.sample_reward, self.buffer.labeller = self._intrinsic_reward, None
        else:
            self.buffer.sample_reward, self.buffer.labeller = None, self._label

    def _intrinsic_reward(
        self, obs: torch.Tensor, actions: torch.Tensor, stored: torch.Tensor
    ) -> torch.Tensor:
        with self.timers("knn"):
            reward = self.intrinsic(obs, stored)
        self.warm_batch = (obs, actions, reward)
        return reward

    def _label(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        with self.timers("label"):
            if self.config.rune.enabled:
                return self.reward_model.predict_mean_std(obs, actions, self.config.reward.relabel_chunk)
            return self.reward_model.predict_rewards(obs, actions, self.config.reward.relabel_chunk)

    def _end_pretraining(self) -> None:
        self.set_phase()
        if self.config.warm_start.reset_critic:
            reset_critic(self.model, self.critic_gen)
        with self.timers("relabel"):
            self.buffer.relabel()

    def _update(self) -> None:
        if self.step > self.pretrain_end:
            baseline_steps(self)
        # The step that ends pre-training takes the official update_after_reset's steps (after session 1).
        steps = self.config.pretrain.updates_after_pretraining if self.step == self.pretrain_end else 1
        with self.timers("sac_update"):
            self.model.train(gradient_steps=steps, batch_size=self.config.sac.batch_size)
        if self.step <= self.pretrain_end and self.config.warm_start.enabled and self.warm_batch is not None:
            with self.timers("warm_start"):
                loss = self.warm_start.step(*self.warm_batch)
            self.recent["train/warm_start_loss"].append(loss)
        self.warm_batch = None

    def _bilevel_update(self) -> float:
        """MRN's bi-level update now (:func:`rime_agent.online_baselines.mrn_update`)."""
        return mrn_update(self)

    # ----------------------------------------------------------------------------- feedback
    def _feedback_session(self) -> None:
        """A feedback session (:func:`rime_agent.feedback_session.run_session`); a method: tests wrap it."""
        run_session(self)

    # ---------------------------------------------------------------------------- evaluation
    def evaluate(self, episodes: int | None = None) -> float:
        """The protocol's metric over ``episodes`` deterministic episodes on the separate evaluation env."""
        evaluator = self.build_evaluator()
        with self.timers("eval"):
            return evaluator.evaluate(
                self.predict, self.config.run.eval_episodes if episodes is None else episodes
            )

    def build_evaluator(self) -> Evaluator:
        """The evaluator and its own env (same id, ``feedback_budget=0``), made on first use."""
        if self.evaluator is None:
            eval_env = gym.make(self.env_id, **{**self.env_kwargs, "feedback_budget": 0})
            self.evaluator = Evaluator(eval_env, self.pbrl.protocol.metric, self.eval_seed)
        return self.evaluator

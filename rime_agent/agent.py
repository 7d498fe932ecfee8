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
import datetime
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.utils import get_device
from tqdm.auto import tqdm

from pbrl_envs import Evaluator, PbRLEnv, Protocol, TeacherConfig
from pbrl_envs.progress import bar_wanted
from rime_agent.baselines import mrn, rune
from rime_agent.baselines.surf import SURF, UnlabelledPairs
from rime_agent.config import RIMEConfig
from rime_agent.denoise import training_labels
from rime_agent.diagnostics import session_diagnostics
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.persistence import load_checkpoint, load_model_file, save_checkpoint, save_model_file
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.progress import evaluation_line, session_line
from rime_agent.queries import choose, draw_pairs, segment_starts
from rime_agent.reward_training import build_reward_learner
from rime_agent.run_dir import RunDir, latest_checkpoint, set_aside_outputs
from rime_agent.sac import act, make_sac, reset_critic
from rime_agent.timing import Timers, time_parts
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
        run = self._open_run()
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
            self._on_schedule(run)
            bar.update(1)
        bar.close()
        self._finish(run)
        return self

    def config_dict(self) -> dict[str, Any]:
        """The resolved config, JSON-ready (the benchmark runner records it)."""
        return self.config.to_dict()

    def diagnostics(self) -> dict[str, Any]:
        """What the run measured about itself (the benchmark runner records it).

        ``sessions``: the rows of ``sessions.csv`` (denoising diagnostics), as numbers where they are;
        ``seconds``: where the run's time went (:func:`rime_agent.timing.time_parts`, eval, checkpoints).
        """
        rows = self.run.sessions.rows() if self.run is not None else []
        sessions = [{k: _number(v) for k, v in row.items()} for row in rows]
        return {"sessions": sessions, "seconds": _seconds(self.timers.state_dict())}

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
            self._baseline_steps()
        # The step that ends pre-training takes the official update_after_reset's steps (after session 1).
        steps = self.config.pretrain.updates_after_pretraining if self.step == self.pretrain_end else 1
        with self.timers("sac_update"):
            self.model.train(gradient_steps=steps, batch_size=self.config.sac.batch_size)
        if self.step <= self.pretrain_end and self.config.warm_start.enabled and self.warm_batch is not None:
            with self.timers("warm_start"):
                loss = self.warm_start.step(*self.warm_batch)
            self.recent["train/warm_start_loss"].append(loss)
        self.warm_batch = None

    def _baseline_steps(self) -> None:
        """RUNE's bonus weight for this step, and MRN's bi-level update when one is due."""
        cfg = self.config
        if cfg.rune.enabled:
            self.buffer.bonus_weight = rune.bonus_weight(self.step, cfg.rune.beta_init, cfg.rune.decay)
        asking = self.feedback_asked < cfg.feedback.total or not cfg.mrn.while_feedback
        if cfg.mrn.enabled and self.step % cfg.mrn.every == 0 and len(self.data) and asking:
            with self.timers("mrn"):
                self.recent.setdefault("train/mrn_outer_loss", []).append(self._bilevel_update())
            with self.timers("relabel"):
                self.buffer.relabel()

    def _bilevel_update(self) -> float:
        """MRN's update on the newest labelled pairs (with the discriminator: its trusted, flipped labels)."""
        newest = np.arange(max(0, len(self.data) - self.config.mrn.outer_batch), len(self.data))
        labels = torch.as_tensor(self.data.labels[newest])
        if self.last_training is not None and self.trainer.discriminator.active:
            used, flipped = (torch.as_tensor(mask[newest]) for mask in self.last_training)
            newest, labels = newest[used.numpy()], training_labels(labels, flipped)[used]
        if len(newest) == 0:
            return math.nan
        first = tuple(torch.as_tensor(a[newest, 0], device=self.device) for a in self.data.pairs)
        return mrn.bilevel_update(
            self.model, self.reward_model, self.trainer.optimizer,
            self.buffer.sample(self.config.sac.batch_size), first,  # type: ignore[arg-type]
            labels.to(self.device), self.config.mrn.outer_weight,
        )  # fmt: skip

    # ----------------------------------------------------------------------------- feedback
    def _feedback_session(self) -> None:
        cfg = self.config.feedback
        self.next_session = self.step + cfg.every
        count = min(cfg.per_session, cfg.total - self.feedback_asked, self.pbrl.feedback_left)
        with self.timers("queries"):
            rows, step_ids, episodes = self.buffer.chronological()
            margin, length = self.window
            starts = segment_starts(step_ids, episodes, length, self.pbrl.oldest_step_id, cfg.recent_episodes)
            sampling = "uniform" if self.sessions == 0 and cfg.first_session_uniform else cfg.sampling
            factor = 1 if sampling == "uniform" else cfg.candidate_factor
            p0, p1 = draw_pairs(starts, count * factor, self.query_rng)
            if len(p0) == 0:
                return
            segments = self._segments(rows, p0) + self._segments(rows, p1)
            logits = None if sampling == "uniform" else self.reward_model.pair_logits(segments)
            pick = choose(sampling, logits, min(count, len(p0))).numpy()  # draw_pairs drops repeats
            feedback = self.pbrl.query(step_ids[p0[pick] + margin], step_ids[p1[pick] + margin])
            if self.surf is not None:
                unlabelled = count * self.config.surf.unlabelled_ratio
                self.surf.pool.add(*draw_pairs(starts, unlabelled, self.query_rng))
        self.feedback_asked += len(feedback)
        self.data.add(*(s[pick] for s in segments), feedback.labels, feedback.query_ids, feedback.starts0,
                      feedback.starts1)  # fmt: skip
        with self.timers("reward_training") as reward_seconds:
            stats = self.trainer.train_session(self.data)
        self.last_training = (stats.used, stats.flipped)
        with self.timers("relabel") as relabel_seconds:
            self.buffer.relabel()
        self.sessions += 1
        probs = torch.sigmoid(self.reward_model.pair_logits(self.data.pairs)).mean(dim=0).numpy()
        row = {
            "session": self.sessions, "step": self.step, "asked": len(feedback), "sampling": sampling,
            "skipped": int(np.isnan(feedback.labels).sum()), "labels": len(self.data), "epochs": stats.epochs,
            "loss": stats.loss, "adt_drop": stats.drop, **self._spread(),
            **session_diagnostics(self.pbrl, self.data, stats, probs), **self._baseline_diagnostics(),
            **({"member_resets": stats.member_resets} if self.config.reward.reset_dead_members else {}),
            "reward_seconds": reward_seconds(), "relabel_seconds": relabel_seconds(),
        }  # fmt: skip
        if self.run is not None:
            self.run.sessions.append(row)
            self.run.scalars("session", self.step, row)
            for epoch in stats.trajectory:
                self.run.epochs.append(
                    {"session": self.sessions, "step": self.step, **dataclasses.asdict(epoch)}
                )
        if self.report is not None:
            self.report(session_line(row))

    def _spread(self) -> dict[str, float]:
        """The discriminator's KL spread statistic: ``s_kl`` (paper) or ``kl_var`` (official)."""
        disc = self.trainer.discriminator
        if not disc.active:
            return {}
        return {"kl_var": disc.stats.var} if disc.semantics == "official" else {"s_kl": disc.s_kl}

    def _baseline_diagnostics(self) -> dict[str, Any]:
        """SURF's confident fraction, RUNE's bonus weight (columns only for the baselines that are on)."""
        row: dict[str, Any] = {}
        if self.surf is not None:
            row.update(surf_confident=self.surf.confident, surf_unlabelled=len(self.surf.pool))
        if (cfg := self.config.rune).enabled:
            row["rune_beta"] = rune.bonus_weight(self.step, cfg.beta_init, cfg.decay)
        return row

    def _segments(self, rows: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observations and actions ``(C, L, dim)`` of the stored segments at chronological ``positions``."""
        ring = rows[positions[:, None] + np.arange(self.window[1])]
        return self.buffer.observations[ring, 0], self.buffer.actions[ring, 0]

    # ------------------------------------------------------------------------ schedule and files
    def _on_schedule(self, run: RunDir) -> None:
        cfg = self.config.run
        if cfg.eval_every and self.step % cfg.eval_every == 0:
            self._evaluate(run)
        if self.step % cfg.log_every == 0:
            self._log(run)
        if cfg.checkpoint_every and self.obs is None and self.step >= self.next_checkpoint:
            self.next_checkpoint = self.step + cfg.checkpoint_every
            with self.timers("checkpoint"):
                save_checkpoint(self, run)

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

    def _evaluate(self, run: RunDir) -> None:
        value = self.evaluate()
        run.evaluations.append({"step": self.step, "metric": self.pbrl.protocol.metric, "value": value})
        run.scalars("eval", self.step, {self.pbrl.protocol.metric: value})
        if self.report is not None:
            metric, episodes = self.pbrl.protocol.metric, self.config.run.eval_episodes
            self.report(evaluation_line(self.step, metric, value, episodes))

    def _log(self, run: RunDir) -> None:
        sac = self.model.logger.name_to_value
        phase = (
            "seed"
            if self.step <= self.seed_steps
            else "online"
            if self.step > self.pretrain_end
            else "pretrain"
        )
        losses = ("train/actor_loss", "train/critic_loss", "train/ent_coef")
        row: dict[str, Any] = {
            "step": self.step, "phase": phase, "episodes": self.episode, "labels": len(self.data),
            "feedback_used": self.pbrl.feedback_used,
            "steps_per_second": (self.step - self.wall[1]) / max(time.time() - self.wall[0], 1e-9),
            **{k: float(sac[k]) for k in losses if k in sac},
            **{k: float(np.mean(v)) for k, v in self.recent.items() if v},
        }  # fmt: skip
        self.recent = {k: [] for k in self.recent}
        run.metrics.append(row)
        run.scalars("train", self.step, row)

    def _open_run(self) -> RunDir:
        if self.run is not None:
            return self.run
        if self.run_path is None:
            stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
            name = self.env_id.replace("/", "_")
            self.run_path = Path(self.config.run.root) / f"{name}__{self.config.algo}__s{self.seed}__{stamp}"
        resuming = (self.run_path / "config.json").exists()
        self.run = RunDir(
            self.run_path, self.config.run.tensorboard, resume_step=self.step if resuming else None
        )
        if not resuming:
            meta = {"env_id": self.env_id, "env_kwargs": self.env_kwargs, "seed": self.seed}
            self.run.write_json("config.json", {**meta, "config": self.config.to_dict()})
        return self.run

    def _finish(self, run: RunDir) -> None:
        evaluations = run.evaluations.rows()
        if self.config.run.eval_every and (not evaluations or int(evaluations[-1]["step"]) != self.step):
            self._evaluate(run)
        save_checkpoint(self, run)
        self.save(run.path / "model.pt")
        evaluations = run.evaluations.rows()
        final = float(evaluations[-1]["value"]) if evaluations else None
        run.write_json("summary.json", _summary(self, final))
        run.plot_curve(f"{self.config.algo} on {self.env_id} (seed {self.seed})", self.pbrl.protocol.metric)
        run.close()


def _number(text: str) -> float | str | None:
    """A CSV cell as a float where it is one (empty: ``None``)."""
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _seconds(totals: dict[str, float]) -> dict[str, float]:
    """Seconds per part of a run (:func:`time_parts`), then evaluation and checkpointing."""
    return {**time_parts(totals), **{name: totals.get(name, 0.0) for name in ("eval", "checkpoint")}}


def _summary(agent: RIME, final: float | None) -> dict[str, Any]:
    return {
        "env_id": agent.env_id, "algo": agent.config.algo, "seed": agent.seed, "steps": agent.step,
        "metric": agent.pbrl.protocol.metric, "final_eval": final, "episodes": agent.episode,
        "sessions": agent.sessions, "feedback_used": agent.pbrl.feedback_used, "labels": len(agent.data),
        "seconds": _seconds(agent.timers.state_dict()),
    }  # fmt: skip

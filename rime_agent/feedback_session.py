"""A feedback session of :class:`rime_agent.RIME`: ask for labels, train the reward model on them, log it.

The functions are handed the agent (:class:`rime_agent.RIME`, which imports this module; nothing here
imports the agent): :class:`Asking` names the attributes a session reads and writes. One session::

    draw candidate segment pairs from the last feedback.recent_episodes episodes -> select (uniform,
    disagreement or entropy) -> query the env (by step ids); SURF also draws its unlabelled pairs
    -> store the labelled pairs -> train the reward ensemble (discriminator: trust / flip)
    -> relabel the replay buffer
    -> the session's row of sessions.csv, its epochs' rows of epochs.csv, and a line for ``report``
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from rime_agent.baselines import rune
from rime_agent.crowd_labels import session_rows
from rime_agent.diagnostics import session_diagnostics
from rime_agent.progress import session_line
from rime_agent.queries import choose, draw_pairs, segment_starts

if TYPE_CHECKING:
    from pbrl_envs import PbRLEnv
    from rime_agent.baselines.surf import SURF
    from rime_agent.buffer import PbRLReplayBuffer
    from rime_agent.config import RIMEConfig
    from rime_agent.preferences import PreferenceDataset
    from rime_agent.reward_model import RewardEnsemble
    from rime_agent.reward_training import RewardTrainer
    from rime_agent.run_dir import RunDir
    from rime_agent.timing import Timers


class Asking(Protocol):
    """What of the agent (:class:`rime_agent.RIME`) a feedback session reads and writes."""

    config: RIMEConfig
    step: int
    sessions: int
    feedback_asked: int
    next_session: int
    pbrl: PbRLEnv
    buffer: PbRLReplayBuffer
    window: tuple[int, int]
    query_rng: np.random.Generator
    reward_model: RewardEnsemble
    trainer: RewardTrainer
    surf: SURF | None
    data: PreferenceDataset
    last_training: tuple[np.ndarray, np.ndarray] | None
    timers: Timers
    run: RunDir | None
    report: Callable[[str], None] | None


def run_session(agent: Asking) -> None:
    """Ask for the session's labels, train the reward model on all labels so far, relabel, log the session.

    The next session is due ``feedback.every`` steps from now; a session that finds no pair to ask
    about (too few recent segments) asks nothing and counts for nothing.
    """
    cfg = agent.config.feedback
    agent.next_session = agent.step + cfg.every
    count = min(cfg.per_session, cfg.total - agent.feedback_asked, agent.pbrl.feedback_left)
    count //= agent.pbrl.labels_per_pair  # pairs: a crowd asked with redundancy k charges k labels a pair
    with agent.timers("queries"):
        rows, step_ids, episodes = agent.buffer.chronological()
        margin, length = agent.window
        starts = segment_starts(step_ids, episodes, length, agent.pbrl.oldest_step_id, cfg.recent_episodes)
        sampling = "uniform" if agent.sessions == 0 and cfg.first_session_uniform else cfg.sampling
        factor = 1 if sampling == "uniform" else cfg.candidate_factor
        p0, p1 = draw_pairs(starts, count * factor, agent.query_rng)
        if len(p0) == 0:
            return
        segments = stored_segments(agent, rows, p0) + stored_segments(agent, rows, p1)
        logits = None if sampling == "uniform" else agent.reward_model.pair_logits(segments)
        pick = choose(sampling, logits, min(count, len(p0))).numpy()  # draw_pairs drops repeats
        feedback = agent.pbrl.query(step_ids[p0[pick] + margin], step_ids[p1[pick] + margin])
        if agent.surf is not None:
            unlabelled = count * agent.config.surf.unlabelled_ratio
            agent.surf.pool.add(*draw_pairs(starts, unlabelled, agent.query_rng))
    agent.feedback_asked += len(feedback)
    # A crowd's k labels a pair: k rows, or one after crowd.aggregate (rime_agent/crowd_labels.py).
    agent.data.add(*session_rows(feedback, tuple(s[pick] for s in segments), agent.config.crowd.aggregate))
    with agent.timers("reward_training") as reward_seconds:
        stats = agent.trainer.train_session(agent.data)
    agent.last_training = (stats.used, stats.flipped)
    with agent.timers("relabel") as relabel_seconds:
        agent.buffer.relabel()
    agent.sessions += 1
    probs = torch.sigmoid(agent.reward_model.pair_logits(agent.data.pairs)).mean(dim=0).numpy()
    row = {
        "session": agent.sessions, "step": agent.step, "asked": len(feedback), "sampling": sampling,
        "skipped": int(np.isnan(feedback.labels).sum()), "labels": len(agent.data), "epochs": stats.epochs,
        "loss": stats.loss, "adt_drop": stats.drop, **kl_spread(agent.trainer),
        **session_diagnostics(agent.pbrl, agent.data, stats, probs), **baseline_diagnostics(agent),
        **({"member_resets": stats.member_resets} if agent.config.reward.reset_dead_members else {}),
        "reward_seconds": reward_seconds(), "relabel_seconds": relabel_seconds(),
    }  # fmt: skip
    if agent.run is not None:
        agent.run.sessions.append(row)
        agent.run.scalars("session", agent.step, row)
        for epoch in stats.trajectory:
            agent.run.epochs.append(
                {"session": agent.sessions, "step": agent.step, **dataclasses.asdict(epoch)}
            )
    if agent.report is not None:
        agent.report(session_line(row))


def stored_segments(agent: Asking, rows: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Observations and actions ``(C, L, dim)`` of the stored segments at chronological ``positions``.

    ``rows`` maps chronological positions to replay rows (``PbRLReplayBuffer.chronological``); each
    stored segment is ``agent.window[1]`` steps (the queried segment, with SURF's margin either side).
    """
    ring = rows[positions[:, None] + np.arange(agent.window[1])]
    return agent.buffer.observations[ring, 0], agent.buffer.actions[ring, 0]


def kl_spread(trainer: RewardTrainer) -> dict[str, float]:
    """The discriminator's KL spread statistic: ``s_kl`` (paper) or ``kl_var`` (official); none when off."""
    disc = trainer.discriminator
    if not disc.active:
        return {}
    return {"kl_var": disc.stats.var} if disc.semantics == "official" else {"s_kl": disc.s_kl}


def baseline_diagnostics(agent: Asking) -> dict[str, Any]:
    """SURF's confident fraction, RUNE's bonus weight (columns only for the baselines that are on)."""
    row: dict[str, Any] = {}
    if agent.surf is not None:
        row.update(surf_confident=agent.surf.confident, surf_unlabelled=len(agent.surf.pool))
    if (cfg := agent.config.rune).enabled:
        row["rune_beta"] = rune.bonus_weight(agent.step, cfg.beta_init, cfg.decay)
    return row

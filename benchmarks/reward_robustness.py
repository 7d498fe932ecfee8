"""Reward learning under noisy labels, without RL: RIME's central claim isolated from RL noise.

1. Fixed pools of segments per task, from policies of varied quality: a uniform-random policy and three
   snapshots of a ground-truth SAC run (trained once on the true reward and cached, as actor weights in
   ``.npz``, under ``--cache``; rollouts add seeded Gaussian action noise). Episodes are split 2:1 into a
   training pool (queries are drawn from it) and a held-out pool.
2. The mistake teacher at each ``--eps`` labels uniformly drawn training pairs. The pairs, the held-out
   pairs, the weight initialisation and the teacher's noise draws are keyed on the seed alone, so every
   eps column and every method meets the same pairs (a pair is corrupted at eps 0.1 only if it is at 0.3).
3. Each method's reward ensemble is trained exactly as the agent trains it (``build_reward_learner`` and
   ``RewardTrainer.train_session``, the ``cpu`` preset's reward settings resolved for the task and for
   ``--labels`` labels in sessions of ``--per-session``: the official epochs and learning-rate warm-up):
   CE (PEBBLE), RIME's discriminator alone (``rime-no-ws``) under the official and the paper's semantics
   and without first-session flips, ADT, MAE, t-CE and LS, and full RIME (``rime``: warm start and
   discriminator, official semantics) with each warm-start target, ``official`` and ``paper``
   (:func:`warm_start`: the agent's :class:`rime_agent.warm_start.WarmStart` run before the first session
   on a replay buffer holding the training pool's states, ``--warm-steps`` calls, by default the preset's
   unsupervised pre-training steps: 9000 on Meta-World).
4. Reported per task, eps and method, over ``--seeds``: agreement with the rational labels on held-out
   pairs (ties left out), the same on the held-out pairs with a clear return gap (at least ``--clear-gap``
   standard deviations of the held-out segment returns apart; both are the definitions of the benchmark
   runner's held-out measurement, :mod:`pbrl_envs.benchmark.heldout`), the Spearman correlation of
   predicted and true held-out segment returns, and, for the sample-selection methods (RIME, ADT), the
   precision and recall of their corruption detection in the last session (flagged = not trained on with
   its label), and, for the methods that can flip, the first session's flips.
5. Per training pair, each run also saves (``pairs/*.npz`` under ``--out``) its true return gap in
   standard deviations of the training pool's segment returns, whether its label is corrupted, whether
   the last session flagged it, and the final ensemble's cross-entropy against its given label (the
   official discriminator's "KL"). ``--gap-bins`` bins them by gap (:func:`gap_bins`, ``gap_bins.json``
   and a table in ``table.md``): how corruption detection depends on how far apart the pair's returns
   are, and which share of each task's training pairs is a near tie.

    python benchmarks/reward_robustness.py --out benchmarks/results/reward_robustness_official  # the grid
    python benchmarks/reward_robustness.py --tasks Walker-walk --seeds 0 --eps 0 0.3 --out /tmp/rr  # quick
    python benchmarks/reward_robustness.py --gap-bins --tasks Hammer Walker-walk --out /tmp/rr  # the bins

``benchmarks/results/reward_robustness_metaworld/`` holds Button-press and Hammer at mistake 0.3 with the
warm-started methods (issue 40), at 500 labels in sessions of 100 and ``--warm-steps 1000``, not the
preset's 9000: the official target's call costs ~73 ms on a Meta-World pool's 8000 states, 11 CPU minutes
a run at 9000. Its commands are in its ``table.md`` and ``benchmarks/results/README.md``.

``benchmarks/results/reward_robustness/`` holds the first grid (issue 4: 500 labels, width 64, at most 10
epochs a session, the paper semantics, pairs keyed on seed and eps); its command is in its ``table.md``.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import pbrl_envs
from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark import heldout
from pbrl_envs.benchmark.cell import provenance
from pbrl_envs.benchmark.figures import save_with_legend_below
from pbrl_envs.teachers import rational_label
from rime_agent import RIMEConfig
from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.config import TAU_UPPER
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.losses import ensemble_cross_entropy
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.reward_training import RewardTrainer, build_reward_learner
from rime_agent.warm_start import WarmStart

METHODS: dict[str, tuple[str, dict[str, object]]] = {
    "CE (PEBBLE)": ("pebble", {}),
    "RIME (official)": ("rime-no-ws", {}),
    "RIME (paper)": ("rime-no-ws", {"denoise.semantics": "paper"}),
    "RIME (official, no first-session flips)": ("rime-no-ws", {"denoise.first_session_flips": False}),
    "ADT": ("pebble-adt", {}),
    "MAE": ("pebble-mae", {}),
    "t-CE": ("pebble-tce", {}),
    "LS": ("pebble-ls", {}),
    "RIME + warm start (official)": ("rime", {}),
    "RIME + warm start (paper)": ("rime", {"warm_start.target": "paper"}),
}
"""Report name -> the rime_agent algorithm whose reward learning it is, and its config overrides.

In the two warm-started names the parenthesis is the warm-start target (``warm_start.target``); their
discriminator has the official semantics.
"""


def is_selection(method: str) -> bool:
    """Whether ``method`` selects samples (RIME's discriminators, ADT): its detection is reported."""
    return method.startswith("RIME") or method == "ADT"


SNAPSHOT_STEPS = (3000, 8000, 20000)
"""Ground-truth SAC snapshots (env steps); with the random policy, four levels of quality."""


@dataclass(frozen=True)
class Pool:
    """Segments of one task; ``S`` segments of ``H`` steps.

    Attributes:
        obs: float32 ``(S, H, obs_dim)``.
        act: float32 ``(S, H, act_dim)``.
        rewards: float64 ``(S, H)``: true per-step rewards.
        policy: int ``(S,)``: 0 random, k the k-th SAC snapshot.
        held_out: bool ``(S,)``: from a held-out episode.
    """

    obs: np.ndarray
    act: np.ndarray
    rewards: np.ndarray
    policy: np.ndarray
    held_out: np.ndarray


# ------------------------------------------------------------------------------------------- pools
def sac_snapshots(task: str, cache: Path, seed: int = 0) -> list[Path]:
    """The cached actor weights of a ground-truth SAC run on ``task`` (trained here when missing)."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    paths = [cache / "snapshots" / f"{task}_sac_{steps}.npz" for steps in SNAPSHOT_STEPS]
    if all(p.exists() for p in paths):
        return paths
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    env = gym.make(pbrl_envs.env_id(task, "oracle"), reveal_reward=True)
    model = SAC("MlpPolicy", env, learning_rate=1e-3, batch_size=128, learning_starts=1000, seed=seed,
                policy_kwargs={"net_arch": [128, 128]}, device="cpu")  # fmt: skip

    class Save(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in SNAPSHOT_STEPS:
                weights = {k: v.cpu().numpy() for k, v in model.actor.state_dict().items()}
                np.savez_compressed(paths[SNAPSHOT_STEPS.index(self.num_timesteps)], **weights)
            return True

    model.learn(max(SNAPSHOT_STEPS), callback=Save())
    return paths


def actor(env: gym.Env, path: Path):
    """A deterministic SB3 actor ``obs -> action`` with the weights in ``path``."""
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [128, 128]}, learning_starts=10**9, device="cpu")
    model.actor.load_state_dict({k: torch.as_tensor(v) for k, v in np.load(path).items()})
    return lambda obs: model.predict(obs, deterministic=True)[0]


def build_pool(task: str, cache: Path, episodes: int, noise: float, seed: int = 0) -> Pool:
    """Segments of ``episodes`` episodes of each policy (cached under ``cache/pools``)."""
    path = cache / "pools" / f"{task}_e{episodes}_n{noise}_s{seed}.npz"
    if path.exists():
        return Pool(**np.load(path))
    snapshots = sac_snapshots(task, cache)
    env = gym.make(pbrl_envs.env_id(task, "oracle"), reveal_reward=True)
    h = env.unwrapped.segment_length
    rng = np.random.default_rng(seed)
    space = env.action_space
    policies = [lambda obs: rng.uniform(space.low, space.high)] + [actor(env, p) for p in snapshots]
    obs_s, act_s, rew_s, pol_s, held_s = [], [], [], [], []
    for k, policy in enumerate(policies):
        for episode in range(episodes):
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            o, a, r = [], [], []
            done = False
            while not done:
                action = np.asarray(policy(obs), np.float32)
                if k > 0:
                    action = np.clip(
                        action + noise * rng.standard_normal(action.shape), space.low, space.high
                    )
                o.append(obs)
                a.append(action.astype(np.float32))
                obs, reward, terminated, truncated, _ = env.step(a[-1])
                r.append(reward)
                done = terminated or truncated
            n = len(r) // h
            obs_s.append(np.asarray(o[: n * h], np.float32).reshape(n, h, -1))
            act_s.append(np.asarray(a[: n * h], np.float32).reshape(n, h, -1))
            rew_s.append(np.asarray(r[: n * h], np.float64).reshape(n, h))
            pol_s.append(np.full(n, k))
            held_s.append(np.full(n, episode % 3 == 2))
    pool = Pool(*(np.concatenate(x) for x in (obs_s, act_s, rew_s, pol_s, held_s)))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **pool.__dict__)
    return pool


# ----------------------------------------------------------------------------------------- training
def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (average ranks for ties)."""

    def ranks(v: np.ndarray) -> np.ndarray:
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        _, inverse, counts = np.unique(v, return_inverse=True, return_counts=True)
        sums = np.bincount(inverse, weights=r)
        return (sums / counts)[inverse]

    rx, ry = ranks(x), ranks(y)
    return float(np.corrcoef(rx, ry)[0, 1])


@functools.cache
def reward_config(
    task: str, algo: str, labels: int, per_session: int, overrides: tuple[tuple[str, object], ...]
) -> RIMEConfig:
    """The ``cpu`` preset of ``algo`` with ``overrides``, resolved for ``task`` and the benchmark's labels.

    The labels and sessions are the benchmark's, so what depends on them (the learning-rate warm-up) is
    derived as for an agent that asks ``labels`` labels in sessions of ``per_session``.
    """
    env = gym.make(pbrl_envs.env_id(task, "oracle")).unwrapped
    config = RIMEConfig.preset("cpu", algo).override(
        {"feedback.total": labels, "feedback.per_session": per_session, **dict(overrides)}
    )
    config = resolve(config, env.task, env.protocol, labels)
    env.close()
    return config


def warm_start(
    pool: Pool, config: RIMEConfig, trainer: RewardTrainer, steps: int,
    seeds: tuple[np.random.SeedSequence, np.random.SeedSequence],
) -> dict[str, float]:  # fmt: skip
    """RIME's warm start as its unsupervised pre-training runs it, on the training pool's states.

    The agent's own pieces: a :class:`PbRLReplayBuffer` holding every step of the training pool's
    segments (one episode per segment), whose ``sample_reward`` hook gives each sampled batch the agent's
    :class:`StateEntropyReward` (k-NN against the whole buffer; ``pretrain.log_distance`` as resolved:
    the raw distance for ``warm_start.target official``, its log for ``paper``), and
    :class:`WarmStart`. Each of the ``steps`` calls draws SAC's batch (``sac.batch_size`` rows with the
    buffer's sampler, as SAC's gradient step does, which updates the reward's running statistics), then
    runs ``WarmStart.step`` on that batch and the reward it got: official, ``warm_start.updates`` Adam
    steps on fresh batches with their own k-NN; paper, one step on SAC's batch. What differs from the
    agent: the buffer is the fixed pool (random and SAC-snapshot states of every quality), not the
    growing buffer of the entropy-seeking policy, and no SAC update runs between the calls.

    Args:
        pool: The task's segments; only the training pool's states are used.
        config: The resolved config (its ``warm_start``, ``pretrain`` and ``sac.batch_size``).
        trainer: Owns the reward model and its optimiser; the warm start trains them in place.
        steps: Calls, i.e. SAC gradient steps of pre-training.
        seeds: Seed the buffer's sampler (SAC's batches) and ``WarmStart``'s fresh batches.

    Returns:
        ``ws_loss_first`` and ``ws_loss_last``: the mean loss of the first and last 100 calls;
        ``ws_reward_std``: the std of the last SAC batch's normalised reward; ``ws_reward_count``: the
        values the reward's running statistics have seen (``steps`` SAC batches).
    """
    train = ~pool.held_out
    obs, act = pool.obs[train], pool.act[train]
    next_obs = np.concatenate([obs[:, 1:], obs[:, -1:]], axis=1)  # within the segment; never sampled here
    obs_dim, act_dim = obs.shape[-1], act.shape[-1]
    buffer = PbRLReplayBuffer(
        obs.shape[0] * obs.shape[1],
        gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        seed=int(seeds[0].generate_state(1)[0]),
    )
    for segment in range(obs.shape[0]):
        for t in range(obs.shape[1]):
            buffer.add_step(obs[segment, t], next_obs[segment, t], act[segment, t], done=False, timeout=False,
                            step_id=segment * obs.shape[1] + t, episode=segment)  # fmt: skip
    pretrain = config.pretrain
    intrinsic = StateEntropyReward(
        pretrain.knn_k, pretrain.knn_chunk, bool(pretrain.log_distance), config.warm_start.delta
    )
    batch: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def sample_reward(o: torch.Tensor, a: torch.Tensor, stored: torch.Tensor) -> torch.Tensor:
        reward = intrinsic(o, stored)  # as the agent's _intrinsic_reward: SAC's batch sets the statistics
        batch[:] = [(o, a, reward)]
        return reward

    buffer.sample_reward = sample_reward
    warm = WarmStart(config.warm_start, trainer, intrinsic, buffer, np.random.default_rng(seeds[1]))
    losses = []
    for _ in range(steps):
        buffer.sample(config.sac.batch_size)
        losses.append(warm.step(*batch[0]))
    return {"ws_loss_first": float(np.mean(losses[:100])), "ws_loss_last": float(np.mean(losses[-100:])),
            "ws_reward_std": float(batch[0][2].std()), "ws_reward_count": intrinsic.stats.count}  # fmt: skip


def agreement(predicted: np.ndarray, true: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Share of the pairs ``(a[i], b[i])`` with different true returns that ``predicted`` orders right.

    The benchmark runner's held-out agreement (:func:`pbrl_envs.benchmark.heldout.agreement`, on the
    teacher's rational labels); NaN where every pair is a tie.
    """
    share = heldout.agreement(predicted[a], predicted[b], rational_label(true[a], true[b]))
    return float("nan") if share is None else share


def training_pairs(pool: Pool, seed: int, labels: int) -> tuple[np.random.Generator, np.ndarray]:
    """The ``(N, 2)`` training-pool segment pairs seed ``seed`` labels (``labels`` draws less self-pairs).

    Returns the generator too: :func:`train_and_score` goes on to draw the held-out pairs from it.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    pairs = rng.choice(np.flatnonzero(~pool.held_out), size=(labels, 2))
    return rng, pairs[pairs[:, 0] != pairs[:, 1]]


def train_and_score(
    pool: Pool, task: str, method: str, eps: float, seed: int, labels: int, per_session: int,
    held_out_pairs: int, overrides: dict, clear_gap: float = 0.5, warm_steps: int | None = None,
    record: dict[str, np.ndarray] | None = None,
) -> dict[str, float]:  # fmt: skip
    """Train one method's reward model on ``labels`` noisy labels and score it on held-out data.

    Everything random is keyed on ``seed`` alone (pairs, initialisation, the teacher's draws), so the
    methods and the eps columns of one seed share their pairs, and a warm-started method starts from the
    same initial weights as the others. A method with ``warm_start.enabled`` is warm-started first
    (:func:`warm_start`, ``warm_steps`` calls; None: the resolved ``pretrain.unsupervised_steps``) from
    two further streams of the seed, so the eps columns share the warm start too.

    Args:
        record: Filled, when given, with per training pair (in label order) ``gap`` (``|R0 - R1|`` in
            stds of the training pool's segment returns), ``corrupted``, ``flagged`` (in the last
            session) and ``kl`` (the final ensemble's cross-entropy against the given label).
    """
    algo, own = METHODS[method]
    config = reward_config(task, algo, labels, per_session, tuple(sorted({**overrides, **own}.items())))
    streams = np.random.SeedSequence(seed).spawn(5)  # the first three are spawn(3)'s: the same draws
    rng, pairs = training_pairs(pool, seed, labels)
    generator = torch.Generator().manual_seed(int(streams[1].generate_state(1)[0]))
    teacher = pbrl_envs.make_teacher("oracle" if eps == 0 else f"mistake{eps:g}", seed=streams[2])
    train = np.flatnonzero(~pool.held_out)
    answer = teacher.label(pool.rewards[pairs[:, 0]], pool.rewards[pairs[:, 1]], pairs[:, 0], pairs[:, 1],
                           float(pool.rewards.mean()))  # fmt: skip
    obs_dim, act_dim = pool.obs.shape[-1], pool.act.shape[-1]
    model, trainer = build_reward_learner(config, obs_dim, act_dim, generator)
    held = np.flatnonzero(pool.held_out)
    true = pool.rewards[held].sum(axis=1)
    warm: dict[str, float] = {}
    if config.warm_start.enabled:
        steps = config.pretrain.unsupervised_steps if warm_steps is None else warm_steps
        warm = {**warm_start(pool, config, trainer, steps, (streams[3], streams[4])), "ws_steps": steps}
        before = model.predict_rewards(
            pool.obs[held].reshape(-1, obs_dim), pool.act[held].reshape(-1, act_dim)
        )  # the warm-started model, before any label
        warm["ws_spearman"] = spearman(before.reshape(len(held), -1).sum(axis=1), true)
    data = PreferenceDataset(pool.obs.shape[1], obs_dim, act_dim)
    first = None
    for start in range(0, len(pairs), per_session):
        rows = np.arange(start, min(start + per_session, len(pairs)))
        p0, p1 = pairs[rows, 0], pairs[rows, 1]
        data.add(pool.obs[p0], pool.act[p0], pool.obs[p1], pool.act[p1], answer.labels[rows], rows, p0, p1)
        stats = trainer.train_session(data)
        first = stats if first is None else first

    predicted = model.predict_rewards(
        pool.obs[held].reshape(-1, obs_dim), pool.act[held].reshape(-1, act_dim)
    )
    predicted = predicted.reshape(len(held), -1).sum(axis=1)
    a, b = rng.choice(len(held), size=(2, held_out_pairs))
    clear = heldout.clear_gap(true[a], true[b], true.std(), clear_gap)
    result = {"agreement": agreement(predicted, true, a, b),
              "agreement_clear": agreement(predicted, true, a[clear], b[clear]),
              "clear_frac": float(clear.mean()), "spearman": spearman(predicted, true),
              "label_noise": float(answer.corrupted.mean()), "epochs": trainer.epochs}  # fmt: skip
    corrupted = answer.corrupted[data.query_ids]
    flagged = ~(stats.used & ~stats.flipped)
    result["detect_precision"] = float(corrupted[flagged].mean()) if flagged.any() else float("nan")
    result["detect_recall"] = float(flagged[corrupted].mean()) if corrupted.any() else float("nan")
    result["flagged_frac"] = float(flagged.mean())
    result["tau_lower"] = stats.tau_lower
    assert first is not None
    first_corrupted = corrupted[: len(first.flipped)]
    result["first_flipped_frac"] = float(first.flipped.mean())
    result["first_flip_precision"] = (
        float(first_corrupted[first.flipped].mean()) if first.flipped.any() else float("nan")
    )
    result.update(warm)
    if record is not None:
        returns = pool.rewards.sum(axis=1)
        p0, p1 = pairs[data.query_ids, 0], pairs[data.query_ids, 1]
        logits = model.pair_logits(data.pairs)
        record.update(
            gap=np.abs(returns[p0] - returns[p1]) / returns[train].std(),
            corrupted=corrupted,
            flagged=flagged,
            kl=ensemble_cross_entropy(logits, torch.as_tensor(data.labels)).numpy(),
        )
    return result


# ------------------------------------------------------------------------------------------ gap bins
GAP_EDGES = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, float("inf"))
"""The bins of a training pair's true return gap, in stds of the training pool's segment returns."""
NEAR_TIE = 0.1
"""A pair whose returns are fewer than this many stds apart is a near tie."""


def auc(high: np.ndarray, low: np.ndarray) -> float:
    """``P[x > y] + P[x = y] / 2`` for ``x`` from ``high``, ``y`` from ``low`` (Mann-Whitney); NaN if empty.

    >>> auc(np.array([2.0, 3.0]), np.array([1.0, 2.0]))
    0.875
    """
    if len(high) == 0 or len(low) == 0:
        return float("nan")
    both = np.concatenate([high, low])
    _, inverse, counts = np.unique(both, return_inverse=True, return_counts=True)
    starts = np.cumsum(counts) - counts  # average rank (from 1) of each distinct value
    ranks = (starts + (counts + 1) / 2)[inverse]
    return float((ranks[: len(high)].sum() - len(high) * (len(high) + 1) / 2) / (len(high) * len(low)))


def gap_bins(records: Sequence[dict], edges: Sequence[float] = GAP_EDGES) -> list[dict]:
    """Corruption detection by the training pair's true return gap, pooled over each record's seeds.

    Args:
        records: Each with ``task``, ``method``, ``eps`` and the per-pair arrays of
            :func:`train_and_score`'s ``record`` (``gap``, ``corrupted``, ``flagged``, ``kl``).
        edges: Bin edges of the gap (``[lo, hi)``).

    Returns:
        One row per task, method, eps and bin: ``pairs`` and their ``share`` of the cell's pairs, the
        ``corrupted`` and ``flagged`` shares, the detection ``precision`` (corrupted among flagged) and
        ``recall`` (flagged among corrupted), the mean KL of the clean and of the corrupted labels, and
        ``kl_auc``: the chance that a corrupted label's KL exceeds a clean one's (0.5: small-loss
        selection cannot tell them apart), and ``clean_above_upper``: the share of the clean labels whose
        KL exceeds tau_upper (3 ln 10), which RIME's discriminator would flip into mistakes.

    Example:
        >>> rec = {"task": "T", "method": "M", "eps": 0.3, "gap": np.array([0.05, 0.05, 1.0, 1.0]),
        ...        "corrupted": np.array([True, False, True, False]),
        ...        "flagged": np.array([False, True, True, False]), "kl": np.array([0.7, 0.7, 3.0, 0.1])}
        >>> [(r["pairs"], r["precision"], r["kl_auc"]) for r in gap_bins([rec], (0.0, 0.1, np.inf))]
        [(2, 0.0, 0.5), (2, 1.0, 1.0)]
    """
    cells: dict[tuple, list[dict]] = {}
    for r in records:
        cells.setdefault((r["task"], r["method"], float(r["eps"])), []).append(r)
    rows = []
    for (task, method, eps), group in cells.items():
        gap, kl = (np.concatenate([r[k] for r in group]) for k in ("gap", "kl"))
        corrupted, flagged = (
            np.concatenate([r[k] for r in group]).astype(bool) for k in ("corrupted", "flagged")
        )
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            inside = (gap >= lo) & (gap < hi)
            c, f, k = corrupted[inside], flagged[inside], kl[inside]

            def mean(x: np.ndarray) -> float:
                return float(x.mean()) if len(x) else float("nan")

            rows.append({"task": task, "method": method, "eps": eps, "seeds": len(group), "gap_lo": lo,
                         "gap_hi": hi, "pairs": int(inside.sum()), "share": float(inside.mean()),
                         "corrupted": mean(c), "flagged": mean(f), "precision": mean(c[f]),
                         "recall": mean(f[c]), "kl_clean": mean(k[~c]), "kl_corrupted": mean(k[c]),
                         "kl_auc": auc(k[c], k[~c]),
                         "clean_above_upper": mean(k[~c] > TAU_UPPER)})  # fmt: skip
    return rows


def gap_shares(pool: Pool, seeds: Sequence[int], labels: int) -> dict[str, float]:
    """How far apart the true returns of the training pairs the seeds draw are (no training needed).

    The gaps are in stds of the training pool's segment returns, the pairs :func:`training_pairs`'.
    """
    returns = pool.rewards.sum(axis=1)
    std = float(returns[~pool.held_out].std())
    gaps = np.concatenate(
        [np.abs(np.subtract(*returns[training_pairs(pool, s, labels)[1]].T)) / std for s in seeds]
    )
    return {"pairs": len(gaps), "return_std": std, "median_gap": float(np.median(gaps)),
            **{f"below_{edge:g}": float((gaps < edge).mean()) for edge in (NEAR_TIE, 0.25, 0.5)}}  # fmt: skip


def pairs_path(out: Path, task: str, method: str, eps: float, seed: int) -> Path:
    """Where a run's per-pair record goes (:func:`train_and_score`'s ``record``)."""
    name = "".join(c if c.isalnum() or c in ".-" else "_" for c in f"{task}_{method}_{eps:g}_s{seed}")
    return out / "pairs" / f"{name}.npz"


def write_gap_bins(
    out: Path, pools: dict[str, Pool], seeds: Sequence[int], labels: int, command: str
) -> None:
    """``gap_bins.json`` from every ``pairs/*.npz`` below ``out`` and the tasks' pools; ``table.md`` after."""
    records = []
    for path in sorted(out.rglob("pairs/*.npz")):  # a merged grid's parts/*/pairs too
        with np.load(path) as z:
            records.append({k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files})
    order = list(METHODS)
    records.sort(key=lambda r: (r["task"], order.index(r["method"]) if r["method"] in order else len(order)))
    shares = {task: gap_shares(pool, seeds, labels) for task, pool in pools.items()}
    summary = {"command": command, "edges": list(GAP_EDGES), "near_tie": NEAR_TIE, "shares": shares,
               "bins": gap_bins(records)}  # fmt: skip
    with atomic_path(out / "gap_bins.json") as temporary:
        temporary.write_text(json.dumps(summary, indent=1))
    if (out / "results.json").is_file():
        grid = json.loads((out / "results.json").read_text())
        write_outputs(grid["runs"], out, grid["command"], grid["seconds"])


def gap_table(summary: dict) -> list[str]:
    """``table.md``'s lines for ``gap_bins.json``."""
    lines = ["## True return gaps of the training pairs (in stds of the training pool's segment returns)", "",
             f"Command: `{summary['command']}`", "",
             "| task | pairs | return std | median gap | gap < 0.1 | gap < 0.25 | gap < 0.5 |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for task, s in summary["shares"].items():
        lines.append(f"| {task} | {s['pairs']} | {s['return_std']:.2f} | {s['median_gap']:.2f} | "
                     f"{s['below_0.1']:.3f} | {s['below_0.25']:.3f} | {s['below_0.5']:.3f} |")  # fmt: skip
    lines += ["", "## Corruption detection by the pair's true return gap (last session, seeds pooled)", "",
              "KL: the final ensemble's cross-entropy against the given label; AUC: the chance that a "
              "corrupted label's KL exceeds a clean one's; clean > tau_upper: the share of the clean labels "
              "whose KL exceeds tau_upper (3 ln 10), which the discriminator would flip.", "",
              "| task | method | eps | gap (std) | share | corrupted | flagged | precision | recall | "
              "KL clean | KL corrupted | AUC | clean > tau_upper |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in summary["bins"]:
        selection = is_selection(r["method"])
        cells = [f"{r[k]:.3f}" if selection or k not in ("flagged", "precision", "recall") else "–"
                 for k in ("share", "corrupted", "flagged", "precision", "recall", "kl_clean", "kl_corrupted",
                           "kl_auc", "clean_above_upper")]  # fmt: skip
        lines.append(f"| {r['task']} | {r['method']} | {r['eps']:g} | [{r['gap_lo']:g}, {r['gap_hi']:g}) | "
                     + " | ".join(cells) + " |")  # fmt: skip
    return lines + [""]


# ------------------------------------------------------------------------------------------ outputs
def write_outputs(rows: list[dict], out: Path, command: str, seconds: float) -> None:
    """Write ``results.csv`` (every run), ``results.json`` (with the command), ``table.md``, the plot."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))  # merged grids
        writer.writeheader()
        writer.writerows(rows)
    with atomic_path(out / "results.json") as temporary:  # what a resumed grid reads back
        temporary.write_text(json.dumps({"command": command, "seconds": seconds, "runs": rows}, indent=1))
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))  # run order (earlier grids' names too)
    epss = sorted({r["eps"] for r in rows})
    lines = ["# Reward robustness: held-out agreement with rational labels (mean ± std over seeds)", "",
             f"Command: `{command}`", ""]  # fmt: skip
    commits = sorted({r["commit"] for r in rows if "commit" in r})
    if commits:
        lines += [f"Runs made at commit{'s' if len(commits) > 1 else ''} {', '.join(commits)}.", ""]
    metrics = (("agreement", "Agreement"), ("agreement_clear", "Agreement on pairs with a clear return gap"),
               ("spearman", "Spearman rank correlation"))  # fmt: skip
    for metric, title in metrics:
        if not any(metric in r for r in rows):  # the first grid's results have no clear-gap column
            continue
        lines += [f"## {title}", "", "| task | method | " + " | ".join(f"eps {e:g}" for e in epss) + " |",
                  "|---|---|" + "---|" * len(epss)]  # fmt: skip
        for task in tasks:
            for method in methods:
                cells = []
                for e in epss:
                    v = [
                        r[metric]
                        for r in rows
                        if r["task"] == task and r["method"] == method and r["eps"] == e and metric in r
                    ]
                    cells.append(f"{np.mean(v):.3f} ± {np.std(v):.3f}" if v else "–")
                lines.append(f"| {task} | {method} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## Corruption detection of the sample-selection methods (last session, seed mean)", "",
        "| task | method | eps | flagged | precision | recall |", "|---|---|---|---|---|---|",
    ]  # fmt: skip
    for task in tasks:
        for method in filter(is_selection, methods):
            for e in epss[1:] if epss and epss[0] == 0 else epss:
                v = [r for r in rows if r["task"] == task and r["method"] == method and r["eps"] == e]
                if v:
                    m = {
                        k: np.nanmean([r[k] for r in v])
                        for k in ("flagged_frac", "detect_precision", "detect_recall")
                    }
                    lines.append(f"| {task} | {method} | {e:g} | {m['flagged_frac']:.3f} | "
                                 f"{m['detect_precision']:.3f} | {m['detect_recall']:.3f} |")  # fmt: skip
    flips = [r for r in rows if r["method"].startswith("RIME") and "first_flipped_frac" in r]
    if flips:
        lines += ["", "## First-session flips and the warm start (seed mean)", "",
                  "Flipped: the share of the first session's labels its last epoch trained on flipped; "
                  "corrupted: the share of those flips that undid a mistake; warm-started Spearman: the "
                  "warm-started model's held-out Spearman before any label.", "",
                  "| task | method | eps | flipped | corrupted | warm-start calls | warm-started Spearman | "
                  "warm-start loss first → last 100 calls |",
                  "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for task in tasks:
            for method in methods:
                for e in epss:
                    v = [r for r in flips if (r["task"], r["method"], r["eps"]) == (task, method, e)]
                    if not v:
                        continue

                    def mean(key: str, v: list[dict] = v) -> float:
                        return float(np.nanmean([r.get(key, np.nan) for r in v]))

                    warm = "–" if "ws_steps" not in v[0] else f"{v[0]['ws_steps']}"
                    ws = f"{mean('ws_spearman'):.3f} | {mean('ws_loss_first'):.4f} → "
                    ws = "– | – |" if warm == "–" else f"{ws}{mean('ws_loss_last'):.4f} |"
                    lines.append(f"| {task} | {method} | {e:g} | {mean('first_flipped_frac'):.3f} | "
                                 f"{mean('first_flip_precision'):.3f} | {warm} | {ws}")  # fmt: skip
    if (out / "gap_bins.json").is_file():
        lines += ["", *gap_table(json.loads((out / "gap_bins.json").read_text()))]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    plot(rows, tasks, methods, epss, out / "robustness.png")


def plot(
    rows: list[dict], tasks: Sequence[str], methods: Sequence[str], epss: Sequence[float], path: Path
) -> None:
    """Held-out agreement against eps, one panel per task, a line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tasks), figsize=(3.4 * len(tasks), 3.2), squeeze=False)
    for t, task in enumerate(tasks):
        ax = axes[0, t]
        for method in methods:
            means = [np.mean([r["agreement"] for r in rows if r["task"] == task and r["method"] == method
                              and r["eps"] == e] or [np.nan]) for e in epss]  # fmt: skip
            width = 2.2 if method.startswith("RIME") else 1.2
            ax.plot(epss, means, marker="o", label=method, linewidth=width)
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("mistake rate eps", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("held-out agreement", fontsize=8)
    save_with_legend_below(fig, axes, path, max_columns=min(len(methods), 4))
    plt.close(fig)


def invalid_options(args: argparse.Namespace) -> str | None:
    """What is wrong with the parsed options: one line naming the value and what is allowed, or None."""
    if args.merge and args.gap_bins:
        return "--merge and --gap-bins: one at a time"
    if args.merge:
        missing = [str(d) for d in args.merge if not (d / "results.json").is_file()]
        return f"--merge: no results.json in {', '.join(missing)}" if missing else None
    unknown = [t for t in args.tasks if t not in pbrl_envs.TASKS]
    if unknown:
        return f"--tasks: unknown {', '.join(unknown)}; allowed: the tasks of pbrl_envs.TASKS, e.g. Hammer"
    if any(not 0.0 <= e <= 1.0 for e in args.eps):
        return f"--eps: {', '.join(str(e) for e in args.eps if not 0.0 <= e <= 1.0)} outside [0, 1]"
    least = {"labels": 1, "per_session": 1, "hidden": 1, "held_out_pairs": 1, "threads": 1, "episodes": 3,
             "max_epochs": 1, "min_epochs": 1, "seeds": 0, "warm_steps": 1}  # fmt: skip
    for name, minimum in least.items():
        values = getattr(args, name)
        for value in values if isinstance(values, list) else [values]:
            if value is not None and value < minimum:
                why = " (every third episode is held out)" if name == "episodes" else ""
                return f"--{name.replace('_', '-')} {value}: at least {minimum}{why}"
    if args.per_session > args.labels:
        return f"--per-session {args.per_session} exceeds --labels {args.labels}"
    if args.noise < 0 or args.clear_gap < 0:
        return f"--noise {args.noise} and --clear-gap {args.clear_gap}: both must be >= 0"
    if None not in (args.max_epochs, args.min_epochs) and args.min_epochs > args.max_epochs:
        return f"--min-epochs {args.min_epochs} exceeds --max-epochs {args.max_epochs}"
    return None


def build_parser() -> argparse.ArgumentParser:
    """The script's options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(pbrl_envs.PAPER_TASKS))
    parser.add_argument("--eps", nargs="+", type=float, default=[0.0, 0.1, 0.2, 0.3, 0.4])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--labels", type=int, default=2000, help="labels per model")
    parser.add_argument("--per-session", type=int, default=100, help="labels per feedback session")
    parser.add_argument("--episodes", type=int, default=6, help="episodes per policy in the pool")
    parser.add_argument("--noise", type=float, default=0.3, help="std of the snapshot policies' action noise")
    parser.add_argument("--held-out-pairs", type=int, default=5000)
    parser.add_argument(
        "--clear-gap",
        type=float,
        default=0.5,
        help="a clear pair's true returns differ by this many held-out return stds",
    )
    parser.add_argument("--hidden", type=int, default=256, help="reward network width (the agent's: 256)")
    parser.add_argument(
        "--max-epochs",
        type=int,
        default=None,
        help="epochs per session at most (default: the preset's, the official 50 / 10)",
    )
    parser.add_argument(
        "--min-epochs",
        type=int,
        default=None,
        help="epochs per session at least (default: the preset's, the official 17 / 7)",
    )
    parser.add_argument(
        "--warm-steps",
        type=int,
        default=None,
        help="warm-start calls of the warm-started methods (default: the preset's unsupervised steps, 9000)",
    )
    parser.add_argument(
        "--gap-bins",
        action="store_true",
        help="only bin --out's per-pair records by true return gap, and the gaps of --tasks' training "
        "pairs for --seeds and --labels, into gap_bins.json and table.md",
    )
    parser.add_argument("--cache", type=Path, default=Path("benchmarks/results/reward_robustness/cache"))
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        default=None,
        help="only combine the results of earlier runs (e.g. one per task group) into --out",
    )
    return parser


def main() -> None:
    """Parse the options, run the grid, write the outputs."""
    args = build_parser().parse_args()
    problem = invalid_options(args)
    if problem:
        raise SystemExit(f"reward_robustness.py: error: {problem}")
    if args.merge:
        parts = [json.loads((d / "results.json").read_text()) for d in args.merge]
        command = " && ".join(p["command"] for p in parts)
        write_outputs(
            [r for p in parts for r in p["runs"]], args.out, command, sum(p["seconds"] for p in parts)
        )
        print(f"wrote {args.out}/table.md from {len(parts)} parts")
        return
    torch.set_num_threads(args.threads)
    if args.gap_bins:
        command = "python benchmarks/reward_robustness.py --gap-bins " + " ".join(
            f"--{k} {' '.join(map(str, getattr(args, k)))}" for k in ("tasks", "seeds")
        ) + f" --labels {args.labels} --out {args.out}"  # fmt: skip
        pools = {task: build_pool(task, args.cache, args.episodes, args.noise) for task in args.tasks}
        write_gap_bins(args.out, pools, args.seeds, args.labels, command)
        print(f"wrote {args.out}/gap_bins.json")
        return
    overrides: dict[str, object] = {"reward.hidden_dim": args.hidden}
    if args.max_epochs is not None:
        overrides["reward.max_epochs"] = args.max_epochs
    if args.min_epochs is not None:
        overrides["reward.min_epochs"] = args.min_epochs
    command = "python benchmarks/reward_robustness.py " + " ".join(
        f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
        for k, v in vars(args).items()
    )
    start, rows = time.perf_counter(), []
    previous = args.out / "results.json"
    if previous.exists():  # resume: keep what an earlier (killed) run of this grid finished
        earlier = json.loads(previous.read_text())
        rows, start = earlier["runs"], start - earlier["seconds"]  # seconds count both runs' time
        print(f"resuming: {len(rows)} runs in {previous}")
    done = {(r["task"], r["method"], r["eps"], r["seed"]) for r in rows}
    environment = provenance()
    commit = f"{environment['git_commit']}{'-dirty' if environment['git_dirty'] else ''}"  # each run's own
    for task in args.tasks:
        pool = build_pool(task, args.cache, args.episodes, args.noise)
        print(f"{task}: {len(pool.rewards)} segments ({int(pool.held_out.sum())} held out)", flush=True)
        for eps in args.eps:
            for method in args.methods:
                for seed in args.seeds:
                    if (task, method, eps, seed) in done:
                        continue
                    record: dict[str, np.ndarray] = {}
                    result = train_and_score(pool, task, method, eps, seed, args.labels, args.per_session,
                                             args.held_out_pairs, overrides, args.clear_gap, args.warm_steps,
                                             record)  # fmt: skip
                    path = pairs_path(args.out, task, method, eps, seed)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    np.savez_compressed(path, task=task, method=method, eps=eps, seed=seed, **record)
                    rows.append(
                        {"task": task, "method": method, "eps": eps, "seed": seed, **result, "commit": commit}
                    )
                    write_outputs(rows, args.out, command, time.perf_counter() - start)  # a kill loses a run
                cell = [
                    r["agreement"] for r in rows if (r["task"], r["method"], r["eps"]) == (task, method, eps)
                ]
                elapsed = time.perf_counter() - start
                print(
                    f"  eps {eps:g} {method:<40} agreement {np.mean(cell):.3f}  ({elapsed:.0f} s)", flush=True
                )
    print(f"wrote {args.out}/table.md ({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()

"""Training the reward ensemble: the warm-start regression, and one feedback session's epochs.

An epoch is one pass over the labelled pairs. With the discriminator on, it starts with one forward pass
over all pairs (chunked) that decides, from the ensemble-mean preference, which samples are trusted and
which are flipped; each member then trains on its own permutation of those samples in minibatches.

A session runs epochs until the stopping rule holds (training accuracy above ``stop_accuracy`` after at
least ``min_epochs``, at most ``max_epochs``) or, with a fixed budget (SURF's official schedule),
``ceil(budget_epochs * labels / batch_size)`` minibatches, with no early stop. The learning rate warms up
as transformers' ``get_constant_schedule_with_warmup`` does, stepped once per epoch over the run: epoch
``t`` (from 0) trains at ``lr * min(1, t / warmup_epochs)``, so the first epoch runs at 0. The warm start
before the first session runs at the full rate (the official schedule is made at the first session).

Example:
    >>> import numpy as np, torch
    >>> from rime_agent.denoise import Discriminator
    >>> from rime_agent.preferences import PreferenceDataset
    >>> from rime_agent.reward_model import RewardEnsemble, reinit_
    >>> from rime_agent.reward_training import RewardTrainer
    >>> g = torch.Generator().manual_seed(0)
    >>> trainer = RewardTrainer(RewardEnsemble(3, 1, hidden_dim=16, generator=g), Discriminator(), g,
    ...                         max_epochs=3, min_epochs=1)
    >>> data = PreferenceDataset(segment_length=5, obs_dim=3, act_dim=1)
    >>> rng = np.random.default_rng(0)
    >>> o, a = rng.normal(size=(2, 8, 5, 3)).astype(np.float32), np.zeros((2, 8, 5, 1), np.float32)
    >>> _ = data.add(o[0], a[0], o[1], a[1], rng.integers(0, 2, 8).astype(np.float32), np.arange(8),
    ...              np.arange(8), np.arange(8))
    >>> stats = trainer.train_session(data)
    >>> 1 <= stats.epochs <= 3, stats.used.shape
    (True, (8,))
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from rime_agent import losses
from rime_agent.baselines.surf import SURF
from rime_agent.denoise import Discriminator, training_labels
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_model import RewardEnsemble, reinit_
from rime_agent.reward_training_stats import EpochStats, SessionStats

__all__ = ["LN2_TOLERANCE", "EpochStats", "RewardTrainer", "SessionStats", "build_reward_learner"]


if TYPE_CHECKING:
    from rime_agent.config import RIMEConfig


LN2_TOLERANCE = 1e-3
"""How close to ln 2 a member's epoch loss is for the guard to count it as predicting nothing."""
_UNCHUNKED_JUDGING = 512
"""Pairs per chunk of the judging pass with ``chunk_pairs=0`` (the trainer before the chunking)."""


class RewardTrainer:
    """Owns the ensemble's optimiser, the discriminator and the run-wide epoch count ``t``.

    Args:
        model: The ensemble.
        discriminator: RIME's denoising discriminator (inactive for PEBBLE and the loss baselines).
        generator: Draws the minibatch permutations.
        learning_rate: Adam's learning rate.
        batch_size: Pairs per minibatch.
        max_epochs: Most epochs per session.
        min_epochs: Fewest epochs per session.
        stop_accuracy: Stop once training accuracy exceeds this (after ``min_epochs``).
        warmup_epochs: Epochs of the linear learning-rate warm-up from 0 (0: none), counted over the run.
        budget_epochs: With a positive value, each session trains exactly
            ``ceil(budget_epochs * labels / batch_size)`` minibatches (passes over the data, the last cut
            short) instead of the stopping rule (SURF's official ``reward_update``).
        first_session_flips: Let the discriminator flip labels in the first session.
        loss: The per-sample loss (see :func:`rime_agent.losses.preference_loss`).
        tce_order: The t of t-CE.
        smoothing: The r of label smoothing.
        adt: Drop the largest-loss fraction of each minibatch (adaptive denoising training).
        adt_drop_rate: ADT's drop-fraction growth per epoch.
        adt_drop_max: ADT's largest drop fraction.
        surf: SURF's cropping and pseudo-label loss, added to every minibatch (``None``: off).
        reset_dead_members: After each epoch, re-initialise every dead member (see
            :meth:`dead_members`) with fresh weights from ``generator`` and a fresh Adam state.
        dead_saturated_share: The share of saturated labelled steps that makes a member dead.
        chunk_pairs: Pairs per forward-and-backward pass inside a minibatch, whose gradients add up to the
            minibatch's before its one optimiser step, and per chunk of the judging pass. The same
            gradients and logits, computed where each layer's activations still fit the CPU's cache
            (``benchmarks/reward_training_efficiency.py``). ADT and SURF, whose losses need the whole
            minibatch at once, always take it in one pass. 0: the trainer before the chunking, each
            minibatch in one pass and the judging pass 512 pairs at a time.
    """

    def __init__(
        self,
        model: RewardEnsemble,
        discriminator: Discriminator,
        generator: torch.Generator,
        learning_rate: float = 3e-4,
        batch_size: int = 128,
        max_epochs: int = 50,
        min_epochs: int = 15,
        stop_accuracy: float = 0.98,
        warmup_epochs: int = 0,
        budget_epochs: int = 0,
        first_session_flips: bool = True,
        loss: str = "ce",
        tce_order: int = 4,
        smoothing: float = 0.1,
        adt: bool = False,
        adt_drop_rate: float = 0.003,
        adt_drop_max: float = 0.3,
        surf: SURF | None = None,
        chunk_pairs: int = 32,
        reset_dead_members: bool = False,
        dead_saturated_share: float = 0.9,
    ) -> None:
        if chunk_pairs < 0:
            raise ValueError(f"chunk_pairs must be >= 0 (0: the whole minibatch), got {chunk_pairs}")
        self.model, self.discriminator, self.generator = model, discriminator, generator
        self.chunk_pairs = chunk_pairs
        self.optimizer = torch.optim.Adam(model.parameters(), lr=learning_rate)
        self.batch_size, self.max_epochs, self.min_epochs = batch_size, max_epochs, min_epochs
        self.stop_accuracy, self.loss, self.tce_order, self.smoothing = (
            stop_accuracy,
            loss,
            tce_order,
            smoothing,
        )
        self.adt, self.adt_drop_rate, self.adt_drop_max = adt, adt_drop_rate, adt_drop_max
        self.surf = surf
        self.learning_rate, self.warmup_epochs = learning_rate, warmup_epochs
        self.budget_epochs, self.first_session_flips = budget_epochs, first_session_flips
        self.epochs = 0
        """Reward-training epochs so far in the run: the ``t`` of beta_t, ADT's schedule and the warm-up."""
        self.sessions = 0
        """Sessions that trained (ran at least one epoch) so far in the run."""
        self.reset_dead, self.dead_saturated_share = reset_dead_members, dead_saturated_share
        self.ln2_epochs = np.zeros(model.ensemble_size, dtype=np.int64)
        """Per member, the epochs in a row (up to the last) whose loss was within 1e-3 of ln 2."""

    def warmup_factor(self, epoch: int) -> float:
        """The learning rate's multiplier at run-wide epoch ``epoch``: ``min(1, epoch / warmup_epochs)``."""
        return min(1.0, epoch / self.warmup_epochs) if self.warmup_epochs > 0 else 1.0

    def _set_learning_rate(self) -> float:
        """Set the optimiser's rate for the next epoch (``self.epochs``); returns it."""
        rate = self.learning_rate * self.warmup_factor(self.epochs)
        for group in self.optimizer.param_groups:
            group["lr"] = rate
        return rate

    def warm_start_step(
        self, obs: torch.Tensor, act: torch.Tensor, target: torch.Tensor, scale: float = 0.5
    ) -> float:
        """One Adam step of the members' summed ``scale * mean (r_hat(s, a) - target)^2``; the mean loss.

        Args:
            obs: float ``(B, obs_dim)``.
            act: float ``(B, act_dim)``.
            target: float ``(B,)``: the regression target (:mod:`rime_agent.warm_start`).
            scale: 1 for the official loss (``F.mse_loss`` summed over members), 0.5 for the paper's.
        """
        self.model.train()
        per_member = scale * (self.model(obs, act) - target).pow(2).mean(dim=1)
        self.optimizer.zero_grad()
        per_member.sum().backward()
        self.optimizer.step()
        return float(per_member.detach().mean())

    def train_session(self, data: PreferenceDataset) -> SessionStats:
        """Train until the stopping rule holds or the fixed budget is spent; ``data``: every label so far."""
        n = len(data)
        nothing = np.zeros(n, dtype=bool)
        stats = SessionStats(0, math.nan, math.nan, nothing, nothing, math.nan, math.nan, 0.0)
        if n == 0:  # every label so far was skipped: no epoch runs, so the schedules (beta_t, ADT) wait
            return stats
        labels = torch.as_tensor(data.labels)
        flip = self.first_session_flips or self.sessions > 0
        budget = math.ceil(self.budget_epochs * n / self.batch_size) if self.budget_epochs > 0 else None
        epochs = self.max_epochs if budget is None else budget  # a pass has at least one minibatch
        trajectory: list[EpochStats] = []
        trained = resets = 0  # minibatches and member resets this session
        for epoch in range(epochs):
            tau = rho = uncertainty = beta = math.nan
            used, flipped, targets = torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool), labels
            if self.discriminator.active:
                logits = self.model.pair_logits(data.pairs, self.chunk_pairs or _UNCHUNKED_JUDGING)
                selection = self.discriminator.judge(logits, labels, self.epochs, flip)
                used, flipped = selection.used, selection.flipped
                beta, rho, uncertainty = selection.beta, selection.rho, selection.uncertainty
                tau = selection.tau_lower if self.discriminator.use_lower else math.nan
                targets = training_labels(labels, flipped)
            drop = (
                losses.adt_drop_fraction(self.epochs, self.adt_drop_rate, self.adt_drop_max)
                if self.adt
                else 0.0
            )
            rate = self._set_learning_rate()
            batches = None if budget is None else budget - trained
            accuracy, loss, kept, done, member_losses = self._epoch(
                data, used.nonzero().squeeze(1), targets, drop, batches
            )
            trained += done
            if self.reset_dead:
                resets += self._reset(self.dead_members(data, member_losses))
            trajectory.append(
                EpochStats(self.epochs, tau, rho, uncertainty, beta, rate, int((used & ~flipped).sum()),
                           int(flipped.sum()), accuracy, loss, done)
            )  # fmt: skip
            self.epochs += 1
            self._set_learning_rate()  # as a scheduler stepped after the epoch: MRN's steps between sessions
            stats = SessionStats(epoch + 1, accuracy, loss, kept, flipped.numpy(), tau, beta, drop)
            if budget is None and accuracy > self.stop_accuracy and epoch + 1 >= self.min_epochs:
                break
            if budget is not None and trained >= budget:
                break
        self.sessions += 1
        return dataclasses.replace(stats, trajectory=tuple(trajectory), member_resets=resets)

    def dead_members(self, data: PreferenceDataset, member_losses: np.ndarray) -> np.ndarray:
        """Which members are dead after an epoch whose per-member mean losses were ``member_losses``.

        Dead: tanh's slope is under 0.01 on more than ``dead_saturated_share`` of the labelled steps, or
        this epoch and the one before had the member's loss within 1e-3 of ln 2 (every logit 0: the
        member predicts nothing, and its gradient cannot bring it back).

        Returns:
            bool ``(E,)``.
        """
        near = np.abs(member_losses - math.log(2.0)) < LN2_TOLERANCE
        self.ln2_epochs = np.where(near, self.ln2_epochs + 1, 0)
        obs0, act0, obs1, act1 = data.pairs
        obs = np.concatenate([obs0.reshape(-1, obs0.shape[-1]), obs1.reshape(-1, obs1.shape[-1])])
        act = np.concatenate([act0.reshape(-1, act0.shape[-1]), act1.reshape(-1, act1.shape[-1])])
        saturated = self.model.saturated_shares(obs, act)
        return (saturated > self.dead_saturated_share) | (self.ln2_epochs >= 2)

    def _reset(self, dead: np.ndarray) -> int:
        """Re-initialise the ``dead`` members' weights (from the trainer's generator) and Adam state."""
        for member in np.flatnonzero(dead):
            module = self.model.members[int(member)]
            reinit_(module, self.generator)
            for parameter in module.parameters():
                self.optimizer.state.pop(parameter, None)
            self.ln2_epochs[member] = 0
        return int(dead.sum())

    def _epoch(
        self,
        data: PreferenceDataset,
        index: torch.Tensor,
        targets: torch.Tensor,
        drop: float,
        max_batches: int | None = None,
    ) -> tuple[float, float, np.ndarray, int]:
        """One pass of every member over its own permutation of ``index`` (cut after ``max_batches``).

        Returns:
            Accuracy, mean loss, the kept mask, the number of minibatches trained and each member's mean
            loss ``(E,)``.
        """
        self.model.train()
        kept = np.zeros(len(data), dtype=bool)
        m, members = len(index), self.model.ensemble_size
        if m == 0:
            return math.nan, math.nan, kept, 0, np.full(members, math.nan)
        order = torch.stack([index[torch.randperm(m, generator=self.generator)] for _ in range(members)])
        correct = counted = 0
        total_loss, batches = 0.0, 0
        summed = torch.zeros(members)
        obs0, act0, obs1, act1 = data.pairs
        device = self.model.device
        starts = range(0, m, self.batch_size)
        whole = drop > 0 or self.surf is not None or self.chunk_pairs == 0  # ADT and SURF: one pass
        chunk = self.batch_size if whole else self.chunk_pairs
        for start in starts if max_batches is None else starts[:max_batches]:
            idx = order[:, start : start + self.batch_size]  # (E, B)
            rows = idx.numpy()
            crop = (None, None) if self.surf is None else self.surf.crop(idx.shape, self.generator)

            def returns(
                obs: np.ndarray, act: np.ndarray, crop: torch.Tensor | None, rows: np.ndarray = rows
            ) -> tuple[torch.Tensor, torch.Tensor]:
                """Each member's returns of its own minibatch, ``(E, B)``: trained on, and scored.

                With SURF the first is over the cropped steps and the second over the queried centre
                (what the teacher labelled), so that the stopping accuracy is not lowered by the crops.
                """
                x = torch.from_numpy(obs[rows]).to(device), torch.from_numpy(act[rows]).to(device)
                if crop is None:
                    summed = self.model.forward_each(*x).sum(dim=-1)  # (E, B)
                    return summed, summed
                return self.surf.returns(self.model, *x, crop.to(device), centre=True)  # type: ignore

            width = idx.shape[1]
            self.optimizer.zero_grad()
            member_loss = torch.zeros(members, device=device)
            for low in range(0, width, chunk):
                part = rows[:, low : low + chunk]
                trained1, scored1 = returns(obs1, act1, crop[1], part)
                trained0, scored0 = returns(obs0, act0, crop[0], part)
                logits = trained1 - trained0
                y = targets[idx[:, low : low + chunk]].to(device)
                per_sample = losses.preference_loss(self.loss, logits, y, self.tce_order, self.smoothing)
                if drop > 0:  # one pass (whole): the mask ranks the minibatch's losses
                    with torch.no_grad():
                        keep = losses.adt_keep_mask(losses.cross_entropy(logits, y), drop)
                    kept[part[0][keep[0].cpu().numpy()]] = True
                    part_loss = (per_sample * keep).sum(dim=1) / keep.sum(dim=1).clamp_min(1)
                else:  # the chunks' sums over the minibatch's width: its mean
                    kept[part[0]] = True
                    part_loss = per_sample.sum(dim=1) / width
                if self.surf is not None:  # one pass (whole)
                    unlabelled = self.surf.unlabelled_loss(self.model, self.batch_size, self.generator)
                    part_loss = part_loss + self.surf.config.loss_weight * unlabelled
                part_loss.sum().backward()
                member_loss += part_loss.detach()
                c, k = losses.hard_accuracy((scored1 - scored0).detach(), y)
                correct, counted = correct + c, counted + k
            self.optimizer.step()
            total_loss, batches = total_loss + float(member_loss.mean()), batches + 1
            summed += member_loss.cpu()
        accuracy = correct / counted if counted else math.nan  # only ties: no evidence to stop on
        return accuracy, total_loss / batches, kept, batches, (summed / batches).numpy()

    def state_dict(self) -> dict[str, Any]:
        """Model, optimiser (with its warmed-up learning rate), discriminator, counts and generator state."""
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "discriminator": self.discriminator.state_dict(),
            "epochs": self.epochs,
            "sessions": self.sessions,
            "generator": self.generator.get_state(),
            "ln2_epochs": torch.from_numpy(self.ln2_epochs.copy()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.discriminator.load_state_dict(state["discriminator"])
        self.epochs = int(state["epochs"])
        self.sessions = int(state["sessions"])
        self.generator.set_state(state["generator"])
        if "ln2_epochs" in state:  # checkpoints from before the guard have none
            self.ln2_epochs = np.asarray(state["ln2_epochs"], dtype=np.int64).copy()


def build_reward_learner(
    config: RIMEConfig, obs_dim: int, act_dim: int, generator: torch.Generator, surf: SURF | None = None
) -> tuple[RewardEnsemble, RewardTrainer]:
    """The reward ensemble and its trainer (with the discriminator, and SURF's loss if given).

    The agent builds its reward learning with this, and so does ``benchmarks/reward_robustness.py``,
    so that the benchmark trains exactly what the agent trains.
    """
    r, d = config.reward, config.denoise
    model = RewardEnsemble(
        obs_dim, act_dim, r.ensemble_size, r.hidden_dim, r.hidden_layers, generator=generator
    )
    discriminator = Discriminator(
        d.alpha, d.beta_max, d.beta_min, d.beta_decay, d.tau_upper, d.lower_bound, d.upper_bound, d.rho_ema,
        semantics=d.semantics, uncertainty_cap=d.uncertainty_cap,
    )  # fmt: skip
    budget = config.surf.budget_epochs if config.surf.enabled else 0
    trainer = RewardTrainer(
        model, discriminator, generator, r.learning_rate, r.batch_size, r.max_epochs, r.min_epochs,
        r.stop_accuracy, loss=r.loss, tce_order=r.tce_order, smoothing=r.smoothing, adt=d.adt,
        adt_drop_rate=d.adt_drop_rate, adt_drop_max=d.adt_drop_max, surf=surf,
        warmup_epochs=r.warmup_epochs or 0, budget_epochs=budget or 0,
        first_session_flips=d.first_session_flips, reset_dead_members=r.reset_dead_members,
        dead_saturated_share=r.dead_saturated_share,
    )  # fmt: skip
    return model, trainer

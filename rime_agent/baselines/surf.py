"""SURF (Park et al., ICLR 2022): semi-supervised reward learning with temporal cropping.

What SURF adds to PEBBLE (as in the official code, ``reward_model_semi_dataaug.py``):

- Every queried segment is stored with ``margin`` steps before and after it (50 + 2 x 5 = 60 steps); the
  teacher labels the queried central 50 steps, as in the official code.
- Each feedback session also draws ``unlabelled_ratio`` unlabelled pairs per label asked, from the same
  recent episodes as the queries. They are kept as replay-buffer positions (:class:`UnlabelledPairs`),
  not copied, and dropped once the buffer overwrites them.
- Every reward minibatch crops both segments of each pair to one random length in ``H +- crop_range``
  (45 to 55), at independent offsets (:func:`crop_masks`), and adds, per ensemble member,
  ``lambda * mean(mask * CE(cropped logits, pseudo-label))`` over ``mu`` times as many unlabelled pairs.
  Each member pseudo-labels with its own prediction on the uncropped central window, and ``mask`` keeps
  the pairs with ``max(p, 1 - p) >= tau`` (:func:`pseudo_labels`). The mean runs over the whole
  unlabelled batch, so unconfident pairs count as zeros.
- Each session trains a fixed number of minibatches, ``ceil(budget_epochs * labels / 128)``, with no
  early stop (``train_SURF.py``; ``surf.budget_epochs`` is the run script's ``reward_update``, 1000 on
  DMControl and 20 on Meta-World); :class:`rime_agent.reward_training.RewardTrainer` runs it.

Example:
    >>> import torch
    >>> from rime_agent.baselines.surf import crop_masks, pseudo_labels
    >>> m0, m1 = crop_masks((4,), 60, 45, 55, torch.Generator().manual_seed(0))
    >>> bool(((m0.sum(-1) == m1.sum(-1)) & (m0.sum(-1) >= 45) & (m0.sum(-1) <= 55)).all())
    True
    >>> pseudo_labels(torch.tensor([5.0, -5.0, 0.1]), threshold=0.99)
    (tensor([1., 0., 1.]), tensor([ True,  True, False]))
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from rime_agent.losses import cross_entropy

if TYPE_CHECKING:
    from rime_agent.buffer import PbRLReplayBuffer
    from rime_agent.config import SURFConfig
    from rime_agent.reward_model import RewardEnsemble


def crop_masks(
    shape: tuple[int, ...], length: int, crop_min: int, crop_max: int, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Masks of the steps each pair's two segments keep after cropping.

    Args:
        shape: The pairs' shape, e.g. ``(members, batch)``.
        length: Steps of the stored segments.
        crop_min: Fewest steps kept.
        crop_max: Most steps kept (at most ``length``).
        generator: Draws the lengths and offsets.

    Returns:
        Two float ``(*shape, length)`` masks of 0/1: one length per pair, the two offsets independent.
    """
    if not 0 < crop_min <= crop_max <= length:
        raise ValueError(f"crop lengths {crop_min}..{crop_max} must lie in 1..{length}")
    kept = torch.randint(crop_min, crop_max + 1, shape, generator=generator)
    steps = torch.arange(length)

    def mask() -> torch.Tensor:
        start = (torch.rand(shape, generator=generator) * (length - kept + 1)).floor().long()
        return ((steps >= start[..., None]) & (steps < (start + kept)[..., None])).float()

    return mask(), mask()


def pseudo_labels(logits: torch.Tensor, threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Hard labels (1.0 where the second segment is preferred) and the mask ``max(p, 1 - p) >= threshold``."""
    p = torch.sigmoid(logits)
    return (p > 0.5).float(), torch.maximum(p, 1.0 - p) >= threshold


class UnlabelledPairs:
    """Unlabelled segment pairs, named by the absolute replay index of their first transition.

    Args:
        buffer: The agent's replay buffer (its rows are read when a batch is drawn).
        length: Steps per segment.
    """

    def __init__(self, buffer: PbRLReplayBuffer, length: int) -> None:
        self.buffer, self.length = buffer, length
        self.starts = np.zeros((0, 2), dtype=np.int64)
        """int64 ``(N, 2)``: absolute indices (``buffer.added`` numbering) of both segments' first steps."""

    def __len__(self) -> int:
        return len(self.starts)

    def add(self, positions0: np.ndarray, positions1: np.ndarray) -> None:
        """Append pairs given as positions into ``buffer.chronological()`` (oldest first), ``(C,)`` each."""
        first = self.buffer.added - len(self.buffer)
        new = np.stack([first + np.asarray(positions0), first + np.asarray(positions1)], axis=1)
        self.starts = np.concatenate([self.starts, new.astype(np.int64)])
        self.prune()

    def prune(self) -> None:
        """Drop the pairs whose transitions the buffer has overwritten."""
        oldest = self.buffer.added - self.buffer.buffer_size
        self.starts = self.starts[(self.starts >= oldest).all(axis=1)]

    def sample(self, shape: tuple[int, ...], generator: torch.Generator) -> tuple[np.ndarray, ...]:
        """``(obs0, act0, obs1, act1)`` of uniformly drawn pairs, each ``(*shape, length, dim)`` float32."""
        pick = torch.randint(len(self.starts), shape, generator=generator).numpy()
        steps = np.arange(self.length)
        out = []
        for side in (0, 1):
            rows = (self.starts[pick, side][..., None] + steps) % self.buffer.buffer_size
            out += [self.buffer.observations[rows, 0], self.buffer.actions[rows, 0]]
        return tuple(out)

    def state_dict(self) -> dict[str, Any]:
        """The stored pairs."""
        return {"starts": torch.from_numpy(self.starts.copy())}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.starts = state["starts"].numpy().astype(np.int64)


class SURF:
    """SURF's two additions to one reward minibatch: cropping, and the pseudo-label loss.

    Args:
        config: The ``surf`` section (resolved: ``threshold`` set).
        pool: The unlabelled pairs.
    """

    def __init__(self, config: SURFConfig, pool: UnlabelledPairs) -> None:
        if config.threshold is None:
            raise ValueError("surf.threshold must be resolved before SURF is built")
        segment = pool.length - 2 * config.margin
        if config.crop_range >= segment:
            raise ValueError(
                f"surf.crop_range={config.crop_range} must be below the segment length {segment}"
            )
        self.config, self.pool, self.threshold = config, pool, config.threshold
        self.crop_lengths = (segment - config.crop_range, segment + config.crop_range)
        self.confident = float("nan")
        """Fraction of the last unlabelled batch that passed the threshold (a diagnostic)."""

    @property
    def centre(self) -> slice:
        """The steps of a stored segment that were queried (what the teacher labelled)."""
        return slice(self.config.margin, self.pool.length - self.config.margin)

    def crop(self, shape: tuple[int, ...], generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`crop_masks` for pairs of ``shape`` with this config's lengths."""
        return crop_masks(shape, self.pool.length, *self.crop_lengths, generator)

    def returns(
        self, model: RewardEnsemble, obs: torch.Tensor, act: torch.Tensor, crop: torch.Tensor, centre: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Each member's returns of its own segments over the kept steps, and over the queried centre.

        Only the kept steps go through the members with gradients (a pair with no kept step costs
        nothing); with ``centre`` the centre's other steps are evaluated without, so the second return
        (detached) scores the first's pairs at little extra cost.

        Args:
            model: The reward ensemble.
            obs: ``(E, B, length, obs_dim)``: member ``e`` evaluates ``obs[e]``.
            act: ``(E, B, length, act_dim)``.
            crop: ``(E, B, length)`` 0/1 masks of the kept steps (:meth:`crop`).
            centre: Whether to return the centre's returns too.

        Returns:
            ``(E, B)`` returns over the kept steps (with gradients) and ``(E, B)`` over the centre (without;
            ``None`` unless ``centre``).
        """
        members, batch, length = crop.shape
        in_centre = torch.zeros(length, dtype=torch.bool, device=crop.device)
        in_centre[self.centre] = True
        cropped, central = [], []
        for e in range(members):
            kept = crop[e].bool()
            pair, step = kept.nonzero(as_tuple=True)
            rewards = model.member_rewards(e, obs[e, pair, step], act[e, pair, step])
            zeros = torch.zeros(batch, device=rewards.device)
            cropped.append(zeros.index_add(0, pair, rewards))
            if not centre:
                continue
            with torch.no_grad():
                shared = in_centre[step]
                summed = zeros.index_add(0, pair[shared], rewards[shared])
                rest_pair, rest_step = (in_centre & ~kept).nonzero(as_tuple=True)
                rest = model.member_rewards(e, obs[e, rest_pair, rest_step], act[e, rest_pair, rest_step])
                central.append(summed.index_add(0, rest_pair, rest))
        return torch.stack(cropped), (torch.stack(central) if centre else None)

    def unlabelled_loss(self, model: RewardEnsemble, batch: int, generator: torch.Generator) -> torch.Tensor:
        """Each member's pseudo-label loss on its own ``mu * batch`` unlabelled pairs: ``(E,)``.

        ``batch`` is the configured reward batch (128), whatever the labelled minibatch's size, as the
        official ``train_batch_size * mu``.

        The pseudo-labels come from a gradient-free pass over the central windows; only the confident
        pairs' kept steps then go through the members with gradients (the others' loss is zero, so the
        value and the gradient are those of the masked mean over the whole batch, at a fraction of the cost:
        on Walker 15-55% of the pairs pass 0.99).
        """
        members = model.ensemble_size
        if len(self.pool) == 0:
            return torch.zeros(members, device=model.device)
        shape = (members, self.config.mu * batch)
        pairs = self.pool.sample(shape, generator)
        obs0, act0, obs1, act1 = (torch.from_numpy(a).to(model.device) for a in pairs)
        centre = self.centre
        r0 = model.predict_each(obs0[:, :, centre], act0[:, :, centre]).sum(-1)
        r1 = model.predict_each(obs1[:, :, centre], act1[:, :, centre]).sum(-1)
        labels, confident = pseudo_labels(r1 - r0, self.threshold)
        m0, m1 = (m.to(model.device) * confident[..., None] for m in self.crop(shape, generator))
        self.confident = float(confident.float().mean())
        cropped1, _ = self.returns(model, obs1, act1, m1, centre=False)
        cropped0, _ = self.returns(model, obs0, act0, m0, centre=False)
        return (cross_entropy(cropped1 - cropped0, labels) * confident).sum(dim=1) / shape[1]

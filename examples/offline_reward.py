"""Learn a reward offline from a generated preference dataset, and score it on held-out pairs.

1. ``pbrl_envs.datasets.generate``: a SAC snapshot (with action noise, for varied behaviour) rolled out on
   Walker-walk, pairs of its segments labelled by the Mistake teacher (30% of the labels flipped), written as
   a Minari dataset plus the noisy pairs, all from one seed.
2. A Bradley-Terry reward model (an MLP on (observation, action), summed over a segment) is trained on the
   noisy labels of 80% of the pairs, read back with ``load_dataset`` as any offline PbRL code would.
3. Held-out agreement: on the other 20%, how often the learned reward prefers the segment the rational
   (noise-free) label prefers, ties left out. The rational labels are evaluation-only keys, read with
   ``include_truth=True`` for this step alone.

    python examples/offline_reward.py                        # ~20 s on one core
    python examples/offline_reward.py --pairs 400 --episodes 3 --epochs 30   # a quick look
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pbrl_envs.datasets import OfflineSpec, generate, load_dataset

SNAPSHOT = (
    Path(__file__).resolve().parents[1]
    / "benchmarks/results/reward_robustness/cache/snapshots/Walker-walk_sac_8000.npz"
)


def segment_returns(model: nn.Module, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``(N,)``: the model's reward summed over each segment of ``(N, H, dim)`` inputs."""
    return model(torch.cat([observations, actions], dim=-1)).squeeze(-1).sum(dim=-1)


def train_reward(data: dict[str, np.ndarray], rows: np.ndarray, epochs: int, seed: int) -> nn.Module:
    """A Bradley-Terry reward MLP fitted to the labels of ``rows`` (skipped pairs left out)."""
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # nn.Linear's initialisation draws from the default generator
    rows = rows[~np.isnan(data["labels"][rows])]
    tensors = [
        torch.as_tensor(data[k][rows]) for k in ("observations0", "actions0", "observations1", "actions1")
    ]
    labels = torch.as_tensor(data["labels"][rows])
    width = tensors[0].shape[-1] + tensors[1].shape[-1]
    model = nn.Sequential(nn.Linear(width, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 1))
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-4)
    for _ in range(epochs):
        for batch in torch.randperm(len(rows), generator=generator).split(64):
            logits = segment_returns(model, tensors[2][batch], tensors[3][batch]) - segment_returns(
                model, tensors[0][batch], tensors[1][batch]
            )
            loss = nn.functional.binary_cross_entropy_with_logits(logits, labels[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    return model


def agreement(model: nn.Module, data: dict[str, np.ndarray], rows: np.ndarray, rational: np.ndarray) -> float:
    """How often the model prefers the rationally preferred segment of ``rows`` (ties left out)."""
    rows = rows[rational[rows] != 0.5]
    with torch.no_grad():
        first, second = (
            segment_returns(model, torch.as_tensor(data[f"observations{s}"][rows]),
                            torch.as_tensor(data[f"actions{s}"][rows]))
            for s in "01"
        )  # fmt: skip
    return float(((second > first).numpy() == (rational[rows] == 1)).mean())


def main() -> None:
    """Generate, train, score; print the held-out agreement."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2000, help="labelled pairs (80%% train, 20%% held out)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes of the snapshot policy")
    parser.add_argument("--teacher", default="mistake0.3", help="teacher spec")
    parser.add_argument("--epochs", type=int, default=60, help="training epochs of the reward model")
    parser.add_argument("--seed", type=int, default=0, help="seed of the dataset and of the training")
    parser.add_argument("--out", type=Path, help="where the dataset goes (default: a temporary folder)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    started = time.perf_counter()
    spec = OfflineSpec(
        "Walker-walk", teacher=args.teacher, policy=str(SNAPSHOT), action_noise=0.3, num_pairs=args.pairs,
        episodes=args.episodes, seed=args.seed, include_truth=True,
    )  # fmt: skip
    made = generate(spec, args.out or tempfile.mkdtemp())
    data = load_dataset(made.pairs_path)  # what a learner sees: no evaluation-only keys
    rational = load_dataset(made.pairs_path, include_truth=True)["eval_rational_labels"]
    print(f"dataset: {made.dataset_id}, {made.steps} steps, {len(data['labels'])} pairs, "
          f"{100 * made.corrupted:.1f}% of the labels corrupted ({made.pairs_path})")  # fmt: skip

    order = np.random.default_rng(args.seed).permutation(len(data["labels"]))
    cut = int(0.8 * len(order))
    train, held_out = order[:cut], order[cut:]
    model = train_reward(data, train, args.epochs, args.seed)
    decided = held_out[rational[held_out] != 0.5]
    noisy = float((data["labels"][decided] == rational[decided]).mean())
    print(f"held-out agreement with the rational labels: {agreement(model, data, held_out, rational):.3f} "
          f"over {len(decided)} pairs (the noisy labels themselves: {noisy:.3f}); "
          f"{time.perf_counter() - started:.0f} s")  # fmt: skip


if __name__ == "__main__":
    main()

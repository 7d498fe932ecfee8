"""How close reward training runs to the machine's matrix-multiply rate (issue 17's performance question).

Issue 17 asks, where reward training takes more than a third of a cell, to make it cheaper without changing
what it computes (batch the members, chunk the passes without gradients, reuse features). This measures
how much room there is: one feedback session of the agent's own ``RewardTrainer`` (the RIME discriminator
on, the cpu preset resolved for ``--task``, built and warmed up by ``benchmarks/session_cost.py``), on
``--labels`` synthetic pairs of the task's shapes, timed epoch by epoch, against a plain float32
``(6400, 256) @ (256, 256)`` matrix product in the same process and thread. It prints

- the session's effective rate: the floating-point work an epoch must do (the judging forward pass over
  every pair, then forward and backward over the pairs it trains on: ~3x a forward pass, the first
  layer's input gradient not needed) divided by its time;
- the matrix product's rate, and their ratio (1.0: the epoch runs at the speed of its matrix products);
- the share of the epoch each kind of operation takes (torch.profiler): what a rewrite that computes the
  same could still remove is what is not matrix products;
- before/after, in the same run: the session's time with ``chunk_pairs`` 0 (the trainer before the
  chunking: each minibatch in one forward-and-backward pass, the judging pass 512 pairs at a time) and
  with each ``--chunks`` size (minibatch and judging pass in chunks of that many pairs), taken in turn,
  and each one's speed-up over the trainer before.

One torch thread, as the runner's cells. Run it beside what else runs on the machine: the ratio is
measured in one process, so contention affects both sides alike.

    python benchmarks/reward_training_efficiency.py --task Quadruped-walk \\
        --out benchmarks/results/reward_training_efficiency.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from session_cost import warmed_up_learner
from torch import nn
from torch.profiler import ProfilerActivity, profile

from pbrl_envs.benchmark.cell import provenance, write_json
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_training import RewardTrainer

HIDDEN = 256
"""Width of the timed matrix product: the reward network's hidden layers."""


def matmul_rate(repetitions: int) -> float:
    """GFLOP/s of a float32 ``(6400, 256) @ (256, 256)`` product: a hidden layer of a 128-pair minibatch."""
    x, w = torch.randn(6400, HIDDEN), torch.randn(HIDDEN, HIDDEN)
    for _ in range(3):
        x @ w
    start = time.perf_counter()
    for _ in range(repetitions):
        x @ w
    return repetitions * 2 * 6400 * HIDDEN * HIDDEN / (time.perf_counter() - start) / 1e9


def epoch_flops(members: nn.ModuleList, judged: int, trained: int, length: int) -> float:
    """The floating-point work of one epoch, all members: the judging forward pass over ``judged`` pairs,
    then forward and backward over the ``trained`` ones."""
    total = 0.0
    for member in members:
        shapes = [(m.in_features, m.out_features) for m in member.modules() if isinstance(m, nn.Linear)]
        forward = sum(2 * i * o for i, o in shapes)  # per transition
        backward = 2 * forward - 2 * shapes[0][0] * shapes[0][1]  # no input gradient of the first layer
        total += 2 * length * (judged * forward + trained * (forward + backward))
    return total


def chunk_comparison(
    trainer: RewardTrainer, data: PreferenceDataset, chunks: list[int], repetitions: int
) -> dict[int, float]:
    """Median seconds of a session at each ``chunk_pairs``, the sizes taken in turn ``repetitions`` times.

    The trainer keeps training between the sessions (the time of an epoch does not depend on the weights);
    its own chunk size is restored afterwards.
    """
    own, times = trainer.chunk_pairs, {c: [] for c in chunks}
    for _ in range(repetitions):
        for chunk in chunks:
            trainer.chunk_pairs = chunk
            start = time.perf_counter()
            trainer.train_session(data)
            times[chunk].append(time.perf_counter() - start)
    trainer.chunk_pairs = own
    return {c: float(np.median(t)) for c, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="Quadruped-walk")
    parser.add_argument("--labels", type=int, default=1024)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunks", type=int, nargs="*", default=[16, 32, 64],
                        help="chunk_pairs to time against 0 (before)")  # fmt: skip
    parser.add_argument("--repetitions", type=int, default=3, help="sessions timed per chunk size")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, trainer, data = warmed_up_learner(args.task, "rime", args.labels, 1, args.seed)
    n, length = len(data), data.shapes["obs0"][0]
    seconds, rates, trained = [], [], []
    for _ in range(args.epochs):  # matrix product and epoch in turn, so that both see the same machine
        rates.append(matmul_rate(40))
        start = time.perf_counter()
        stats = trainer.train_session(data)
        seconds.append(time.perf_counter() - start)
        trained.append(int(stats.used.sum()))
    epoch = float(np.median(seconds))
    effective = epoch_flops(model.members, n, int(np.median(trained)), length) / epoch / 1e9
    chunk_seconds = chunk_comparison(trainer, data, [0, *args.chunks], args.repetitions)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        trainer.train_session(data)
    total = sum(e.self_cpu_time_total for e in prof.key_averages())
    shares = {e.key: e.self_cpu_time_total / total for e in prof.key_averages()}
    products = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
    matmuls = sum(v for k, v in shares.items() if k in products)
    top = dict(sorted(shares.items(), key=lambda kv: -kv[1])[:8])
    result = {
        "command": "python " + " ".join(sys.argv),
        "task": args.task, "labels": n, "trained_per_epoch": trained, "segment_length": length,
        "input_dim": model.obs_dim + model.act_dim, "members": len(model.members), "epoch_seconds": seconds,
        "ms_per_label_epoch": 1000 * epoch / n, "effective_gflops": effective,
        "matmul_gflops": float(np.median(rates)), "ratio_to_matmul": effective / float(np.median(rates)),
        "matmul_share": matmuls, "top_operations_share": top, "default_chunk_pairs": trainer.chunk_pairs,
        "chunk_session_seconds": {str(c): v for c, v in chunk_seconds.items()},
        "chunk_speedup": {str(c): chunk_seconds[0] / v for c, v in chunk_seconds.items()},
        "provenance": provenance(),
    }  # fmt: skip
    print(f"{args.task}: {n} labels, {1000 * epoch / n:.2f} ms per label-epoch; reward training "
          f"{effective:.0f} GFLOP/s against the matrix product's {np.median(rates):.0f} (ratio "
          f"{result['ratio_to_matmul']:.2f}); matrix products {matmuls:.0%} of the epoch")  # fmt: skip
    for name, share in top.items():
        print(f"  {name:40s} {share:6.1%}")
    for chunk, seconds in chunk_seconds.items():
        speedup = chunk_seconds[0] / seconds
        print(f"chunk_pairs {chunk:3d}: {seconds:.2f} s a session, {speedup:.3f}x the trainer before")
    if args.out:
        write_json(args.out, result)


if __name__ == "__main__":
    main()

"""RIME in a few minutes: train on Walker-walk with a 30%-mistake teacher and show what the denoiser did.

Trains the reference RIME agent with the ``demo`` preset (15k steps, 500 noisy labels in 5 sessions),
then prints one row per feedback session (the discriminator's threshold, how much it trusted and
flipped, and, read from the env's evaluation-only feedback log, how clean its trusted set was and how
often its flips undid a real mistake), the evaluation returns, and where the time went. The learning
curve is written to ``RUN_DIR/curve.png``.

    python examples/rime_demo.py [--env PbRL/Walker-walk-mistake0.3-v0] [--algo rime] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

import pbrl_envs  # noqa: F401  (registers the ids)
from rime_agent import ALGORITHMS, RIME, RIMEConfig


def percent(text: str) -> str:
    """A 0..1 fraction from a CSV cell as a percentage (``-`` when empty)."""
    return f"{100 * float(text):5.1f}%" if text else "    -"


def main() -> None:
    """Train, then print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--algo", default="rime", choices=list(ALGORITHMS))
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-dir", type=Path, default=None)
    args = parser.parse_args()
    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="rime_demo_"))

    agent = RIME(args.env, RIMEConfig.preset(args.preset, algo=args.algo), seed=args.seed, run_dir=run_dir)
    cfg = agent.config
    print(
        f"{args.algo} on {args.env}: {cfg.run.total_steps} steps, pre-training until step "
        f"{agent.pretrain_end}, {cfg.feedback.total} labels ({cfg.feedback.per_session} every "
        f"{cfg.feedback.every} steps), SAC {list(cfg.sac.net_arch)}, seed {args.seed}"
    )
    agent.learn()

    with (run_dir / "sessions.csv").open(newline="") as f:
        sessions = list(csv.DictReader(f))
    print("\nsession  step  labels  tau_lower  trusted  flipped  precision  recall  flip acc  agreement")
    for s in sessions:
        tau = f"{float(s['tau_lower']):9.3f}" if s["tau_lower"] else "        -"
        trust, flip = percent(s["trusted_frac"]), percent(s["flipped_frac"])
        quality = (
            f"{percent(s['trust_precision'])}  {percent(s['trust_recall'])}    {percent(s['flip_accuracy'])}"
        )
        row = f"{s['session']:>7} {s['step']:>5} {s['labels']:>7} {tau}   {trust}  {flip}     {quality}"
        print(f"{row}     {percent(s['rational_agreement'])}")
    noise = sessions[-1]["label_noise"] if sessions else ""
    print(f"(labels corrupted by the teacher: {percent(noise).strip()}; precision: clean share of trusted)")

    summary = json.loads((run_dir / "summary.json").read_text())
    with (run_dir / "evaluations.csv").open(newline="") as f:
        evaluations = list(csv.DictReader(f))
    episodes = cfg.run.eval_episodes
    print(f"\nevaluation ({summary['metric']}, {episodes} deterministic episodes on a separate env)")
    for e in evaluations:
        print(f"  step {int(e['step']):>6}: {float(e['value']):8.1f}")
    seconds = summary["seconds"]
    total = sum(seconds.values())
    print(
        "\ntime: "
        + ", ".join(f"{k} {v:.0f}s" for k, v in seconds.items() if v >= 0.5)
        + f" (total {total:.0f}s)"
    )
    print(f"learning curve: {run_dir / 'curve.png'}\nrun directory:  {run_dir}")


if __name__ == "__main__":
    main()

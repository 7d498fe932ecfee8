"""Answers/s of ``pbrl-label serve`` under bursts of simultaneous answers, and how many are lost.

The server runs as its own process (``python -m pbrl_envs.human.cli serve --port 0``), as labellers meet
it. Each round, ``--clients`` threads wait at a barrier and then each POST one answer to ``/api/label``
on a fresh connection at the same instant (a burst); the round ends when every answer is stored or has
failed. A failed answer is one whose connection was refused or reset, or that got no 200: with the
standard library's ``http.server`` (listen backlog 5) some answers of a 16-answer burst are reset by the
kernel. Nothing is retried, so the failures are counted, not hidden.

``--baseline-rev REV`` also measures the server of git revision ``REV`` (its ``pbrl_envs`` extracted with
``git archive`` into a temporary folder and put first on ``PYTHONPATH``), alternating with the working
tree's in ``--repeats`` blocks, so that machine noise hits both alike; the ratio is the median of the
per-block ratios. Run:

    .venv/bin/python benchmarks/label_server_burst.py --clients 16 --rounds 40 --repeats 3 \
        --baseline-rev e9b6eec --out benchmarks/results/label_server_burst.json
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.human.store import LabelStore, NewPair, new_pair_id

ROOT = Path(__file__).resolve().parents[1]


def fill_store(directory: Path, pairs: int, labellers: int) -> list[str]:
    """A labelling directory with one open run of ``pairs`` pairs; returns the labellers' tokens."""
    store = LabelStore(directory)
    tokens = [store.add_labeller(f"labeller{i}") for i in range(labellers)]
    store.open_run("burst", "PbRL/Walker-walk-human-v0")
    segment = np.zeros((2, 3), dtype=np.float32)
    batch = []
    for i in range(pairs):
        pair_id = new_pair_id()
        batch.append(
            NewPair(pair_id, 2 * i, 2 * i + 1, f"{pair_id}-0.webp", f"{pair_id}-1.webp", segment,
                    segment[:, :1], segment, segment[:, :1])
        )  # fmt: skip
    store.add_pairs("burst", 1, batch)
    return tokens


def pending_ids(directory: Path) -> list[str]:
    """The unanswered pair ids of the directory, in a fixed order."""
    import sqlite3

    with sqlite3.connect(directory / "labels.sqlite") as db:
        return [
            row[0] for row in db.execute("SELECT pair_id FROM pairs WHERE labelled = 0 ORDER BY position")
        ]


def start_server(directory: Path, pythonpath: str | None) -> tuple[subprocess.Popen, str, int]:
    """``pbrl-label serve`` on a free port; returns the process, its host and port."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    command = [sys.executable, "-m", "pbrl_envs.human.cli", "serve", "--dir", str(directory), "--port", "0"]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    for line in server.stdout:
        found = re.search(r"Open http://([^/:]+):(\d+)/", line)
        if found:
            return server, found.group(1), int(found.group(2))
    raise RuntimeError("the server did not print its address")


def post_answer(host: str, port: int, token: str, pair_id: str) -> tuple[bool, float, str]:
    """One answer on a fresh connection: (stored, seconds, outcome)."""
    body = json.dumps({"pair": pair_id, "label": "left"}).encode()
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
    started = time.perf_counter()
    connection = http.client.HTTPConnection(host, port, timeout=30)
    try:
        connection.request("POST", "/api/label", body, headers)
        response = connection.getresponse()
        response.read()
        outcome = str(response.status)
    except (OSError, http.client.HTTPException) as error:
        outcome = type(error).__name__
    finally:
        connection.close()
    return outcome == "200", time.perf_counter() - started, outcome


def burst_block(
    directory: Path, tokens: list[str], clients: int, rounds: int, pythonpath: str | None
) -> dict:
    """``rounds`` bursts of ``clients`` answers against a fresh server process."""
    ids = pending_ids(directory)[: clients * rounds]
    server, host, port = start_server(directory, pythonpath)
    try:
        outcomes: dict[str, int] = {}
        latencies: list[float] = []
        stored = 0
        barrier = threading.Barrier(clients + 1)
        results: list[tuple[bool, float, str] | None] = [None] * clients

        def client(slot: int) -> None:
            for round_ in range(rounds):
                barrier.wait()
                pair_id = ids[round_ * clients + slot]
                results[slot] = post_answer(host, port, tokens[slot % len(tokens)], pair_id)
                barrier.wait()

        threads = [threading.Thread(target=client, args=(slot,), daemon=True) for slot in range(clients)]
        for thread in threads:
            thread.start()
        busy = 0.0
        for _ in range(rounds):
            barrier.wait()  # the burst starts
            started = time.perf_counter()
            barrier.wait()  # every answer of the burst came back (or failed)
            busy += time.perf_counter() - started
            for ok, seconds, outcome in results:  # type: ignore[misc]
                stored += ok
                latencies.append(seconds)
                outcomes[outcome] = outcomes.get(outcome, 0) + 1
        for thread in threads:
            thread.join()
    finally:
        server.terminate()
        server.wait(timeout=30)
    sent = clients * rounds
    return {
        "sent": sent,
        "stored": stored,
        "failed": sent - stored,
        "failed_fraction": (sent - stored) / sent,
        "outcomes": outcomes,
        "seconds": busy,
        "answers_per_second": stored / busy,
        "latency_p50_ms": 1000 * statistics.median(latencies),
        "latency_p95_ms": 1000 * float(np.percentile(latencies, 95)),
    }


def extract_revision(revision: str, into: Path) -> str:
    """``pbrl_envs`` of git ``revision`` under ``into``; returns the revision's full hash."""
    archive = subprocess.run(
        ["git", "archive", revision, "pbrl_envs"], cwd=ROOT, capture_output=True, check=True
    ).stdout
    archive_path = into / "source.tar"
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(into, filter="data")
    return subprocess.run(
        ["git", "rev-parse", revision], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=16, help="answers per burst (16)")
    parser.add_argument("--rounds", type=int, default=40, help="bursts per block (40)")
    parser.add_argument("--repeats", type=int, default=3, help="blocks per server (3)")
    parser.add_argument("--labellers", type=int, default=4, help="labellers the clients answer as (4)")
    parser.add_argument("--baseline-rev", help="also measure the server of this git revision")
    parser.add_argument("--out", type=Path, help="write the results here as JSON")
    args = parser.parse_args()

    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    servers: dict[str, str | None] = {"working tree": None}
    per_block = args.clients * args.rounds
    with tempfile.TemporaryDirectory() as scratch:
        scratch_path = Path(scratch)
        baseline_commit = None
        if args.baseline_rev:
            (scratch_path / "baseline").mkdir()
            baseline_commit = extract_revision(args.baseline_rev, scratch_path / "baseline")
            servers = {f"baseline {args.baseline_rev}": str(scratch_path / "baseline"), **servers}
        blocks: dict[str, list[dict]] = {name: [] for name in servers}
        for repeat in range(args.repeats):
            for name, pythonpath in servers.items():
                directory = scratch_path / f"labels-{repeat}-{len(blocks[name])}-{name.split()[0]}"
                tokens = fill_store(directory, per_block, args.labellers)
                block = burst_block(directory, tokens, args.clients, args.rounds, pythonpath)
                blocks[name].append(block)
                print(
                    f"{name:>20} block {repeat}: {block['answers_per_second']:7.1f} answers/s, "
                    f"{block['failed']}/{block['sent']} failed {block['outcomes']}",
                    flush=True,
                )
    summary: dict[str, Any] = {}
    for name, runs in blocks.items():
        summary[name] = {
            "answers_per_second_median": statistics.median(b["answers_per_second"] for b in runs),
            "failed": sum(b["failed"] for b in runs),
            "sent": sum(b["sent"] for b in runs),
            "latency_p95_ms_median": statistics.median(b["latency_p95_ms"] for b in runs),
        }
    if args.baseline_rev:
        base, now = (blocks[name] for name in servers)
        summary["ratio_answers_per_second_median"] = statistics.median(
            b["answers_per_second"] / a["answers_per_second"] for a, b in zip(base, now, strict=True)
        )
    for name, line in summary.items():
        print(f"{name}: {line}")
    if args.out:
        result = {
            "command": "python " + " ".join(sys.argv),
            "git_commit": head,
            "baseline_commit": baseline_commit,
            "clients": args.clients,
            "rounds": args.rounds,
            "repeats": args.repeats,
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M"),
            "summary": summary,
            "blocks": blocks,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

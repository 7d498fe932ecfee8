"""Answers/s of ``pbrl-label serve`` under bursts of simultaneous answers, and how many are lost.

The server runs as its own process (``python -m pbrl_envs.human.cli serve --port 0``), as labellers meet
it. Answers arrive in bursts: every ``--every`` seconds ``--clients`` connections are opened at once
(non-blocking connects from one thread, microseconds apart, so the burst does not depend on how client
threads are scheduled), whether or not the server is done with the earlier bursts, and each sends one
answer to ``/api/label`` (``Connection: close``). An answer fails when its connection is reset or refused
or it gets no 200; nothing is retried beyond what TCP does itself, so failures are counted, not hidden.
The standard library's ``http.server`` listens with a backlog of 5: when its accept loop falls behind,
the kernel drops the SYNs past it (``listen_overflows``, from ``/proc/net/netstat``: the whole network
namespace, so other programs' drops would count too) and the clients retry them 1 s, 3 s, ... later.
Answers/s = answers stored / the block's time from its first burst to its last answer.

``--baseline-rev REV`` also measures the server of git revision ``REV`` (its ``pbrl_envs`` extracted with
``git archive`` into a temporary folder and put first on ``PYTHONPATH``), alternating with the working
tree's in ``--repeats`` blocks, so that machine noise hits both alike; the ratio is the median of the
per-block ratios. Run:

    .venv/bin/python benchmarks/label_server_burst.py --clients 16 --every 0.05 --rounds 40 --repeats 3 \
        --baseline-rev e9b6eec --out benchmarks/results/label_server_burst.json
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import platform
import re
import selectors
import socket
import statistics
import subprocess
import sys
import tarfile
import tempfile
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
    # Not from the repository's root: "python -m" puts the working directory first on sys.path, which
    # would shadow the baseline's PYTHONPATH with the working tree's pbrl_envs.
    server = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=directory.parent
    )
    for line in server.stdout:
        found = re.search(r"Open http://([^/:]+):(\d+)/", line)
        if found:
            return server, found.group(1), int(found.group(2))
    raise RuntimeError("the server did not print its address")


def answer_request(host: str, port: int, token: str, pair_id: str) -> bytes:
    """One ``POST /api/label`` with ``Connection: close`` (so that the answer ends with the connection)."""
    body = json.dumps({"pair": pair_id, "label": "left"}).encode()
    head = (
        f"POST /api/label HTTP/1.1\r\nHost: {host}:{port}\r\nAuthorization: Bearer {token}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n"
    )
    return head.encode() + body


def bursts(
    host: str, port: int, requests: list[bytes], size: int, every_s: float, patience_s: float = 120.0
) -> list[tuple[str, float]]:
    """Send ``requests`` in bursts of ``size`` every ``every_s`` seconds, done or not with the earlier ones.

    Each burst opens its connections at once (non-blocking connects from this one thread, microseconds
    apart), each connection sends its request and reads the answer until the server closes it. The
    arrivals do not wait for the server (an open loop), as labellers do not.

    Returns:
        Each request's (outcome, seconds from its burst's start): the HTTP status, or the error that ended
        it (``ConnectionResetError``, ``ConnectionRefusedError``, ``timeout``).
    """
    selector = selectors.DefaultSelector()
    results: dict[int, tuple[str, float]] = {}
    started = time.perf_counter()
    launched = 0

    def finish(sock: socket.socket, state: dict, outcome: str) -> None:
        results[state["index"]] = (outcome, time.perf_counter() - state["t0"])
        selector.unregister(sock)
        sock.close()

    while len(results) < len(requests) and time.perf_counter() - started < patience_s:
        due = started + (launched // size) * every_s
        if launched < len(requests) and time.perf_counter() >= due:
            t0 = time.perf_counter()
            for index in range(launched, min(launched + size, len(requests))):
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                sock.setblocking(False)
                sock.connect_ex((host, port))
                state = {"index": index, "out": requests[index], "in": b"", "t0": t0}
                selector.register(sock, selectors.EVENT_WRITE, state)
            launched = min(launched + size, len(requests))
            continue
        wait = max(0.0, started + (launched // size) * every_s - time.perf_counter())
        for key, mask in selector.select(timeout=wait if launched < len(requests) else 1.0):
            sock, state = key.fileobj, key.data
            try:
                if mask & selectors.EVENT_WRITE:
                    error = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
                    if error:
                        raise OSError(error, os.strerror(error))
                    state["out"] = state["out"][sock.send(state["out"]) :]
                    if not state["out"]:
                        selector.modify(sock, selectors.EVENT_READ, state)
                elif chunk := sock.recv(65536):
                    state["in"] += chunk
                else:
                    status = state["in"].split(b" ", 2)[1].decode() if state["in"] else "closed-empty"
                    finish(sock, state, status)
            except OSError as error:
                name = {
                    errno.ECONNRESET: "ConnectionResetError",
                    errno.ECONNREFUSED: "ConnectionRefusedError",
                }
                finish(sock, state, name.get(error.errno, type(error).__name__))
    for key in list(selector.get_map().values()):
        finish(key.fileobj, key.data, "timeout")
    return [results[i] for i in range(len(requests))]


def listen_overflows() -> int | None:
    """The kernel's count of connections dropped because an accept queue was full (this network namespace)."""
    try:
        lines = Path("/proc/net/netstat").read_text().splitlines()
    except OSError:
        return None
    for names, values in zip(lines[::2], lines[1::2], strict=False):
        if names.startswith("TcpExt:"):
            return int(dict(zip(names.split(), values.split(), strict=True))["ListenOverflows"])
    return None


def burst_block(
    directory: Path, tokens: list[str], clients: int, rounds: int, every_s: float, pythonpath: str | None
) -> dict:
    """``rounds`` bursts of ``clients`` answers, one every ``every_s`` s, against a fresh server process."""
    ids = pending_ids(directory)[: clients * rounds]
    server, host, port = start_server(directory, pythonpath)
    overflows_before = listen_overflows()
    try:
        requests = [
            answer_request(host, port, tokens[i % len(tokens)], pair_id) for i, pair_id in enumerate(ids)
        ]
        started = time.perf_counter()
        results = bursts(host, port, requests, clients, every_s)
        busy = time.perf_counter() - started
        outcomes: dict[str, int] = {}
        for outcome, _ in results:
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        latencies = [seconds for _, seconds in results]
    finally:
        overflows_after = listen_overflows()
        server.terminate()
        server.wait(timeout=30)
    sent = clients * rounds
    stored = outcomes.get("200", 0)
    overflows = None if overflows_before is None else overflows_after - overflows_before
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
        "latency_max_ms": 1000 * max(latencies),
        "listen_overflows": overflows,
    }


def server_source(pythonpath: str | None, cwd: Path) -> str:
    """Where the server process imports ``pbrl_envs.human.server`` from (the baseline must be the old one)."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    code = "import pbrl_envs.human.server as s; print(s.__file__)"
    return subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True, check=True
    ).stdout.strip()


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
    parser.add_argument("--every", type=float, default=0.1, help="seconds between bursts (0.1)")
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
        sources = {name: server_source(pythonpath, scratch_path) for name, pythonpath in servers.items()}
        for name, source in sources.items():
            print(f"{name}: {source}")
        if args.baseline_rev:
            assert sources[f"baseline {args.baseline_rev}"].startswith(scratch), sources
        blocks: dict[str, list[dict]] = {name: [] for name in servers}
        for repeat in range(args.repeats):
            for name, pythonpath in servers.items():
                directory = scratch_path / f"labels-{repeat}-{len(blocks[name])}-{name.split()[0]}"
                tokens = fill_store(directory, per_block, args.labellers)
                block = burst_block(directory, tokens, args.clients, args.rounds, args.every, pythonpath)
                blocks[name].append(block)
                print(
                    f"{name:>20} block {repeat}: {block['answers_per_second']:7.1f} answers/s, "
                    f"{block['failed']}/{block['sent']} failed {block['outcomes']}, "
                    f"p95 {block['latency_p95_ms']:.0f} ms, max {block['latency_max_ms']:.0f} ms, "
                    f"{block['listen_overflows']} SYNs dropped (accept queue full)",
                    flush=True,
                )
    summary: dict[str, Any] = {}
    for name, runs in blocks.items():
        summary[name] = {
            "answers_per_second_median": statistics.median(b["answers_per_second"] for b in runs),
            "failed": sum(b["failed"] for b in runs),
            "sent": sum(b["sent"] for b in runs),
            "latency_p95_ms_median": statistics.median(b["latency_p95_ms"] for b in runs),
            "listen_overflows": sum(b["listen_overflows"] or 0 for b in runs),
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
            "server_sources": sources,
            "clients": args.clients,
            "rounds": args.rounds,
            "every_s": args.every,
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

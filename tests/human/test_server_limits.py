"""The labelling server's limits (backlog, timeouts, connections, header size), its bind errors, the lease
rule and the labelling directory's permissions."""

from __future__ import annotations

import json
import os
import socket
import stat
import threading
from contextlib import AbstractContextManager

import pytest
from human_helpers import Clock
from test_server import add_session, fetch, post_label, running

from pbrl_envs.human.cli import main
from pbrl_envs.human.server import SECURITY_HEADERS, LabelServer, ServerLimits, make_server
from pbrl_envs.human.store import LabelStore, PairLeased

HANG_GUARD_S = 60.0
"""Only against a hang: every wait below ends long before it when the server works."""


def serving(store: LabelStore, **limits) -> AbstractContextManager[LabelServer]:
    """A server with these :class:`ServerLimits`, serving from a background thread."""
    return running(store, ServerLimits(**limits))


def connect(server: LabelServer) -> socket.socket:
    return socket.create_connection(("127.0.0.1", server.server_address[1]), timeout=HANG_GUARD_S)


def read_all(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data


@pytest.fixture
def store(tmp_path) -> LabelStore:
    return LabelStore(tmp_path / "labels")


# ------------------------------------------------------------------------------------ limits
def test_a_burst_of_connections_is_queued_by_the_kernel_not_reset(store):
    """The listen backlog: 64 connections at once, before the server accepts any, all complete."""
    server = make_server(store, port=0)  # bound and listening, not yet serving
    try:
        clients = [connect(server) for _ in range(64)]  # socketserver's backlog of 5 stalls the 7th
        for client in clients:
            client.close()
    finally:
        server.server_close()


def test_a_client_trickling_its_request_is_answered_408_and_closed(store):
    with serving(store, request_timeout_s=0.5) as server:
        client = connect(server)
        client.settimeout(0.1)
        request, answer = b"GET /api/next HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 10_000, b""
        for byte in request:  # a byte every 0.1 s: 1000 s for the whole head, were it let through
            try:
                client.send(bytes([byte]))
                answer = client.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if answer:
                break
        assert answer.startswith(b"HTTP/1.1 408 Request Timeout\r\n"), answer
        assert b"x-content-type-options: nosniff" in answer.lower()
        assert json.loads(answer.split(b"\r\n\r\n", 1)[1]) == {
            "stored": False,
            "error": "the request did not arrive within 0.5 s",
        }
        client.settimeout(HANG_GUARD_S)
        assert read_all(client) == b""  # and the connection is closed
        assert fetch(server, "/api/next").status == 401  # the server still answers others


def test_a_connection_that_sends_nothing_is_closed_after_the_request_timeout(store):
    with serving(store, request_timeout_s=0.5) as server:
        client = connect(server)
        assert read_all(client).startswith(b"HTTP/1.1 408 ")


def test_a_body_that_does_not_arrive_is_answered_408(store):
    token = store.add_labeller("alice")
    with serving(store, body_timeout_s=0.5) as server:
        client = connect(server)
        head = (
            f"POST /api/label HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n"
            'Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{"pair"'
        )
        client.sendall(head.encode())
        answer = read_all(client)
    assert answer.startswith(b"HTTP/1.1 408 "), answer
    assert b"the body did not arrive within 0.5 s" in answer
    assert store.answered_by("alice") == 0


def test_an_idle_kept_alive_connection_is_closed(store):
    token = store.add_labeller("alice")
    with serving(store, keep_alive_s=1, request_timeout_s=30) as server:
        client = connect(server)
        client.sendall(f"GET /api/next HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n\r\n".encode())
        answer = read_all(client)  # the answer, then the close once the connection sat idle
    assert answer.startswith(b"HTTP/1.1 200 OK\r\n") and answer.endswith(b'"waiting": []}')


def test_connections_beyond_the_limit_are_answered_503(store):
    store.add_labeller("alice")
    with serving(store, max_connections=4) as server:
        idle = [connect(server) for _ in range(4)]
        while server.open_connections < 4:
            threading.Event().wait(0.01)
        reply = fetch(server, "/api/next")
        assert reply.status == 503
        for client in idle:
            client.close()
        while server.open_connections:
            threading.Event().wait(0.01)
        assert fetch(server, "/api/next").status == 401


def _refusal(answer: bytes) -> tuple[bytes, dict]:
    head, _, body = answer.partition(b"\r\n\r\n")
    headers = dict(line.split(b": ", 1) for line in head.split(b"\r\n")[1:])
    for name, value in SECURITY_HEADERS.items():
        assert headers[name.lower().encode()] == value.encode()
    return head.split(b"\r\n")[0], json.loads(body)


@pytest.mark.parametrize(
    "request_bytes",
    [
        b"GARBAGE\r\n\r\n",
        b"GET\r\n\r\n",
        b"GET /api/next HTTP/1.1\r\nBad Header\r\n\r\n",
        b"\x16\x03\x01\x02",
    ],
    ids=["garbage", "no-target", "bad-header", "tls-hello"],
)
def test_a_malformed_request_head_gets_a_400_status_line_and_json(store, request_bytes):
    with serving(store) as server:
        client = connect(server)
        client.sendall(request_bytes)
        status_line, body = _refusal(read_all(client))
    assert status_line == b"HTTP/1.1 400 Bad Request"
    assert body == {"stored": False, "error": "malformed HTTP request"}


@pytest.mark.parametrize("pieces", [1, 40], ids=["one-send", "in-pieces"])
def test_a_request_head_over_the_header_limit_is_431(store, pieces):
    request = b"GET /api/next HTTP/1.1\r\nHost: x\r\nX-Pad: " + b"a" * 20_000 + b"\r\n\r\n"
    with serving(store, max_header_bytes=8192) as server:
        client = connect(server)
        step = -(-len(request) // pieces)
        try:
            for start in range(0, len(request), step):
                client.sendall(request[start : start + step])
        except OSError:
            pass  # the server refused and closed before the rest
        status_line, body = _refusal(read_all(client))
    assert status_line == b"HTTP/1.1 431 Request Header Fields Too Large"
    assert body["error"] == "the request's line and headers exceed 8192 bytes"


def test_limits_must_be_positive():
    with pytest.raises(ValueError, match="ServerLimits.backlog must be a positive number, got 0"):
        ServerLimits(backlog=0)


# ----------------------------------------------------------------------------------- bind errors
def test_serve_on_a_port_in_use_an_unresolvable_host_or_a_port_out_of_range_is_one_line(tmp_path, capsys):
    LabelStore(tmp_path)
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    cases = [
        (["--port", str(port)], f"cannot serve on 127.0.0.1:{port}: the port is in use"),
        (
            ["--host", "no-such-host.invalid"],
            "cannot serve on host 'no-such-host.invalid': it does not resolve",
        ),
        (["--port", "70000"], "port must be 0..65535 (0: a free one), got 70000"),
        (["--port", "-1"], "port must be 0..65535 (0: a free one), got -1"),
        (
            ["--host", "192.0.2.1"],
            "cannot serve on 192.0.2.1:8765: the host is not an address of this machine",
        ),
    ]
    try:
        for options, message in cases:
            with pytest.raises(SystemExit) as exit_info:
                main(["serve", "--dir", str(tmp_path), *options])
            assert exit_info.value.code == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert err[-1] == f"pbrl-label: error: {message}" or err[-1].startswith(
                f"pbrl-label: error: {message}"
            )
            assert "Traceback" not in "\n".join(err)
    finally:
        taken.close()


# ---------------------------------------------------------------------------------- the lease
def test_an_answer_to_a_pair_leased_to_another_labeller_is_refused_with_409(tmp_path):
    clock = Clock()
    store = LabelStore(tmp_path / "labels", lease_s=300, clock=clock)
    alice, bob = store.add_labeller("alice"), store.add_labeller("bob")
    store.open_run("r", "PbRL/Walker-walk-human-v0")
    (pair,) = add_session(store, "r", 1, 1)
    with serving(store) as server:
        assert fetch(server, "/api/next", alice).json()["pair"]["id"] == pair  # alice's page shows it
        clock.now += 301  # alice walked away; her lease ran out
        assert fetch(server, "/api/next", bob).json()["pair"]["id"] == pair  # now bob holds it
        late = post_label(server, alice, pair, "left")
        assert late.status == 409
        assert late.json()["stored"] is False and late.json()["reason"] == "leased"
        assert "being labelled by another labeller" in late.json()["error"]
        assert store.labels([pair])[0].labelled is False
        assert post_label(server, bob, pair, "right").status == 200
        assert post_label(server, alice, pair, "left").json()["reason"] == "answered"
    assert (store.labels([pair])[0].labeller, store.labels([pair])[0].label) == ("bob", 1.0)


def test_the_store_enforces_the_lease_only_when_asked(tmp_path):
    clock = Clock()
    store = LabelStore(tmp_path / "labels", lease_s=300, clock=clock)
    store.open_run("r", "env")
    first, second = add_session(store, "r", 1, 2)
    held = store.next_pair("alice").pair_id
    free = second if held == first else first
    with pytest.raises(PairLeased):
        store.record_label(held, "left", "bob", holder_only=True)
    assert store.record_label(free, "left", "bob", holder_only=True)  # a pair nobody holds
    clock.now += 300  # the lease's end
    assert store.record_label(held, "right", "bob", holder_only=True)
    assert store.labels([held])[0].labeller == "bob"


# ----------------------------------------------------------------------------------- permissions
def test_the_label_directory_and_database_are_private_whatever_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        store = LabelStore(tmp_path / "experiment" / "labels")
        store.add_labeller("alice")
    finally:
        os.umask(old)
    mode = lambda path: stat.S_IMODE(path.stat().st_mode)  # noqa: E731
    assert mode(store.directory) == 0o700
    assert mode(store.clip_dir) == 0o700
    assert mode(store.database) == 0o600
    db = __import__("sqlite3").connect(store.database)  # the WAL files SQLite makes copy the mode
    db.execute("PRAGMA journal_mode = WAL")
    db.execute("CREATE TABLE IF NOT EXISTS t (x)")
    for suffix in ("-wal", "-shm"):
        assert mode(store.database.with_name(store.database.name + suffix)) == 0o600
    db.close()


def test_an_unexpected_error_is_a_bare_500_with_the_security_headers(store, monkeypatch, capsys):
    token = store.add_labeller("alice")

    def broken(labeller):
        raise RuntimeError("the disk is on fire")

    monkeypatch.setattr(store, "next_pair", broken)
    with serving(store) as server:
        reply = fetch(server, "/api/next", token)
        assert (reply.status, reply.json()) == (500, {"error": "internal error"})
        assert reply.headers["X-Content-Type-Options"] == "nosniff"
        assert fetch(server, "/", token).status == 200  # and it goes on serving
    assert "the disk is on fire" not in reply.body.decode()

"""The labelling web app over a real LabelStore, through real HTTP on an ephemeral port."""

from __future__ import annotations

import http.client
import io
import json
import math
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from pbrl_envs.human.encode import write_webm
from pbrl_envs.human.server import MAX_BODY_BYTES, LabelServer, ServerLimits, make_server
from pbrl_envs.human.store import LabelStore, NewPair, new_pair_id


# ------------------------------------------------------------------------------------ helpers
def webp_clip(shade: int) -> bytes:
    """A real 3-frame 8x8 animated WebP."""
    frames = [Image.new("RGB", (8, 8), (shade, 40 * i, 255 - shade)) for i in range(3)]
    buffer = io.BytesIO()
    frames[0].save(buffer, format="WEBP", save_all=True, append_images=frames[1:], duration=80, loop=0)
    return buffer.getvalue()


def webm_clip(shade: int, path: Path) -> None:
    """A real 3-frame 16x16 VP9 WebM at ``path``."""
    frames = np.zeros((3, 16, 16, 3), dtype=np.uint8)
    frames[..., 0], frames[..., 1] = shade, 40 * np.arange(3)[:, None, None]
    write_webm(frames, path, fps=12.5, crf=32)


def add_session(
    store: LabelStore, run: str, session: int, count: int, first_start: int = 0, suffix: str = ".webp"
) -> list[str]:
    """Queue ``count`` pairs of ``run`` (opened already) with real ``suffix`` clips; return their ids."""
    pairs = []
    for i in range(count):
        pair_id = new_pair_id()
        for side in (0, 1):
            shade, path = (37 * i + 100 * side) % 256, store.clip_dir / f"{pair_id}-{side}{suffix}"
            if suffix == ".webm":
                webm_clip(shade, path)
            else:
                path.write_bytes(webp_clip(shade))
        segment = np.full((2, 3), i, dtype=np.float32)
        pairs.append(
            NewPair(
                pair_id=pair_id,
                start0=first_start + 2 * i,
                start1=first_start + 2 * i + 1,
                clip0=f"{pair_id}-0{suffix}",
                clip1=f"{pair_id}-1{suffix}",
                observations0=segment,
                actions0=segment[:, :1],
                observations1=segment + 1,
                actions1=segment[:, :1] + 1,
            )
        )
    store.add_pairs(run, session, pairs)
    return [pair.pair_id for pair in pairs]


@contextmanager
def running(store: LabelStore, limits: ServerLimits | None = None) -> Iterator[LabelServer]:
    """A server over ``store`` on an ephemeral port, serving from a background thread."""
    server = make_server(store, port=0, limits=limits)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


class Reply:
    """Status, headers and body of one HTTP answer."""

    def __init__(self, status: int, headers: Any, body: bytes) -> None:
        self.status = status
        self.headers = headers
        self.body = body

    def json(self) -> Any:
        assert self.headers["Content-Type"] == "application/json"
        return json.loads(self.body)


def fetch(
    server: LabelServer,
    path: str,
    token: str | None = None,
    *,
    bearer: str | None = None,
    method: str = "GET",
    data: bytes | None = None,
    headers: dict[str, str] | None = None,
) -> Reply:
    """One request with urllib (errors are answers too); ``token`` goes into the query string."""
    url = server.url + path
    if token is not None:
        url += ("&" if "?" in path else "?") + "token=" + token
    request = urllib.request.Request(url, data=data, method=method, headers=headers or {})
    if bearer is not None:
        request.add_header("Authorization", f"Bearer {bearer}")
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return Reply(response.status, response.headers, response.read())
    except urllib.error.HTTPError as error:
        with error:
            return Reply(error.code, error.headers, error.read())


def raw(server: LabelServer, method: str, path: str, headers: dict[str, str], body: bytes = b"") -> Reply:
    """One request with http.client, path and headers sent exactly as given (no normalisation)."""
    connection = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
    try:
        connection.putrequest(method, path, skip_accept_encoding=True)
        for name, value in headers.items():
            connection.putheader(name, value)
        connection.endheaders(body or None)
        response = connection.getresponse()
        return Reply(response.status, response.headers, response.read())
    finally:
        connection.close()


def post_body(server: LabelServer, token: str, body: bytes) -> Reply:
    """POST ``body`` as JSON to the label route."""
    return fetch(
        server,
        "/api/label",
        bearer=token,
        method="POST",
        data=body,
        headers={"Content-Type": "application/json"},
    )


def post_label(server: LabelServer, token: str, pair: Any, label: Any) -> Reply:
    return post_body(server, token, json.dumps({"pair": pair, "label": label}).encode())


@pytest.fixture
def store(tmp_path: Path) -> LabelStore:
    return LabelStore(tmp_path / "labels")


@pytest.fixture
def alice(store: LabelStore) -> str:
    return store.add_labeller("alice")


@pytest.fixture
def pair_ids(store: LabelStore) -> list[str]:
    store.open_run("walker-rime-seed0", "PbRL/Walker-walk-human-v0", info={"algorithm": "rime"})
    return add_session(store, "walker-rime-seed0", 1, 3)


# ------------------------------------------------------------------------------ authentication
@pytest.mark.parametrize("token", [None, "wrong-token", ""])
def test_every_route_needs_a_valid_token(store, alice, pair_ids, token):
    with running(store) as server:
        for path in ["/", "/api/next", f"/clip/{pair_ids[0]}/0", "/nowhere"]:
            for reply in (fetch(server, path, token), fetch(server, path, bearer=token)):
                assert reply.status == 401, path
                assert alice.encode() not in reply.body
                if path == "/":
                    assert reply.headers["Content-Type"].startswith("text/html")
                else:
                    assert "token" in reply.json()["error"]
        reply = post_label(server, token or "", pair_ids[0], "left")
        assert reply.status == 401
        assert "token" in reply.json()["error"]
    assert store.labels(pair_ids)[0].labelled is False


def test_token_by_query_or_bearer_header(store, alice, pair_ids):
    with running(store) as server:
        assert fetch(server, "/api/next", alice).json()["labeller"] == "alice"
        assert fetch(server, "/api/next", bearer=alice).json()["labeller"] == "alice"
        # A header, when present, is what counts: a wrong one is not rescued by the query.
        assert fetch(server, "/api/next", alice, bearer="wrong").status == 401
        assert fetch(server, "/api/next", headers={"Authorization": f"Basic {alice}"}).status == 401


# ------------------------------------------------------------------------------------- the page
def test_page_is_served_with_its_elements_and_security_headers(store, alice, pair_ids):
    with running(store) as server:
        reply = fetch(server, "/", alice)
    assert reply.status == 200
    assert reply.headers["Content-Type"] == "text/html; charset=utf-8"
    page = reply.body.decode()
    for element in ["clip-left", "clip-right", "btn-left", "btn-right", "btn-equal", "btn-skip", "answered"]:
        assert f'id="{element}"' in page
    assert 'id="waiting"' in page and 'id="status"' in page
    assert "Left is better" in page and "Nothing to label yet" in page
    assert "http://" not in page and "https://" not in page  # no external resources
    assert reply.headers["X-Content-Type-Options"] == "nosniff"
    assert reply.headers["Referrer-Policy"] == "no-referrer"
    csp = reply.headers["Content-Security-Policy"]
    assert "default-src 'self'" in csp and "script-src 'self' 'unsafe-inline'" in csp


def test_unknown_paths_are_404_and_other_methods_405(store, alice, pair_ids):
    with running(store) as server:
        for path in ["/api", "/api/next/x", "/index.html", "/labels.sqlite", "/clips", "/static/index.html"]:
            reply = fetch(server, path, alice)
            assert reply.status == 404, path
            assert reply.json() == {"error": "not found"}
        assert fetch(server, "/api/next", bearer=alice, method="POST", data=b"{}").status == 404
        for method in ["PUT", "DELETE", "PATCH", "OPTIONS", "BREW"]:
            reply = fetch(server, "/api/next", alice, method=method)
            assert reply.status == 405, method
            assert reply.headers["Allow"] == "GET, POST"
        assert fetch(server, "/", alice, method="HEAD").status == 405


# ------------------------------------------------------------------------------------ /api/next
def test_next_shows_a_pair_and_progress_but_nothing_about_its_run(store, alice, pair_ids):
    with running(store) as server:
        data = fetch(server, "/api/next", alice).json()
    assert set(data) == {"pair", "labeller", "answered", "waiting"}
    assert set(data["pair"]) == {"id", "clips"}
    pair_id = data["pair"]["id"]
    assert pair_id in pair_ids
    assert data["pair"]["clips"] == [f"/clip/{pair_id}/0", f"/clip/{pair_id}/1"]
    assert data == {
        "pair": data["pair"],
        "labeller": "alice",
        "answered": 0,
        "waiting": [{"run": 1, "session": 1, "pending": 3}],
    }
    text = json.dumps(data)
    for secret in ["walker", "rime", "Walker", "algorithm", "start", "env"]:
        assert secret not in text


def test_next_is_null_when_nothing_is_pending(store, alice):
    with running(store) as server:
        assert fetch(server, "/api/next", alice).json() == {
            "pair": None,
            "labeller": "alice",
            "answered": 0,
            "waiting": [],
        }


# ----------------------------------------------------------------------------------- /api/label
def test_an_answer_is_stored_and_counted(store, alice, pair_ids):
    with running(store) as server:
        pair_id = fetch(server, "/api/next", alice).json()["pair"]["id"]
        reply = post_label(server, alice, pair_id, "right")
        assert (reply.status, reply.json()) == (200, {"stored": True})
        data = fetch(server, "/api/next", alice).json()
    stored = store.labels([pair_id])[0]
    assert (stored.labelled, stored.label, stored.labeller) == (True, 1.0, "alice")
    assert data["answered"] == 1
    assert data["waiting"] == [{"run": 1, "session": 1, "pending": 2}]
    assert data["pair"]["id"] != pair_id


BAD_BODIES = [
    (b"not json", "not JSON"),
    (b"\xff\xfe", "not JSON"),
    (b"[1, 2]", "JSON list"),
    (b"[" * 2000 + b"]" * 2000, "not JSON"),
    (b'{"label": "left"}', "'pair'"),
    (b"{}", "no 'pair' and no 'label'"),
]


@pytest.mark.parametrize(("body", "message"), BAD_BODIES)
def test_malformed_bodies_are_refused_with_400(store, alice, pair_ids, body, message):
    with running(store) as server:
        reply = post_body(server, alice, body)
    assert reply.status == 400
    error = reply.json()["error"]
    assert message in error
    assert "['equal', 'left', 'right', 'skip']" in error
    assert store.answered_by("alice") == 0


@pytest.mark.parametrize("label", ["up", "LEFT", "", 1, 0.5, None, ["left"], {"left": 1}])
def test_bad_labels_are_refused_with_400_and_nothing_is_stored(store, alice, pair_ids, label):
    with running(store) as server:
        reply = post_label(server, alice, pair_ids[0], label)
    assert reply.status == 400
    data = reply.json()
    assert data["stored"] is False
    assert repr(label) in data["error"]
    assert "['equal', 'left', 'right', 'skip']" in data["error"]
    assert [s.labelled for s in store.labels(pair_ids)] == [False, False, False]
    assert store.answered_by("alice") == 0


@pytest.mark.parametrize("pair", ["nothex", "A" * 32, "0" * 31, 12, None, "../" * 10 + "x" * 2])
def test_bad_pair_ids_are_refused_with_400(store, alice, pair_ids, pair):
    with running(store) as server:
        reply = post_label(server, alice, pair, "left")
    assert reply.status == 400
    assert repr(pair) in reply.json()["error"] and "32 hex digits" in reply.json()["error"]
    assert store.answered_by("alice") == 0


def test_an_unknown_pair_is_404(store, alice, pair_ids):
    with running(store) as server:
        reply = post_label(server, alice, "0" * 32, "left")
        assert (reply.status, reply.json()["stored"]) == (404, False)
        assert fetch(server, f"/clip/{'0' * 32}/0", alice).status == 404
    assert store.answered_by("alice") == 0


def test_a_second_answer_is_409_and_the_first_stands(store, alice, pair_ids):
    bob = store.add_labeller("bob")
    with running(store) as server:
        assert post_label(server, alice, pair_ids[1], "equal").status == 200
        for token, label in [(alice, "left"), (bob, "right"), (alice, "equal")]:
            reply = post_label(server, token, pair_ids[1], label)
            assert reply.status == 409
            assert reply.json()["stored"] is False
    stored = store.labels([pair_ids[1]])[0]
    assert (stored.label, stored.labeller) == (0.5, "alice")
    assert (store.answered_by("alice"), store.answered_by("bob")) == (1, 0)


def test_a_skip_is_an_answer_stored_as_nan(store, alice, pair_ids):
    with running(store) as server:
        assert post_label(server, alice, pair_ids[2], "skip").status == 200
    stored = store.labels([pair_ids[2]])[0]
    assert stored.labelled and math.isnan(stored.label)


def test_labels_survive_a_server_restart(store, alice, pair_ids):
    with running(store) as server:
        assert post_label(server, alice, pair_ids[0], "left").status == 200
        assert post_label(server, alice, pair_ids[1], "right").status == 200
    reopened = LabelStore(store.directory, create=False)
    with running(reopened) as server:
        data = fetch(server, "/api/next", alice).json()
        assert data["answered"] == 2
        assert data["pair"]["id"] == pair_ids[2]
        assert data["waiting"] == [{"run": 1, "session": 1, "pending": 1}]
        assert post_label(server, alice, pair_ids[0], "right").status == 409
        assert post_label(server, alice, pair_ids[2], "equal").status == 200
        assert fetch(server, "/api/next", alice).json()["pair"] is None
    assert [s.label for s in store.labels(pair_ids)] == [0.0, 1.0, 0.5]


# ---------------------------------------------------------------------------- bodies and lengths
def test_a_body_over_the_cap_is_413_and_nothing_is_stored(store, alice, pair_ids):
    padding = "x" * MAX_BODY_BYTES
    body = json.dumps({"pair": pair_ids[0], "label": "left", "padding": padding}).encode()
    with running(store) as server:
        reply = post_body(server, alice, body)
        assert reply.status == 413
        assert str(MAX_BODY_BYTES) in reply.json()["error"]
        # A huge declared length is refused without waiting for the body.
        reply = raw(
            server,
            "POST",
            "/api/label",
            {
                "Authorization": f"Bearer {alice}",
                "Content-Type": "application/json",
                "Content-Length": "10000000000",
            },
        )
        assert reply.status == 413
    assert store.answered_by("alice") == 0


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({}, 411),
        ({"Content-Length": "abc"}, 400),
        ({"Content-Length": "-5"}, 400),
        ({"Content-Length": "²"}, 400),
        ({"Transfer-Encoding": "chunked"}, 411),
        ({"Content-Length": "LEN", "Content-Type": "text/plain"}, 415),
    ],
)
def test_content_length_and_type_are_checked(store, alice, pair_ids, headers, status):
    body = json.dumps({"pair": pair_ids[0], "label": "left"}).encode()
    headers = {"Content-Type": "application/json", **headers, "Authorization": f"Bearer {alice}"}
    if headers.get("Content-Length") == "LEN":
        headers["Content-Length"] = str(len(body))
    with running(store) as server:
        reply = raw(server, "POST", "/api/label", headers, body if "Content-Length" in headers else b"")
    assert reply.status == status
    assert reply.json()["stored"] is False
    assert store.answered_by("alice") == 0


# ---------------------------------------------------------------------------------------- clips
@pytest.mark.parametrize(
    ("suffix", "content_type", "magic"),
    [(".webm", "video/webm", b"\x1aE\xdf\xa3"), (".webp", "image/webp", b"RIFF")],  # .webp: older directories
)
def test_a_clip_is_exactly_the_file_with_the_type_of_its_format(store, alice, suffix, content_type, magic):
    store.open_run("hopper-rime-seed0", "PbRL/Hopper-backflip-human-v0")
    (pair_id,) = add_session(store, "hopper-rime-seed0", 1, 1, suffix=suffix)
    with running(store) as server:
        for side in (0, 1):
            reply = fetch(server, f"/clip/{pair_id}/{side}", alice)
            assert reply.status == 200
            assert reply.headers["Content-Type"] == content_type
            assert reply.headers["X-Content-Type-Options"] == "nosniff"
            assert reply.body == (store.clip_dir / f"{pair_id}-{side}{suffix}").read_bytes()
            assert reply.body[:4] == magic
        assert fetch(server, f"/clip/{pair_id}/0", bearer=alice).status == 200


def test_a_missing_clip_file_is_404(store, alice, pair_ids):
    (store.clip_dir / f"{pair_ids[0]}-1.webp").unlink()
    with running(store) as server:
        assert fetch(server, f"/clip/{pair_ids[0]}/1", alice).status == 404
        assert fetch(server, f"/clip/{pair_ids[0]}/0", alice).status == 200


TRAVERSALS = [
    "/clip/../../etc/passwd",
    "/clip/../labels.sqlite",
    "/clip/%2e%2e/%2e%2e/etc/passwd",
    "/clip/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd/0",
    "/clip/..%2f..%2flabels.sqlite/0",
    "/clip/%252e%252e%252flabels.sqlite/0",
    "/clip//etc/passwd",
    "/clip/ID/../../labels.sqlite",
    "/clip/ID/..%2f..%2flabels.sqlite",
    "/clip/ID-0.webp",
    "/clip/ID/2",
    "/clip/ID/-1",
    "/clip/ID/00",
    "/clip/ID",
    "/clip/ID/0/",
    "/clip/ID/0/x",
    "/clip/ID%2f0",
    "/clips/ID-0.webp",
    "/../labels.sqlite",
    "/%2e%2e/labels.sqlite",
]


@pytest.mark.parametrize("path", TRAVERSALS)
def test_path_traversal_on_clips_is_404(store, alice, pair_ids, path):
    (store.directory / "secret.txt").write_text("top secret")
    path = path.replace("ID", pair_ids[0])
    separator = "&" if "?" in path else "?"
    with running(store) as server:
        reply = raw(server, "GET", f"{path}{separator}token={alice}", {})
    assert reply.status == 404
    assert reply.json() == {"error": "not found"}


# ------------------------------------------------------------------------- runs and labellers
def test_two_runs_are_served_interleaved_and_never_named(store, alice):
    store.open_run("hopper-pebble-seed3", "PbRL/Hopper-human-v0", info={"algorithm": "pebble"})
    store.open_run("cheetah-surf-seed9", "PbRL/Cheetah-human-v0", info={"algorithm": "surf"})
    ids_a = add_session(store, "hopper-pebble-seed3", 1, 10, first_start=0)
    ids_b = add_session(store, "cheetah-surf-seed9", 1, 10, first_start=1000)
    served, answers = [], ["left", "right", "equal", "skip"]
    with running(store) as server:
        page = fetch(server, "/", alice).body.decode()
        for step in range(20):
            reply = fetch(server, "/api/next", alice)
            for name in ["hopper", "cheetah", "pebble", "surf", "seed", "Hopper", "Cheetah"]:
                assert name not in page and name not in reply.body.decode()
            data = reply.json()
            assert sum(run["pending"] for run in data["waiting"]) == 20 - step
            assert {run["run"] for run in data["waiting"]} <= {1, 2}
            served.append(data["pair"]["id"])
            assert post_label(server, alice, served[-1], answers[step % 4]).status == 200
        assert fetch(server, "/api/next", alice).json()["pair"] is None
    assert sorted(served) == sorted(ids_a + ids_b)

    # The store's own records: which run each served pair belongs to, and in which order they were answered.
    exported = store.export()
    run_of_start = {int(s): str(r) for s, r in zip(exported["start0"], exported["run"], strict=True)}
    served_runs = [run_of_start[s.start0] for s in store.labels(served)]
    answer_order = [str(r) for r in exported["run"][np.argsort(exported["labelled_at"], kind="stable")]]
    assert served_runs == answer_order
    assert served_runs.count("hopper-pebble-seed3") == 10
    switches = sum(a != b for a, b in zip(served_runs, served_runs[1:], strict=False))
    # All of one run and then all of the other would be a single switch (chance 2 in 184756 when shuffled).
    assert switches > 1, served_runs


def test_labellers_working_at_once_are_shown_different_pairs(store, alice, pair_ids):
    bob, carol, dave = (store.add_labeller(name) for name in ("bob", "carol", "dave"))
    with running(store) as server:
        shown = {token: fetch(server, "/api/next", token).json()["pair"] for token in (alice, bob, carol)}
        assert sorted(pair["id"] for pair in shown.values()) == sorted(pair_ids)
        late = fetch(server, "/api/next", dave).json()
        assert late["pair"] is None and sum(run["pending"] for run in late["waiting"]) == 3
        assert fetch(server, "/api/next", alice).json()["pair"] == shown[alice]  # reloading alice's page
        for token, pair in shown.items():
            assert post_label(server, token, pair["id"], "left").status == 200
    assert [row.labelled for row in store.labels(pair_ids)] == [True, True, True]


def test_a_run_of_alice_is_hidden_from_bob(store, alice):
    bob = store.add_labeller("bob")
    store.open_run("alice-only", "PbRL/Walker-walk-human-v0", labeller="alice")
    store.open_run("anyone", "PbRL/Walker-walk-human-v0")
    alice_ids = add_session(store, "alice-only", 4, 3)
    open_ids = add_session(store, "anyone", 2, 1, first_start=500)
    with running(store) as server:
        seen_by_bob = fetch(server, "/api/next", bob).json()
        assert seen_by_bob["pair"]["id"] == open_ids[0]
        assert seen_by_bob["waiting"] == [{"run": 2, "session": 2, "pending": 1}]
        for pair_id in alice_ids:
            for side in (0, 1):
                assert fetch(server, f"/clip/{pair_id}/{side}", bob).status == 404
                assert fetch(server, f"/clip/{pair_id}/{side}", alice).status == 200
            reply = post_label(server, bob, pair_id, "left")
            assert (reply.status, reply.json()["stored"]) == (404, False)
        assert post_label(server, bob, open_ids[0], "right").status == 200
        assert fetch(server, "/api/next", bob).json() == {
            "pair": None,
            "labeller": "bob",
            "answered": 1,
            "waiting": [],
        }
        seen_by_alice = fetch(server, "/api/next", alice).json()
        assert seen_by_alice["pair"]["id"] in alice_ids
        assert seen_by_alice["waiting"] == [{"run": 1, "session": 4, "pending": 3}]
        assert post_label(server, alice, alice_ids[0], "equal").status == 200
    assert [s.labelled for s in store.labels(alice_ids)] == [True, False, False]
    assert store.labels(alice_ids)[0].labeller == "alice"


def test_the_module_example_runs(store):
    import doctest

    import pbrl_envs.human.server as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0

"""The labelling directory's store, the dataset export and the ``pbrl-label`` commands."""

from __future__ import annotations

import json
import os
import re
import sqlite3
import subprocess
import sys
import urllib.request

import numpy as np
import pytest
from human_helpers import SEGMENT, Clock, Labeller, human_env

from pbrl_envs.human import LabelStore, load_dataset, write_dataset
from pbrl_envs.human.cli import main
from pbrl_envs.human.store import NewPair, new_pair_id


def _pair(start0: int, start1: int, swapped: bool = False) -> NewPair:
    pair_id = new_pair_id()
    segment = np.full((4, 2), start0, dtype=np.float32)
    clips = (f"{pair_id}-0.webp", f"{pair_id}-1.webp")
    return NewPair(pair_id, start0, start1, *clips, segment, segment, segment, segment, swapped=swapped)


def test_the_first_answer_stands_and_every_answer_survives_a_restart(tmp_path):
    store = LabelStore(tmp_path)
    store.open_run("a", "PbRL/Hopper-backflip-human-v0")
    pair = _pair(0, 10)
    store.add_pairs("a", 1, [pair])
    assert store.record_label(pair.pair_id, "equal", "bob")
    assert not store.record_label(pair.pair_id, "left", "carol")
    reopened = LabelStore(tmp_path, create=False)  # a new process opening the same directory
    (row,) = reopened.labels([pair.pair_id])
    assert (row.labelled, row.label, row.labeller) == (True, 0.5, "bob")
    assert row.labelled_at is not None and row.labelled_at > 0


def test_a_pair_shown_to_one_labeller_is_kept_from_the_others_until_its_lease_runs_out(tmp_path):
    clock = Clock()
    store = LabelStore(tmp_path, lease_s=2.0, clock=clock)
    store.open_run("a", "env")
    first, second = _pair(0, 10), _pair(20, 30)
    store.add_pairs("a", 1, [first, second])
    alice = store.next_pair("alice")
    bob = store.next_pair("bob")
    assert {alice.pair_id, bob.pair_id} == {first.pair_id, second.pair_id}
    assert store.next_pair("alice").pair_id == alice.pair_id  # a reloaded page shows the same pair
    assert store.next_pair("carol") is None  # both pairs are held
    assert store.record_label(bob.pair_id, "left", "bob")
    assert store.next_pair("bob") is None  # alice still holds the other one
    clock.sleep(2.1)
    assert store.next_pair("bob").pair_id == alice.pair_id  # alice left: her lease ran out
    assert store.record_label(alice.pair_id, "right", "bob")
    assert not store.record_label(alice.pair_id, "left", "alice")  # a late answer: the first one stands
    assert store.labels([alice.pair_id])[0].labeller == "bob"


def test_a_lease_is_renewed_each_time_its_pair_is_shown_again(tmp_path):
    clock = Clock()
    store = LabelStore(tmp_path, lease_s=1.0, clock=clock)
    store.open_run("a", "env")
    store.add_pairs("a", 1, [_pair(0, 10)])
    held = store.next_pair("alice").pair_id
    for _ in range(4):  # 1.6 s in all, past the first lease's end
        clock.sleep(0.4)
        assert store.next_pair("alice").pair_id == held
        assert store.next_pair("bob") is None


@pytest.mark.parametrize("lease_s", [0, -1.0, float("nan"), "60", True])
def test_a_lease_that_is_not_a_positive_number_of_seconds_is_refused(tmp_path, lease_s):
    with pytest.raises(
        ValueError, match=rf"lease_s must be a positive number of seconds, got {re.escape(repr(lease_s))}"
    ):
        LabelStore(tmp_path, lease_s=lease_s)
    assert not (tmp_path / "labels.sqlite").exists()


def test_a_version_1_directory_is_upgraded_in_place_and_keeps_its_pairs_and_answers(tmp_path):
    store = LabelStore(tmp_path)
    store.open_run("a", "env")
    answered, open_pair = _pair(0, 10), _pair(20, 30)
    store.add_pairs("a", 1, [answered, open_pair])
    store.record_label(answered.pair_id, "equal", "bob")
    with sqlite3.connect(store.database) as db:  # what version 1 wrote: no lease columns
        db.execute("ALTER TABLE pairs DROP COLUMN leased_by")
        db.execute("ALTER TABLE pairs DROP COLUMN lease_until")
        db.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
    upgraded = LabelStore(tmp_path, create=False)
    assert upgraded.labels([answered.pair_id])[0].label == 0.5
    assert upgraded.next_pair("alice").pair_id == open_pair.pair_id
    assert upgraded.next_pair("bob") is None
    with sqlite3.connect(store.database) as db:
        assert db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == ("2",)


def test_a_directory_of_an_unknown_schema_version_is_refused(tmp_path):
    store = LabelStore(tmp_path)
    with sqlite3.connect(store.database) as db:
        db.execute("UPDATE meta SET value = '9' WHERE key = 'schema'")
    with pytest.raises(ValueError, match="has schema version 9, this code reads 2"):
        LabelStore(tmp_path)


def test_a_pair_shown_swapped_serves_its_clips_in_display_order_and_stores_the_run_order(tmp_path):
    store = LabelStore(tmp_path)
    store.open_run("a", "env")
    plain, swapped = _pair(0, 10), _pair(20, 30, swapped=True)
    store.add_pairs("a", 1, [plain, swapped])
    for pair in (plain, swapped):
        for clip in (pair.clip0, pair.clip1):
            (store.clip_dir / clip).write_bytes(clip.encode())
    assert store.clip_for(swapped.pair_id, 0, "bob").name == swapped.clip1  # the second segment, on the left
    assert store.clip_for(plain.pair_id, 0, "bob").name == plain.clip0
    shown = {pending.pair_id: pending for pending in [store.next_pair("bob")]}
    assert all(
        p.clip0 == (swapped.clip1 if p.pair_id == swapped.pair_id else plain.clip0) for p in shown.values()
    )
    for pair in (plain, swapped):
        store.record_label(pair.pair_id, "left", "bob")
    assert [row.label for row in store.labels([plain.pair_id, swapped.pair_id])] == [0.0, 1.0]
    assert [row.swapped for row in store.labels([plain.pair_id, swapped.pair_id])] == [False, True]


def test_malformed_answers_and_names_are_refused_and_store_nothing(tmp_path):
    store = LabelStore(tmp_path)
    store.open_run("a", "env")
    pair = _pair(0, 10)
    store.add_pairs("a", 1, [pair])
    with pytest.raises(ValueError, match=r"label 'up' is not one of \['equal', 'left', 'right', 'skip'\]"):
        store.record_label(pair.pair_id, "up", "bob")
    with pytest.raises(ValueError, match="is not 32 hex digits"):
        store.record_label("../../etc/passwd", "left", "bob")
    with pytest.raises(KeyError):
        store.record_label("0" * 32, "left", "bob")
    assert not store.labels([pair.pair_id])[0].labelled
    with pytest.raises(ValueError, match="labeller name 'x y' is not allowed"):
        store.add_labeller("x y")
    with pytest.raises(ValueError, match="already exists"):
        store.open_run("a", "another-env")
    with pytest.raises(ValueError, match="leaves the clip folder"):
        store.clip_file("../labels.sqlite")
    with pytest.raises(FileNotFoundError, match="is not a labelling directory"):
        LabelStore(tmp_path / "typo", create=False)


def test_export_holds_every_answer_with_its_segments_and_loads_back(tmp_path):
    env = human_env(tmp_path, run_name="run-a", algorithm="pebble")
    person = Labeller(LabelStore(tmp_path), "bob", lambda a, b: "left" if a < 30 else "skip", count=4)
    person.start()
    env.query([0, 20, 40, 60], [100, 120, 140, 160])
    person.join()
    path = write_dataset(LabelStore(tmp_path), tmp_path / "out" / "prefs.npz")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # readable as any file the user writes
    data = load_dataset(path)
    assert data["observations0"].shape == (4, SEGMENT, 11) and data["actions1"].shape == (4, SEGMENT, 3)
    np.testing.assert_array_equal(data["observations0"][1], env.segment(20).observations)
    np.testing.assert_array_equal(data["actions1"][3], env.segment(160).actions)
    np.testing.assert_array_equal(data["labels"], [0.0, 0.0, np.nan, np.nan])
    assert data["start0"].tolist() == [0, 20, 40, 60] and data["session"].tolist() == [1, 1, 1, 1]
    assert set(data["labeller"].tolist()) == {"bob"} and set(data["run"].tolist()) == {"run-a"}
    assert '"algorithm": "pebble"' in str(data["run_info"][0])
    assert "rewards" not in data  # the true reward stays hidden
    with pytest.raises(ValueError, match=r"run 'run-b' is not in .*its runs are \['run-a'\]"):
        write_dataset(LabelStore(tmp_path), tmp_path / "x.npz", run="run-b")
    np.savez(tmp_path / "other.npz", labels=np.zeros(2))
    with pytest.raises(ValueError, match="not a pbrl_envs preference file"):
        load_dataset(tmp_path / "other.npz")
    env.close()


def test_runs_of_different_envs_export_one_at_a_time_with_a_clear_error_together(tmp_path):
    store = LabelStore(tmp_path)
    store.open_run("a", "env-a")
    store.open_run("b", "env-b")
    store.add_pairs("a", 1, [_pair(0, 10)])
    wide = np.zeros((4, 5), dtype=np.float32)  # env-b's observations have 5 entries, env-a's 2
    pair_id = new_pair_id()
    narrow = np.zeros((4, 2), dtype=np.float32)
    store.add_pairs("b", 1, [NewPair(pair_id, 0, 10, f"{pair_id}-0.webp", f"{pair_id}-1.webp", wide, narrow,
                                     wide, narrow)])  # fmt: skip
    with pytest.raises(ValueError, match=r"different shapes .*: export one run at a time \(--run RUN\)"):
        write_dataset(store, tmp_path / "both.npz", include_unlabelled=True)
    assert not (tmp_path / "both.npz").exists()
    one = load_dataset(write_dataset(store, tmp_path / "b.npz", run="b", include_unlabelled=True))
    assert one["observations0"].shape == (1, 4, 5)


def test_the_command_line_adds_labellers_shows_status_and_exports(tmp_path, capsys):
    assert main(["add-labeller", "--dir", str(tmp_path), "alice"]) == 0
    token = capsys.readouterr().out.splitlines()[1]
    store = LabelStore(tmp_path)
    assert store.labeller_for_token(token) == "alice"
    store.open_run("r1", "PbRL/Hopper-backflip-human-v0", labeller="alice")
    pairs = [_pair(0, 10), _pair(20, 30)]
    store.add_pairs("r1", 1, pairs)
    store.record_label(pairs[0].pair_id, "right", "alice")
    assert main(["status", "--dir", str(tmp_path)]) == 0
    status = capsys.readouterr().out
    assert (
        "labellers alice" in status and "run 1 r1 (PbRL/Hopper-backflip-human-v0, only alice): 1/2" in status
    )
    out = tmp_path / "prefs.npz"
    assert main(["export", "--dir", str(tmp_path), "--out", str(out), "--include-unlabelled"]) == 0
    assert load_dataset(out)["labelled"].tolist() == [True, False]
    with pytest.raises(SystemExit) as exit_info:
        main(["add-labeller", "--dir", str(tmp_path), "alice"])
    assert exit_info.value.code == 2 and "labeller 'alice' already exists" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["status", "--dir", str(tmp_path / "missing")])
    assert "is not a labelling directory" in capsys.readouterr().err


def _start_server(label_dir) -> tuple[subprocess.Popen, str]:
    command = [sys.executable, "-m", "pbrl_envs.human.cli", "serve", "--dir", str(label_dir), "--port", "0"]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    server.stdout.readline()
    return server, re.search(r"Open (http://\S+)/\?token=", server.stdout.readline()).group(1)


def _call(url: str, token: str, body: dict | None = None) -> dict:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, headers={"Authorization": f"Bearer {token}"})
    if data is not None:
        request.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(request, timeout=30) as reply:
        return json.load(reply)


def test_pbrl_label_serve_binds_here_and_a_killed_server_loses_no_answer(tmp_path):
    store = LabelStore(tmp_path)
    token = store.add_labeller("alice")
    store.open_run("r1", "PbRL/Hopper-backflip-human-v0")
    pairs = [_pair(0, 10), _pair(20, 30)]
    store.add_pairs("r1", 1, pairs)
    server, url = _start_server(tmp_path)
    try:
        assert url.startswith("http://127.0.0.1:")
        first = _call(f"{url}/api/next", token)["pair"]["id"]
        assert _call(f"{url}/api/label", token, {"pair": first, "label": "right"}) == {"stored": True}
    finally:
        server.kill()  # SIGKILL: no shutdown code runs
        server.wait(timeout=30)
    assert LabelStore(tmp_path, create=False).labels([first])[0].labelled
    server, url = _start_server(tmp_path)  # a restarted server carries on with the other pair
    try:
        progress = _call(f"{url}/api/next", token)
        assert progress["answered"] == 1 and progress["pair"]["id"] != first
    finally:
        server.terminate()
        server.wait(timeout=30)

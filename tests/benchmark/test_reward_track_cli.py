"""``pbrl-bench reward``: a third-party learner beside the reference ones, resumable, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pbrl_envs.benchmark.cli import main
from pbrl_envs.reward_track.pools import PoolSpec, load_pool, pool_folder

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = f"{ROOT}/examples/third_party_reward_learner.py:LinearBT"
HERE = Path(__file__).resolve()
POOL = ["--policies", "random,linear", "--episodes", "6"]
SMALL = ["--labels", "40", "--per-session", "20", "--heldout-pairs", "100", "--preset", "smoke", *POOL]


class TinyBT:
    """A third party's learner, written against the public interface alone: a Bradley-Terry reward that is
    linear in the action's size and the observation's mean, fitted by a few gradient steps per session."""

    def __init__(self, config):
        self.w = np.zeros(2)
        self.x, self.y = np.zeros((0, 2)), np.zeros(0)

    @staticmethod
    def features(obs, act):
        return np.stack([np.abs(act).sum(axis=-1), obs.mean(axis=-1)], axis=-1)

    def fit_session(self, obs_a, act_a, obs_b, act_b, labels):
        diff = self.features(obs_b, act_b).sum(axis=1) - self.features(obs_a, act_a).sum(axis=1)
        self.x, self.y = np.concatenate([self.x, diff]), np.concatenate([self.y, labels])
        for _ in range(50):
            p = 1 / (1 + np.exp(-np.clip(self.x @ self.w, -30, 30)))
            self.w -= 0.01 * self.x.T @ (p - self.y) / len(self.y)

    def reward(self, obs, act):
        return self.features(obs, act) @ self.w


class Flat(TinyBT):
    def reward(self, obs, act):
        return np.zeros((len(obs), 2))


def reward(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(["reward", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_error(argv: list[str], capsys) -> str:
    code, _, err = reward(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("pbrl-bench reward: error: ")
    return lines[0]


def test_a_third_party_learner_runs_beside_the_reference_learners_and_appears_in_the_report(tmp_path, capsys):
    out, cache = tmp_path / "out", tmp_path / "cache"
    learners = f"pebble,{EXAMPLE},{HERE}:TinyBT"
    argv = ["run", "--learners", learners, "--tasks", "Reacher", "--teachers", "mistake0.3", "--seeds", "0",
            *SMALL, "--cache", str(cache), "--out", str(out), "--workers", "2", "--quiet"]  # fmt: skip
    code, stdout, err = reward(argv, capsys)
    assert code == 0, stdout + err
    assert "3 finished, 0 failed, 0 skipped" in stdout
    assert reward(argv, capsys)[1].strip().endswith("0 finished, 0 failed, 3 skipped (done before)")
    code, stdout, _ = reward(["status", str(out)], capsys)
    assert code == 0 and stdout.strip().splitlines()[-1] == "3 finished"
    assert reward(["report", str(out)], capsys)[0] == 0
    report = (out / "report.md").read_text()
    header = next(line for line in report.splitlines() if line.startswith("| task | teacher |"))
    assert header == "| task | teacher | pebble | LinearBT | TinyBT |"
    agreement = report.split("## Held-out agreement with the rational labels")[1].split("##")[0]
    row = next(line for line in agreement.splitlines() if line.startswith("| Reacher | mistake0.3 |"))
    cells = row.strip("|").split("|")[2:]
    assert len(cells) == 3 and all(0.0 <= float(c) <= 1.0 for c in cells), row  # one seed: the mean alone
    assert "## IQM of held-out agreement" in report and "| mistake0.3 | pebble | LinearBT |" in report
    assert (out / "agreement_vs_noise.png").stat().st_size > 0
    record = next((out / "cells").glob("*TinyBT*/record.json"))
    record.write_text(record.read_text()[:100])  # a cell killed while writing, or a cut copy
    assert "1 finished, 0 failed, 2 skipped" in reward(argv, capsys)[1]
    assert json.loads(record.read_text())["status"] == "finished"


def test_a_learner_whose_reward_has_the_wrong_shape_fails_its_cell_in_one_line(tmp_path, capsys):
    argv = ["run", "--learners", f"{HERE}:Flat", "--tasks", "Reacher", "--teachers", "oracle", "--seeds",
            "0", *SMALL, "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out"),
            "--quiet"]  # fmt: skip
    code, stdout, _ = reward(argv, capsys)
    failed = [line for line in stdout.splitlines() if line.startswith("  failed: ")]
    assert code == 1 and len(failed) == 1, stdout
    assert "ValueError: reward learner" in failed[0] and "Flat" in failed[0]
    assert "returned shape (200, 2); the track needs one reward per transition, shape (200,)" in failed[0]


def test_bad_input_gets_one_line_naming_it(tmp_path, capsys):
    base = ["run", "--tasks", "Reacher", "--seeds", "0", *SMALL, "--cache", str(tmp_path / "cache"),
            "--out", str(tmp_path / "out")]  # fmt: skip
    line = one_line_error([*base, "--learners", "nope", "--teachers", "oracle"], capsys)
    registered = "adt, ls, mae, pebble, rime, rime-paper, rime-ws, tce"
    assert f"unknown reward learner 'nope'; registered: {registered}" in line
    line = one_line_error([*base, "--learners", "pebble", "--teachers", "oracle,mistke0.3"], capsys)
    assert "teacher 'mistke0.3' does not parse: unknown teacher component 'mistke0.3'" in line
    line = one_line_error([*base, "--learners", "pebble", "--teachers", "oracle", "--labels", "0"], capsys)
    assert line.endswith("--labels must be an int >= 1, got 0")
    spec = PoolSpec("Reacher", policies=("random", "linear"), episodes=6)
    folder = pool_folder(spec, tmp_path / "cache")
    load_pool(spec, tmp_path / "cache")
    (folder / "pool.npz").write_bytes(b"not a zip file")
    line = one_line_error([*base, "--learners", "pebble", "--teachers", "oracle"], capsys)
    assert f"pool cache {folder} cannot be read" in line and "to make it again" in line
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'learners = "pebble"\ntasks = ["Reacher"]\nteachers = "oracle"\nseeds = "0"\nlables = 3\n'
    )
    line = one_line_error(["run", "--sweep", str(sweep), "--out", str(tmp_path / "o2")], capsys)
    assert "unknown key(s) ['lables']" in line
    line = one_line_error(["status", str(tmp_path / "nothing")], capsys)
    assert line.endswith("holds no sweep (no sweep.json)")


def test_list_names_the_reference_learners(capsys):
    code, stdout, _ = reward(["list"], capsys)
    names = [line.split()[0] for line in stdout.strip().splitlines()]
    assert code == 0
    assert names == ["adt", "ls", "mae", "pebble", "rime", "rime-paper", "rime-ws", "tce"]
    assert "RIME's discriminator, the paper's semantics" in stdout


def test_a_setting_reaches_its_learner_by_its_full_or_short_name(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", "--learners", f"pebble,{EXAMPLE}", "--tasks", "Reacher", "--teachers", "oracle", "--seeds",
            "0", *SMALL, "--cache", str(tmp_path / "cache"), "--out", str(out), "--quiet",
            "--set", "LinearBT:steps=3", "--set", "pebble:reward.max_epochs=1"]  # fmt: skip
    code, stdout, err = reward(argv, capsys)
    assert code == 0, stdout + err
    records = {
        p.parent.name.split("__")[0]: json.loads(p.read_text()) for p in out.glob("cells/*/record.json")
    }
    linear = next(r for name, r in records.items() if name.endswith("LinearBT"))
    assert linear["learner_config"]["overrides"] == {"steps": 3}
    assert (
        records["pebble"]["diagnostics"]["max_epochs"] == 1
        and records["pebble"]["diagnostics"]["epochs"] == 2
    )
    line = one_line_error([*argv[:-4], "--set", "nobody:steps=3"], capsys)
    assert "settings for 'nobody', which is not among the learners" in line
    line = one_line_error([*argv[:-4], "--set", "LinearBT:steps=4"], capsys)
    assert "holds a reward sweep with another plan (differs in ['overrides']); use another --out" in line
    bad = [*argv[:-4], "--set", "LinearBT:stpes=3", "--out", str(tmp_path / "bad"), "--learners", EXAMPLE]
    code, stdout, _ = reward(bad, capsys)
    assert (
        code == 1 and "ValueError: LinearBT: unknown setting(s) ['stpes']; allowed: steps, lr, l2" in stdout
    )


def test_the_rl_tracks_commands_refuse_a_reward_sweep_folder_in_one_line(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text(json.dumps({"track": "reward", "learners": ["pebble"]}))
    for command in ("status", "report"):
        assert main([command, str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        hint = f"see pbrl-bench reward status|report {tmp_path}"
        assert err == f"pbrl-bench: error: {tmp_path} holds a reward-track sweep: {hint}"

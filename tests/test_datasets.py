"""Preference datasets: the shared format, Minari export, run-directory export, the offline generator."""

from __future__ import annotations

import pathlib

import gymnasium as gym
import minari
import numpy as np
import pytest
from conftest import FAST_TASK, rollout

from pbrl_envs.datasets import OfflineSpec, export_preferences, generate, load_dataset, write_dataset
from pbrl_envs.datasets.policies import SnapshotActor
from pbrl_envs.datasets.schema import KEYS
from pbrl_envs.state import StateFile

SNAPSHOTS = (
    pathlib.Path(__file__).resolve().parents[1] / "benchmarks/results/reward_robustness/cache/snapshots"
)


def asked(env: gym.Env, pairs: int = 12, seed: int = 0) -> gym.Env:
    """``env`` after 400 steps and ``pairs`` uniformly drawn queries."""
    rollout(env, 400)
    pbrl = env.unwrapped
    rng = np.random.default_rng(seed)
    h = pbrl.segment_length
    starts = rng.choice([s for s in range(0, 400 - h) if s // 50 == (s + h - 1) // 50], size=(pairs, 2))
    pbrl.query(starts[:, 0], starts[:, 1])
    return env


def minari_dataset(root: pathlib.Path, dataset_id: str, monkeypatch) -> minari.MinariDataset:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(dataset_id)  # local only: load_dataset never downloads unless asked


def test_env_export_round_trips_through_minari_and_our_loader(tmp_path, monkeypatch):
    env = asked(gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0"))
    pbrl = env.unwrapped
    path = pbrl.export_preferences(
        str(tmp_path / "prefs.npz"), minari_root=tmp_path / "m", include_truth=True
    )
    data = load_dataset(path, include_truth=True)
    log = pbrl.feedback_log()
    np.testing.assert_array_equal(data["labels"], log.labels)
    np.testing.assert_array_equal(data["eval_rational_labels"], log.rational)
    np.testing.assert_array_equal(data["eval_corrupted"], log.corrupted)
    assert set(data["teacher"]) == {"mistake0.3"} and set(data["env_id"]) == {
        f"PbRL/{FAST_TASK}-mistake0.3-v0"
    }

    dataset = minari_dataset(tmp_path / "m", str(data["minari_dataset"]), monkeypatch)
    h = pbrl.segment_length
    touched = set((data["start0"] // 50).tolist()) | set((data["start1"] // 50).tolist())
    assert dataset.total_episodes == len(touched) and dataset.total_steps == 50 * len(touched)
    for i in range(len(data["labels"])):
        for side in "01":
            episode = dataset[int(data["episode" + side][i])]
            offset = int(data["offset" + side][i])
            np.testing.assert_array_equal(
                episode.observations[offset : offset + h], data["observations" + side][i]
            )
            np.testing.assert_array_equal(episode.actions[offset : offset + h], data["actions" + side][i])
            start = int(data["start" + side][i])
            np.testing.assert_array_equal(
                episode.infos["step_id"][offset : offset + h], np.arange(start, start + h)
            )
            segment = pbrl.segment(start)  # the env's own record agrees
            np.testing.assert_array_equal(segment.observations, data["observations" + side][i])
    episode = dataset[0]
    assert len(episode.observations) == len(episode.actions) + 1 == 51
    assert episode.truncations[-1] and not episode.terminations.any()  # Reacher's 50-step limit
    first = int(episode.infos["step_id"][0])
    true = pbrl._history.rewards[first : first + 50]
    np.testing.assert_allclose(episode.rewards, true)  # include_truth: the true rewards
    assert dataset.recover_environment().unwrapped.teacher_name == "mistake0.3"


def test_truth_is_off_by_default(tmp_path, monkeypatch):
    env = asked(gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0"))
    path = env.unwrapped.export_preferences(str(tmp_path / "prefs.npz"), minari_root=tmp_path / "m")
    with np.load(path) as raw:
        assert not {"eval_rational_labels", "eval_corrupted"} & set(raw.files)
    assert "eval_corrupted" not in load_dataset(path, include_truth=True)
    dataset = minari_dataset(tmp_path / "m", str(load_dataset(path)["minari_dataset"]), monkeypatch)
    assert all(not ep.rewards.any() for ep in dataset.iterate_episodes())  # zeros, not the hidden reward
    # A file with the truth still hides it unless the reader asks.
    with_truth = env.unwrapped.export_preferences(str(tmp_path / "t.npz"), include_truth=True)
    assert "eval_corrupted" not in load_dataset(with_truth)
    assert "eval_corrupted" in load_dataset(with_truth, include_truth=True)


def test_an_open_episode_is_closed_at_the_current_observation(tmp_path, monkeypatch):
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    rollout(env, 80)  # 1 episode and 30 steps of the next
    pbrl = env.unwrapped
    pbrl.query([0], [50])
    export_preferences(env, tmp_path / "p.npz", minari_root=tmp_path / "m", episodes="all")
    dataset = minari_dataset(
        tmp_path / "m", str(load_dataset(tmp_path / "p.npz")["minari_dataset"]), monkeypatch
    )
    last = dataset[1]
    assert len(last.actions) == 30 and last.truncations[-1]
    np.testing.assert_array_equal(last.observations[-1], pbrl._observation)


def test_pairs_the_run_no_longer_holds_are_left_out_with_a_warning(tmp_path):
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0", history_capacity=200)
    rollout(env, 100)
    env.unwrapped.query([0, 50], [25, 75])
    rollout(env, 100, seed=None)
    env.unwrapped.query([150], [175])
    rollout(env, 50, seed=None)  # steps 0..49 are evicted now
    with pytest.warns(UserWarning, match="1 of 3 queries of run .* are left out"):
        path = env.unwrapped.export_preferences(str(tmp_path / "p.npz"))
    assert load_dataset(path)["query_id"].tolist() == [1, 2]


def test_history_endings_survive_a_state_file(tmp_path):
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    rollout(env, 120)
    env.unwrapped.save_state(str(tmp_path / "s.npz"))
    other = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    other.unwrapped.load_state(str(tmp_path / "s.npz"))
    for episode in (0, 1):
        saved, restored = env.unwrapped._history.ending(episode), other.unwrapped._history.ending(episode)
        np.testing.assert_array_equal(saved[0], restored[0])
        assert saved[1] == restored[1] is False
    assert other.unwrapped._history.ending(2) is None  # still open
    # A state file written before endings were kept still loads (its episodes stay open).
    state = StateFile.read(tmp_path / "s.npz")
    for key in ("ended_episodes", "final_observations", "terminated"):
        del state["history"][key]
    StateFile.write(tmp_path / "old.npz", state)
    other.unwrapped.load_state(str(tmp_path / "old.npz"))
    assert other.unwrapped._history.ending(0) is None


def _valid_arrays(tmp_path) -> dict[str, np.ndarray]:
    env = asked(gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0"), pairs=4)
    path = env.unwrapped.export_preferences(
        str(tmp_path / "v.npz"), minari_root=tmp_path / "m", include_truth=True
    )
    return load_dataset(path, include_truth=True)


BAD = {
    "missing key": (lambda d: d.pop("labels"), "key 'labels' is missing"),
    "dtype": (lambda d: d.update(labels=d["labels"].astype(np.float64)), "key 'labels' has dtype float64"),
    "count": (lambda d: d.update(labelled=d["labelled"][:-1]), "key 'labelled' has 3 pairs"),
    "segment length": (
        lambda d: d.update(actions1=d["actions1"][:, :-1]),
        "key 'actions1' has 24 steps a segment",
    ),
    "obs dims": (
        lambda d: d.update(observations1=d["observations1"][..., :-1]),
        "key 'observations1' has 9 ",
    ),
    "ndim": (lambda d: d.update(start0=d["start0"][:, None]), r"key 'start0' has shape \(4, 1\)"),
    "strings": (lambda d: d.update(run=np.zeros(4)), "key 'run' has dtype float64, the format needs str"),
    "unknown": (lambda d: d.update(reward=np.zeros(4)), "unknown key 'reward'"),
    "label value": (lambda d: d["labels"].__setitem__(0, 2.0), "key 'labels' holds 2.0"),
    "rational value": (
        lambda d: d["eval_rational_labels"].__setitem__(0, np.nan),
        "key 'eval_rational_labels'",
    ),
    "minari partial": (lambda d: d.pop("offset1"), "key 'offset1' is missing"),
    "minari index": (lambda d: d["offset0"].__setitem__(0, -1), "key 'offset0' must be >= 0"),
    "format": (lambda d: d.update(format=np.asarray("other/1")), "'other/1', expected 'pbrl_envs.prefer"),
    "labelled": (lambda d: d["labelled"].__setitem__(0, False), "key 'labelled' is False"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_load_dataset_refuses_a_bad_file_naming_the_key(case, tmp_path):
    data = {k: v.copy() for k, v in _valid_arrays(tmp_path).items()}
    change, message = BAD[case]
    change(data)
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(ValueError, match=message):
        load_dataset(tmp_path / "bad.npz", include_truth=True)
    with pytest.raises(ValueError, match=message):  # the writer refuses it too, and writes nothing
        write_dataset(tmp_path / "never.npz", data)
    assert not (tmp_path / "never.npz").exists()


def _rewrite(path: pathlib.Path, **changes) -> None:
    with np.load(path) as data:
        arrays = {**{k: data[k] for k in data.files}, **changes}
    np.savez(path, **arrays)


DAMAGED = {
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
                  "a truncated or damaged .npz archive: File is not a zip file"),
    "tail cut": (lambda p: p.write_bytes(p.read_bytes()[:-40]), "a truncated or damaged .npz archive"),
    "empty": (lambda p: p.write_bytes(b""), "the file is empty"),
    "text": (lambda p: p.write_text("start0,start1,label\n0,25,1\n"),
             "not an .npz archive: it begins b'start0,s'"),
    "npy": (lambda p: np.save(open(p, "wb"), np.arange(3)), "a .npy array, not an .npz archive"),
    "objects": (lambda p: _rewrite(p, run=np.array([{"run": 1}] * 4, dtype=object)),
                "key 'run' holds Python objects, which only pickle reads"),
    "a state file": (lambda p: StateFile.write(p, {"num_steps": 3}),
                     "format 'pbrl_envs.state/1', expected 'pbrl_envs.preferences/2'"),
    "another npz": (lambda p: np.savez(p, rewards=np.zeros(3)), "no key 'format'; its keys: rewards"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_or_foreign_file_is_one_line_naming_it(case, tmp_path):
    path = write_dataset(tmp_path / "prefs.npz", _valid_arrays(tmp_path))
    damage, reason = DAMAGED[case]
    damage(path)
    with pytest.raises(ValueError) as error:
        load_dataset(path)
    text = str(error.value)  # a cut archive's reason goes on with zipfile's own words
    assert text.startswith(f"{path} is not a pbrl_envs preference file ({reason}") and "\n" not in text, text


@pytest.mark.parametrize(
    ("key", "cut", "message"),
    [
        ("observations0", np.s_[:3],
         "key 'observations0' has 3 pairs (shape (3, 25, 10)), the other keys have 4"),
        ("observations0", np.s_[:, :20], "key 'observations0' has 20 steps a segment (shape (4, 20, 10))"),
        ("labels", np.s_[:3], "key 'labels' has 3 pairs (shape (3,)), the other keys have 4"),
        ("observations1", np.s_[..., :9], "key 'observations1' has 9 observation entries (shape (4, 25, 9)), "
         "key 'observations0' has 10"),
    ],
)  # fmt: skip
def test_a_key_of_the_wrong_size_is_the_one_named(key, cut, message, tmp_path):
    path = write_dataset(tmp_path / "prefs.npz", _valid_arrays(tmp_path))
    with np.load(path) as data:
        _rewrite(path, **{key: data[key][cut]})
    with pytest.raises(ValueError) as error:
        load_dataset(path)
    assert str(error.value).startswith(f"{path}: {message}"), str(error.value)


def test_every_key_of_the_format_is_written_by_the_env_export(tmp_path):
    assert set(_valid_arrays(tmp_path)) == {k.name for k in KEYS}


def test_the_human_labels_first_format_is_read_and_filled_in(tmp_path):
    data = {k: v for k, v in _valid_arrays(tmp_path).items() if k not in ("teacher", "env_step", "query_id")}
    data = {k: v for k, v in data.items() if not k.startswith(("eval_", "episode", "offset", "minari"))}
    np.savez(tmp_path / "v1.npz", **{**data, "format": np.asarray("pbrl_envs.preferences/1")})
    upgraded = load_dataset(tmp_path / "v1.npz")
    assert set(upgraded["teacher"]) == {"human"} and (upgraded["query_id"] == -1).all()


SMALL = dict(task=FAST_TASK, teacher="mistake0.2_equal0.1", num_pairs=60, episodes=6)


def test_generator_is_reproducible_from_its_seed(tmp_path):
    one = generate(OfflineSpec(**SMALL, seed=3, include_truth=True), tmp_path / "a")
    two = generate(OfflineSpec(**SMALL, seed=3, include_truth=True), tmp_path / "b")
    other = generate(OfflineSpec(**SMALL, seed=4, include_truth=True), tmp_path / "c")
    a, b, c = (load_dataset(g.pairs_path, include_truth=True) for g in (one, two, other))
    assert a["labels"].tobytes() == b["labels"].tobytes()  # byte-identical labels
    assert a["eval_corrupted"].tobytes() == b["eval_corrupted"].tobytes()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert a["labels"].tobytes() != c["labels"].tobytes()
    flipped = (a["labels"] != a["eval_rational_labels"]) & (a["labels"] != 0.5)
    assert flipped.any() and (a["labels"] == 0.5).any()  # mistakes and equal answers, both flagged
    np.testing.assert_array_equal(a["eval_corrupted"], a["labels"] != a["eval_rational_labels"])
    assert len({(min(p), max(p)) for p in zip(a["start0"].tolist(), a["start1"].tolist(), strict=True)}) == 60


def test_generated_transitions_are_the_minari_dataset(tmp_path, monkeypatch):
    made = generate(OfflineSpec(**SMALL, seed=0, include_truth=True), tmp_path)
    data = load_dataset(made.pairs_path, include_truth=True)
    dataset = minari_dataset(made.minari_root, made.dataset_id, monkeypatch)
    assert dataset.total_episodes == 6 and dataset.total_steps == made.steps == 300
    h = 25
    returns = []
    for side in "01":
        segment_returns = []
        for i in range(len(data["labels"])):
            episode = dataset[int(data["episode" + side][i])]
            offset = int(data["offset" + side][i])
            np.testing.assert_array_equal(
                episode.observations[offset : offset + h], data["observations" + side][i]
            )
            segment_returns.append(episode.rewards[offset : offset + h].sum())
        returns.append(np.array(segment_returns))
    decided = returns[0] != returns[1]
    rational = (returns[1] > returns[0]).astype(np.float32)
    np.testing.assert_array_equal(data["eval_rational_labels"][decided], rational[decided])


def test_export_and_generate_name_their_minari_datasets_by_one_rule(tmp_path):
    env = asked(gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0"), pairs=2)
    path = env.unwrapped.export_preferences(str(tmp_path / "p.npz"), minari_root=tmp_path / "m")
    exported = load_dataset(path)
    run = str(exported["run"][0])  # a live env's run: teacher-seed-SEED
    assert str(exported["minari_dataset"]) == f"pbrl/{FAST_TASK}/{run}-v0"  # not pbrl/Reacher-mistake0_3/...
    made = generate(OfflineSpec(**SMALL, seed=0), tmp_path / "g")
    generated = load_dataset(made.pairs_path)
    assert str(generated["run"][0]) == "random-equal0.1_mistake0.2-s0"
    assert made.dataset_id == str(generated["minari_dataset"])
    assert made.dataset_id == f"pbrl/{FAST_TASK}/random-equal0_1_mistake0_2-s0-v0"


def test_the_offline_summary_counts_the_equal_teachers_ties_apart_from_corruption(tmp_path, capsys):
    from pbrl_envs.cli import main

    # The README's block: on Reacher (negative rewards) 139 of the 200 labels are the Equal rule's 0.5.
    argv = ["generate", "--task", FAST_TASK, "--teacher", "mistake0.3_equal0.1", "--num-pairs", "200",
            "--episodes", "10", "--seed", "0", "--include-truth", "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    line = capsys.readouterr().out
    data = load_dataset(tmp_path / "prefs.npz", include_truth=True)
    ties = (data["labels"] == 0.5) & (data["eval_rational_labels"] != 0.5)
    wrong = data["eval_corrupted"] & ~ties  # a preference for the lower return: a flip here
    assert (ties.sum(), wrong.sum()) == (139, 23)
    assert "11.5% of the answered labels corrupted, 69.5% ties by the equal teacher" in line, line
    made = generate(OfflineSpec(FAST_TASK, teacher="mistake0.3_equal0.1", num_pairs=200, episodes=10, seed=0),
                    tmp_path / "again")  # fmt: skip
    assert (made.corrupted, made.ties) == (0.115, 0.695)
    assert made.corrupted + made.ties == pytest.approx(data["eval_corrupted"].mean())  # the file's flags


def test_the_numpy_snapshot_actor_is_sb3_s_deterministic_action():
    import torch
    from stable_baselines3 import SAC

    path = SNAPSHOTS / "Walker-walk_sac_8000.npz"
    env = gym.make("PbRL/Walker-walk-oracle-v0", reveal_reward=True)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [128, 128]}, learning_starts=10**9, device="cpu")
    with np.load(path) as weights:
        model.actor.load_state_dict({k: torch.as_tensor(weights[k]) for k in weights.files})
    actor = SnapshotActor(path, env.action_space, 24)
    for obs in np.random.default_rng(0).normal(size=(20, 24)).astype(np.float32):
        np.testing.assert_allclose(actor(obs), model.predict(obs, deterministic=True)[0], atol=1e-5)
    with pytest.raises(ValueError, match="maps 39 observation entries to 4 actions; the env has 24 and 6"):
        SnapshotActor(SNAPSHOTS / "Hammer_sac_8000.npz", env.action_space, 24)


def test_the_generator_runs_a_snapshot_policy(tmp_path):
    spec = OfflineSpec("Walker-walk", policy=str(SNAPSHOTS / "Walker-walk_sac_20000.npz"), num_pairs=30,
                       episodes=1, seed=0, action_noise=0.1, episode_length=300)  # fmt: skip
    made = generate(spec, tmp_path)
    data = load_dataset(made.pairs_path)
    assert made.dataset_id == "pbrl/Walker-walk/Walker-walk_sac_20000_noise0_1-mistake0_3-s0-v0"
    assert '"policy": "Walker-walk_sac_20000+noise0.1"' in str(data["run_info"][0])


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"task": "Walker-run-fast"}, "task 'Walker-run-fast' is not a task"),
        ({"num_pairs": 0}, "num_pairs must be a positive int, got 0"),
        ({"teacher": "mistake2"}, "mistake"),
        ({"policy": "weights.pt"}, "policy 'weights.pt': give 'random', 'linear' or the path"),
        ({"num_pairs": 10_000, "episodes": 1}, "num_pairs=10000, but the episodes hold 26 segments"),
    ],
)
def test_the_generator_refuses_a_bad_spec(changes, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        generate(OfflineSpec(**{**SMALL, **changes}), tmp_path)


def test_run_directory_export_through_the_cli(tmp_path, monkeypatch, capsys):
    from pbrl_envs.cli import main
    from rime_agent import RIME, RIMEConfig

    cfg = RIMEConfig.preset("smoke", algo="surf").override({
        "run.progress_bar": False, "run.total_steps": 600, "run.eval_every": 0, "feedback.every": 100,
        "feedback.total": 40, "feedback.per_session": 20, "run.tensorboard": False,
        "reward.min_epochs": 1, "reward.max_epochs": 2, "surf.unlabelled_ratio": 1, "run.threads": 1,
    })  # fmt: skip
    agent = RIME(f"PbRL/{FAST_TASK}-mistake0.3-v0", cfg, seed=0, run_dir=tmp_path / "run").learn()
    out, root = str(tmp_path / "p.npz"), str(tmp_path / "m")
    assert main(["export", str(tmp_path / "run"), "--out", out, "--minari", root, "--include-truth"]) == 0
    assert "wrote" in capsys.readouterr().out
    data = load_dataset(tmp_path / "p.npz", include_truth=True)
    log = agent.pbrl.feedback_log()
    assert len(data["labels"]) == len(log) == 40
    np.testing.assert_array_equal(data["labels"], log.labels)
    np.testing.assert_array_equal(data["eval_corrupted"], log.corrupted)
    assert data["session"].tolist() == [1] * 20 + [2] * 20
    assert set(data["run"]) == {"run"} and '"algorithm": "surf"' in str(data["run_info"][0])
    # SURF stores 60-step windows; the export trims them back to the queried segments.
    kept = agent.data.query_ids.tolist()
    for row, query in enumerate(kept):
        np.testing.assert_array_equal(data["observations0"][query], agent.data.column("obs0")[row, 5:30])
    dataset = minari_dataset(tmp_path / "m", str(data["minari_dataset"]), monkeypatch)
    assert dataset.total_episodes >= 1 and (data["episode0"] >= 0).all()


def test_exporting_a_folder_that_is_not_a_run(tmp_path, capsys):
    from pbrl_envs.cli import main

    with pytest.raises(SystemExit):
        main(["export", str(tmp_path), "--out", str(tmp_path / "p.npz")])
    assert "is not a run directory with a checkpoint: no config.json" in capsys.readouterr().err


def test_the_offline_reward_example_beats_chance(monkeypatch, capsys, tmp_path):
    import runpy

    example = pathlib.Path(__file__).resolve().parents[1] / "examples/offline_reward.py"
    argv = [str(example), "--pairs", "400", "--episodes", "3", "--epochs", "30", "--out", str(tmp_path)]
    monkeypatch.setattr("sys.argv", argv)
    runpy.run_path(str(example), run_name="__main__")
    line = capsys.readouterr().out.strip().splitlines()[-1]
    score = float(line.split("held-out agreement with the rational labels: ")[1].split()[0])
    assert score > 0.65, line  # chance is 0.5; the 30%-noisy labels themselves agree 0.675 here

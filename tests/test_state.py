"""Saving and restoring the teacher's state: a resumed run charges and draws nothing twice."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST_TASK, rollout

ENV_ID = f"PbRL/{FAST_TASK}-mistake0.3-v0"


def _queries(seed: int, n: int, episodes: range) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    starts = lambda: 50 * rng.choice(episodes, n) + rng.integers(0, 26, n)  # noqa: E731
    return starts(), starts()


def test_restored_run_continues_exactly_where_the_saved_one_was(tmp_path):
    original = gym.make(ENV_ID)
    rollout(original, 300, seed=4)
    first = original.unwrapped.query(*_queries(0, 40, range(6)))
    path = tmp_path / "teacher.npz"
    original.unwrapped.save_state(str(path))

    restored = gym.make(ENV_ID)
    restored.unwrapped.load_state(str(path))
    a, b = original.unwrapped, restored.unwrapped
    assert (b.num_steps, b.feedback_left, b.feedback_used, b.teacher_seed) == (
        a.num_steps,
        a.feedback_left,
        a.feedback_used,
        a.teacher_seed,
    )
    for name, value in a.feedback_log().state_dict().items():
        np.testing.assert_array_equal(getattr(b.feedback_log(), name), value)

    # The simulator RNG is restored too: both draw the same next initial state.
    obs_a, _ = original.reset()
    obs_b, _ = restored.reset()
    np.testing.assert_array_equal(obs_a, obs_b)

    # Steps continue the ids; the same actions give the same transitions and labels.
    for env in (original, restored):
        infos = rollout(env, 100, seed=None, action_seed=9)
        assert infos[0]["step_id"] == 300
    later = _queries(1, 40, range(6, 8))
    np.testing.assert_array_equal(a.query(*later).labels, b.query(*later).labels)
    np.testing.assert_array_equal(a.segment(310).observations, b.segment(310).observations)

    # A pair answered before the save is answered the same after it, and charged once more only.
    again = b.query(first.starts0, first.starts1)
    np.testing.assert_array_equal(again.labels, first.labels)
    assert b.feedback_used == 40 + 40 + 40


def test_restore_into_a_smaller_history_keeps_the_newest_steps(tmp_path):
    original = gym.make(ENV_ID)
    rollout(original, 300)
    state = original.unwrapped.state_dict()
    small = gym.make(ENV_ID, history_capacity=100).unwrapped
    small.load_state_dict(state)
    assert small.oldest_step_id == 200
    np.testing.assert_array_equal(small.segment(250).actions, original.unwrapped.segment(250).actions)
    with pytest.raises(ValueError, match="older than the history holds"):
        small.segment(150)


def test_an_evicting_history_restores_into_one_of_its_capacity_and_is_refused_by_a_larger_one():
    original = gym.make(ENV_ID, history_capacity=100)
    rollout(original, 300)
    state = original.unwrapped.state_dict()
    same = gym.make(ENV_ID, history_capacity=100).unwrapped
    same.load_state_dict(state)
    assert (same.num_steps, same.oldest_step_id) == (300, 200)
    np.testing.assert_array_equal(same.segment_starts(), original.unwrapped.segment_starts())
    larger = gym.make(ENV_ID).unwrapped  # it would claim step ids 0..199 held, which it never recorded
    with pytest.raises(ValueError, match=r"'history/num_steps' is 300, but the history holds only 100 steps.*"
                       r"history_capacity=100, and this env's is 100000"):  # fmt: skip
        larger.load_state_dict(state)
    assert larger.num_steps == 0


@pytest.mark.parametrize(
    ("other_id", "kwargs", "match"),
    [
        (f"PbRL/{FAST_TASK}-mistake0.1-v0", {}, "teacher='mistake0.3'"),
        ("PbRL/Walker-walk-mistake0.3-v0", {}, "task='Reacher'"),
        (ENV_ID, {"segment_length": 10}, "segment_length=25"),
        (ENV_ID, {"feedback_budget": 7}, "total_feedback=1000"),
    ],
)
def test_state_of_another_env_is_refused(tmp_path, other_id, kwargs, match):
    original = gym.make(ENV_ID)
    rollout(original, 60)
    other = gym.make(other_id, **kwargs).unwrapped
    with pytest.raises(ValueError, match=match):
        other.load_state_dict(original.unwrapped.state_dict())


def test_a_file_that_is_not_a_state_file_is_refused(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, x=np.arange(3))
    with pytest.raises(ValueError, match="not a pbrl_envs state file"):
        gym.make(ENV_ID).unwrapped.load_state(str(path))


def test_a_fixed_teacher_seed_still_holds_for_runs_after_a_restore():
    original = gym.make(ENV_ID)
    rollout(original, 60, seed=4)
    fixed = gym.make(ENV_ID, teacher_seed=7).unwrapped
    fixed.load_state_dict(original.unwrapped.state_dict())
    assert fixed.teacher_seed == original.unwrapped.teacher_seed  # the restored run keeps its own seed
    fixed.reset(seed=2)  # a new run
    assert fixed.teacher_seed == 7


def test_a_failed_restore_leaves_the_current_run_untouched():
    env = gym.make(ENV_ID)
    rollout(env, 120, seed=1)
    pbrl = env.unwrapped
    pbrl.query([0], [60])
    state = dict(pbrl.state_dict())
    history = dict(state["history"])
    history["actions"] = np.zeros((len(history["actions"]), 5), dtype=np.float32)  # Reacher's actions are 2-D
    state["history"] = history
    before = (pbrl.num_steps, pbrl.feedback_used, pbrl.teacher_seed, len(pbrl.feedback_log()))
    with pytest.raises(ValueError, match=r"saved actions have shape \(5,\), this env's are \(2,\)"):
        pbrl.load_state_dict(state)
    assert (pbrl.num_steps, pbrl.feedback_used, pbrl.teacher_seed, len(pbrl.feedback_log())) == before
    assert len(pbrl.query([10], [70])) == 1 and pbrl.segment(60).step_ids[0] == 60  # the run goes on


# --------------------------------------------------------------- refused states change nothing
def _stepped_env():
    env = gym.make(ENV_ID)
    rollout(env, 300, seed=3)
    env.unwrapped.query(*_queries(2, 30, range(6)))
    return env.unwrapped


def _assert_states_equal(a, b):
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, dict):
            _assert_states_equal(value, b[key])
        else:
            np.testing.assert_array_equal(value, b[key], err_msg=key)


def _assert_refused_and_unchanged(env, load, match: str) -> None:
    """``load()`` raises a ``ValueError`` matching ``match``, and ``env.state_dict()`` is as it was."""
    before = env.state_dict()
    with pytest.raises(ValueError, match=match):
        load()
    _assert_states_equal(env.state_dict(), before)


def _edited(state, path: str, value):
    """A deep copy of ``state`` with the field at ``path`` (``a/b``) set to ``value`` (or removed: None)."""
    copy = {k: dict(v) if isinstance(v, dict) else v for k, v in state.items()}
    *parents, leaf = path.split("/")
    node = copy
    for parent in parents:
        node = node[parent]
    if value is None:
        del node[leaf]
    else:
        node[leaf] = value
    return copy


def _other_run_state():
    """The state of a different run of the same env (another seed, more steps, other answers)."""
    other = gym.make(ENV_ID)
    rollout(other, 400, seed=11, action_seed=5)
    other.unwrapped.query(*_queries(7, 12, range(7)))
    return other.unwrapped.state_dict()


# Each edit of another run's state, with the field the error must name. The checks of a field run after
# the file's other fields would already have been applied by a load that applies as it goes.
BAD_FIELDS = [
    ("feedback_used", None, "'feedback_used'"),
    ("feedback_used", -1000, "'feedback_used' is -1000, outside the allowed 0..1000"),
    ("feedback_used", 1001, "'feedback_used' is 1001, outside the allowed 0..1000"),
    ("feedback_used", 5, "'feedback_used' is 5, but the log holds 12 answers"),
    ("feedback_used", 2.5, "'feedback_used' must be an int"),
    ("episode", "x", "'episode' must be an int"),
    ("episode", -7, "'episode' is -7"),
    ("episode", 2, "'episode' is 2, before the history's last episode"),
    ("recent_returns", np.zeros(3), "'recent_returns' and 'recent_lengths' hold 3 and"),
    ("recent_lengths", np.array([50, 0, 50, 50, 50, 50, 50, 50]), "'recent_lengths' holds an episode of no"),
    ("recent_returns", np.full(8, np.nan), "'recent_returns' holds non-finite values"),
    ("sim_rng", "not json", "'sim_rng' is not an RNG state"),
    ("sim_rng", '{"Generator": {"bit_generator": "PCG64", "state": 3}}', "'sim_rng' is not an RNG state"),
    ("sim_rng", '{"RandomState": 1}', "'sim_rng'"),
    ("teacher_seed", "-4", "'teacher_seed' must be a non-negative int"),
    ("history/num_steps", -1, "'history/num_steps' is -1"),
    ("history/num_steps", 100, "'history/num_steps' is 100, but the history holds 400 steps"),
    ("history/num_steps", None, "'history/num_steps'"),
    ("history/num_steps", 10**9, "'history/num_steps' is 1000000000, but the history holds only 400 steps"),
    ("history/rewards", np.zeros(399), "history/* hold different numbers of steps"),
    ("history/rewards", np.full(400, np.inf), "'history/rewards' holds non-finite values"),
    ("history/episodes", np.arange(400)[::-1].copy(), "'history/episodes' must be non-negative and non-decr"),
    ("history/episodes", np.zeros(400), "'history/episodes' holds float64 values, not integers"),
    ("history/observations", np.zeros(400), "'history/observations' has shape (400,), expected (n, 10)"),
    ("log/labels", np.zeros(11, dtype=np.float32), "log/* hold different numbers of answers"),
    ("log/labels", np.full(12, 0.3, dtype=np.float32), "'log/labels' holds 0.3"),
    ("log/skipped", np.ones(12, dtype=bool), "'log/skipped' and 'log/labels' disagree"),
    ("log/env_step", np.full(12, 10_000), "'log/env_step' must be non-decreasing and at most"),
    ("log/starts0", np.full(12, 390), "'log/starts0' names segments that were not taken"),
    ("log/starts1", np.full(12, -3), "'log/starts1' names segments that were not taken"),
    ("log/corrupted", None, "'log/corrupted'"),
    ("log", None, "'log'"),
]


@pytest.mark.parametrize(
    ("path", "value", "message"), BAD_FIELDS, ids=[f"{p}={v!r:.20}" for p, v, _ in BAD_FIELDS]
)
def test_a_refused_state_names_its_field_and_leaves_the_env_exactly_as_it_was(path, value, message):
    env = _stepped_env()
    state = _edited(_other_run_state(), path, value)
    _assert_refused_and_unchanged(env, lambda: env.load_state_dict(state), re.escape(message))
    # and the run goes on as if nothing happened: same RNG draw, same budget
    assert env.feedback_left == 1000 - 30
    reference = _stepped_env()
    np.testing.assert_array_equal(env.reset()[0], reference.reset()[0])


def test_a_good_state_still_loads_after_a_refused_one():
    env = _stepped_env()
    state = _other_run_state()
    with pytest.raises(ValueError):
        env.load_state_dict(_edited(state, "feedback_used", -1000))
    env.load_state_dict(state)
    assert (env.num_steps, env.feedback_used, env.feedback_left) == (400, 12, 988)


def test_a_state_file_with_a_bad_field_is_refused_naming_the_file_and_the_field(tmp_path):
    from pbrl_envs.state import StateFile

    path = tmp_path / "teacher.npz"
    StateFile.write(path, _edited(_other_run_state(), "feedback_used", -1000))
    env = _stepped_env()
    message = rf"^{re.escape(str(path))}: saved state field 'feedback_used' is -1000"
    _assert_refused_and_unchanged(env, lambda: env.load_state(str(path)), message)


def _truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _tail_cut(path):
    data = path.read_bytes()
    path.write_bytes(data[:-40])


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda p: p.write_bytes(b""), "the file is empty"),
        (_truncated, "truncated or damaged .npz archive"),
        (_tail_cut, "truncated or damaged .npz archive"),
        (lambda p: p.write_text("teacher state, honest"), "not an .npz archive: it begins b'teacher '"),
        (lambda p: np.save(open(p, "wb"), np.arange(3)), "a .npy array, not an .npz archive"),
        (lambda p: np.savez(p, format=np.asarray("other/1")), "format 'other/1'"),
    ],
    ids=["empty", "half", "tail-cut", "text", "npy", "other-format"],
)
def test_a_file_that_is_not_a_state_file_raises_a_value_error_naming_it(tmp_path, damage, reason):
    path = tmp_path / "env.npz"
    env = _stepped_env()
    env.save_state(str(path))
    damage(path)
    message = rf"^{re.escape(str(path))} is not a pbrl_envs state file \(.*{re.escape(reason)}"
    _assert_refused_and_unchanged(env, lambda: env.load_state(str(path)), message)


def test_a_missing_state_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        _stepped_env().load_state(str(tmp_path / "nowhere.npz"))


def test_an_atomic_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    from pbrl_envs.atomic import atomic_path
    from pbrl_envs.benchmark.cell import write_json

    path = tmp_path / "record.json"
    write_json(path, {"final": 1.0})
    with pytest.raises(TypeError), atomic_path(path) as temporary:
        temporary.write_text('{"final": ')
        json.dumps(object())  # the writer fails half-way
    with pytest.raises(FileNotFoundError, match="nothing was written"), atomic_path(path):
        pass
    assert json.loads(path.read_text()) == {"final": 1.0}
    assert [p.name for p in tmp_path.iterdir()] == ["record.json"]
    # the temporary keeps the suffix, so np.savez given its name writes it rather than name + ".npz"
    with atomic_path(tmp_path / "arrays.npz") as temporary:
        np.savez(str(temporary), x=np.arange(3))
    assert np.load(tmp_path / "arrays.npz")["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arrays.npz", "record.json"]

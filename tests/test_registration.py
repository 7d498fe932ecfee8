"""Ids, import cost, kwargs overrides, protocols and the docstring examples of the public API."""

from __future__ import annotations

import doctest
import json
import subprocess
import sys

import gymnasium as gym
import pytest

import pbrl_envs
from pbrl_envs import PAPER_TEACHER_GRID, TeacherConfig


def _python(code: str) -> str:
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_import_loads_no_simulator():
    """What ``import pbrl_envs`` loads; how long it takes is measured by benchmarks/import_time.py."""
    out = _python(
        "import sys; import pbrl_envs\n"
        "heavy = [m for m in sys.modules if m.split('.')[0] in "
        "('mujoco', 'dm_control', 'metaworld', 'shimmy', 'gymnasium_robotics', 'torch', 'PIL', 'sqlite3',"
        " 'starlette', 'uvicorn') or m.startswith('pbrl_envs.human')]\n"
        "print(heavy)"
    )
    assert out.strip() == "[]"


def test_module_prefixed_id_imports_the_package_itself():
    out = _python(
        "import gymnasium as gym\n"
        "env = gym.make('pbrl_envs:PbRL/Hammer-mistake0.2-v0')\n"
        "print(type(env.unwrapped).__name__, env.unwrapped.teacher_config.eps_mistake)"
    )
    assert out.split() == ["PbRLEnv", "0.2"]


def test_every_task_is_registered_with_every_grid_teacher_and_people():
    ids = {spec.id for spec in gym.registry.values() if spec.namespace == "PbRL"}
    crowds = pbrl_envs.teachers.CROWD_TEACHERS  # 3 crowd presets, each at k = 1 and k = 3
    assert len(crowds) == 6 and "PbRL/Walker-walk-crowdmixed_k3-v0" in ids
    assert len(ids) == len(pbrl_envs.tasks()) * (len(PAPER_TEACHER_GRID) + len(crowds) + 1)
    assert "PbRL/Walker-walk-human-v0" in ids and "PbRL/Hopper-backflip-human-v0" in ids
    assert "PbRL/Walker-walk-mistake0.3-v0" in ids and "PbRL/Hammer-mistake0.2-v0" in ids
    assert PAPER_TEACHER_GRID[:3] == ("oracle", "mistake0.05", "mistake0.1")
    assert {"equal0.1", "skip0.1", "myopic0.9", "stochastic1", "mistake0.5"} <= set(PAPER_TEACHER_GRID)
    spec = gym.spec("PbRL/Walker-walk-mistake0.3-v0")
    assert spec.entry_point == "pbrl_envs.env:PbRLEnv"
    assert json.loads(spec.to_json())["kwargs"] == {"task": "Walker-walk", "teacher": "mistake0.3"}


def test_kwargs_override_any_setting():
    env = gym.make(
        "PbRL/Walker-walk-mistake0.3-v0",
        teacher="mistake0.17_skip0.1",
        segment_length=20,
        feedback_budget=42,
        history_capacity=5000,
    ).unwrapped
    assert env.teacher_config == TeacherConfig(eps_mistake=0.17, eps_skip=0.1)
    assert (env.segment_length, env.feedback_left, env.protocol.total_feedback) == (20, 42, 42)
    assert (
        gym.make(
            "PbRL/Walker-walk-oracle-v0", teacher=TeacherConfig(gamma=0.5)
        ).unwrapped.teacher_config.gamma
        == 0.5
    )
    protocol = gym.make("PbRL/Walker-walk-oracle-v0", protocol={"feedback_every": 5000}).unwrapped.protocol
    assert protocol.feedback_every == 5000


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"task": "Walker-wlak"}, ValueError, r"unknown task 'Walker-wlak'\. Did you mean 'Walker-walk'"),
        ({"teacher": "mistakes0.3"}, ValueError, "mistakes0.3"),
        ({"teacher": "mistake1.3"}, ValueError, "1.3"),
        ({"teacher": "mistake-0.1"}, ValueError, "-0.1"),
        ({"teacher": "myopic0"}, ValueError, r"gamma"),
        ({"teacher": "myopic1.5"}, ValueError, r"1\.5"),
        ({"segment_length": 0}, ValueError, "segment_length must be positive, got 0"),
        ({"segment_length": 2000}, ValueError, "longer than Walker-walk's episodes"),
        ({"episode_length": 1001}, ValueError, "episode_length=1001 exceeds Walker-walk's native length"),
        ({"episode_length": 40}, ValueError, r"segment_length=50 is longer than Walker-walk's episodes \(40"),
        ({"feedback_budget": -1}, ValueError, "feedback_budget must be a non-negative int, got -1"),
        ({"history_capacity": 0}, ValueError, "history_capacity must be a positive int, got 0"),
        ({"protocol": {"budget": 3}}, ValueError, r"unknown protocol fields \['budget'\]"),
        ({"render_mode": "depth_array"}, ValueError, "render_mode='depth_array'"),
    ],
)
def test_bad_settings_fail_clearly(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make("PbRL/Walker-walk-oracle-v0", **kwargs)


def test_unknown_teacher_in_the_id_is_not_registered():
    with pytest.raises(gym.error.NameNotFound):
        gym.make("PbRL/Walker-walk-mistake0.33-v0")


@pytest.mark.parametrize(
    ("task", "eps", "expected"),
    [
        ("Walker-walk", 0.1, (500, 50, 20000)),
        ("Walker-walk", 0.3, (1000, 100, 20000)),
        ("Cheetah-run", 0.2, (1000, 100, 20000)),
        ("Quadruped-walk", 0.15, (2000, 200, 30000)),
        ("Quadruped-walk", 0.4, (4000, 400, 30000)),
        ("Button-press", 0.1, (10000, 50, 5000)),
        ("Sweep-into", 0.3, (20000, 100, 5000)),
        ("Hammer", 0.1, (20000, 100, 5000)),
        ("Hammer", 0.25, (40000, 200, 5000)),
        ("Hammer", 0.3, (80000, 400, 5000)),
    ],
)
def test_paper_protocol_follows_the_feedback_table(task, eps, expected):
    env = gym.make(pbrl_envs.env_id(task, f"mistake{eps:g}"))
    p = env.unwrapped.protocol
    assert (p.total_feedback, p.feedback_per_session, p.feedback_every) == expected
    assert env.unwrapped.feedback_left == expected[0]
    assert p.unsupervised_steps == 9000  # the PEBBLE pipeline's; RIME's 2000 on Cheetah is rime_agent's
    assert (p.eval_every, p.eval_episodes, p.total_steps) == (10_000, 10, 1_000_000)
    assert p.metric == ("success_rate" if task in ("Button-press", "Sweep-into", "Hammer") else "return")


def test_other_tasks_get_documented_defaults():
    assert pbrl_envs.protocol_for("Humanoid-walk", 0.3).total_feedback == 1000
    assert pbrl_envs.protocol_for("Door-open", 0.0).total_feedback == 10000
    fetch = pbrl_envs.protocol_for("FetchPushDense")
    assert (fetch.total_feedback, fetch.feedback_every, fetch.metric) == (1000, 5000, "final_success_rate")
    assert "not tuned" in fetch.source


@pytest.mark.parametrize(
    "module",
    [
        "pbrl_envs",
        "pbrl_envs.env",
        "pbrl_envs.env_config",
        "pbrl_envs.env_queries",
        "pbrl_envs.feedback",
        "pbrl_envs.history",
        "pbrl_envs.protocol",
        "pbrl_envs.registration",
        "pbrl_envs.vector",
        "pbrl_envs.suites.spec",
        "pbrl_envs.suites.rewards",
        "pbrl_envs.human.store",
        "pbrl_envs.human.store_schema",
        "pbrl_envs.human.store_leases",
        "pbrl_envs.human.store_records",
        "pbrl_envs.human.store_export",
        "pbrl_envs.human.export",
        "pbrl_envs.human.teacher",
        "pbrl_envs.human.render",
        "pbrl_envs.human.encode",
        "pbrl_envs.human.server",
        "pbrl_envs.atomic",
    ],
)
def test_docstring_examples_run(module):
    __import__(module)
    result = doctest.testmod(sys.modules[module], optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

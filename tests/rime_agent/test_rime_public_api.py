"""rime_agent may use only the public pbrl_envs API, and never the true reward.

Static: an AST scan of every rime_agent module. Dynamic: every attribute of ``PbRLEnv`` that rime_agent
code touches during a short run is recorded and checked.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
from rime_helpers import FAST_ENV, tiny_config

import pbrl_envs
import rime_agent
from pbrl_envs import PbRLEnv

PACKAGE = Path(rime_agent.__file__).parent
PUBLIC_ENV_API = {
    "query", "segment", "segment_length", "feedback_left", "feedback_used", "num_steps", "oldest_step_id",
    "protocol", "state_dict", "load_state_dict", "save_state", "load_state", "feedback_log", "task",
    "teacher_config", "human", "labels_per_pair",
}  # fmt: skip
"""The methods and properties of PbRLEnv an algorithm may use."""
INFO_KEYS = {"step_id", "true_episode"}
ENV_NAMES = {"pbrl", "unwrapped"}
"""Expressions that are a PbRLEnv: ``pbrl``, ``x.pbrl``, ``x.unwrapped``."""


def violations(source: str, filename: str) -> list[str]:
    """Every place in ``source`` that reaches past the public API."""
    found = []
    module = Path(filename).name
    for node in ast.walk(ast.parse(source)):
        where = f"{filename}:{getattr(node, 'lineno', '?')}"
        names = []
        if isinstance(node, ast.Name):
            names.append(node.id)
        elif isinstance(node, ast.Attribute):
            names.append(node.attr)
        elif isinstance(node, ast.keyword) and node.arg:
            names.append(node.arg)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            names.append(node.value)
        if any("reveal_reward" in n for n in names):
            found.append(f"{where}: reveal_reward (the true reward)")
        if isinstance(node, ast.Attribute):
            private = node.attr.startswith("_") and not node.attr.startswith("__")
            own = isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
            if private and not own:
                found.append(f"{where}: private attribute .{node.attr} of another object")
            base = node.value
            base_name = (
                base.id
                if isinstance(base, ast.Name)
                else base.attr
                if isinstance(base, ast.Attribute)
                else ""
            )
            if base_name in ENV_NAMES and node.attr not in PUBLIC_ENV_API:
                found.append(f"{where}: PbRLEnv.{node.attr} is not public API")
            if base_name == "pbrl_envs" and node.attr not in pbrl_envs.__all__:
                found.append(f"{where}: pbrl_envs.{node.attr} is not in pbrl_envs.__all__")
            if node.attr == "feedback_log" and module != "diagnostics.py":
                found.append(
                    f"{where}: feedback_log() is for diagnostics.py only (evaluation, never training)"
                )
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("pbrl_envs."):
                    found.append(f"{where}: import {alias.name} (a pbrl_envs submodule)")
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pbrl_envs":
            if node.module != "pbrl_envs":
                found.append(f"{where}: from {node.module} import ... (a pbrl_envs submodule)")
            for alias in node.names:
                if alias.name not in pbrl_envs.__all__:
                    found.append(f"{where}: pbrl_envs.{alias.name} is not in pbrl_envs.__all__")
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "info":
            key = node.slice.value if isinstance(node.slice, ast.Constant) else None
            if key not in INFO_KEYS:
                found.append(f"{where}: info[{key!r}] (only {sorted(INFO_KEYS)})")
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "info"
            and module != "evaluation.py"
        ):
            found.append(f"{where}: info.{node.func.attr}(...) outside evaluation.py")
    return found


def test_rime_agent_uses_only_the_public_api():
    problems = []
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 10
    for path in files:
        problems += violations(path.read_text(), str(path.relative_to(PACKAGE.parent)))
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    "snippet",
    [
        "env = gym.make(env_id, reveal_reward=True)",
        "r = self.env.unwrapped._history.rewards",
        "r = agent.pbrl.reveal_reward",
        "from pbrl_envs.teachers.scripted import ScriptedTeacher",
        "import pbrl_envs.history",
        "from pbrl_envs import History",
        "x = pbrl_envs.suites.TASKS",
        "n = self.pbrl.teacher_seed",
        "log = self.pbrl.feedback_log()",
        "r = info['true_reward']",
        "s = info.get('is_success')",
    ],
)
def test_the_guard_catches_each_kind_of_violation(snippet):
    assert violations(snippet, "rime_agent/agent.py")


def test_only_public_env_attributes_are_touched_during_a_run(monkeypatch, tmp_path):
    touched: set[str] = set()
    original = PbRLEnv.__getattribute__

    def recording(self, name):
        caller = sys._getframe(1).f_globals.get("__name__", "")
        if caller.startswith("rime_agent"):
            touched.add(name)
        return original(self, name)

    monkeypatch.setattr(PbRLEnv, "__getattribute__", recording)
    from rime_agent import RIME

    agent = RIME(FAST_ENV, tiny_config(**{"run.checkpoint_every": 300}), seed=0, run_dir=tmp_path).learn()
    RIME.resume(tmp_path)
    assert agent.pbrl.feedback_used == 30
    public_dunders = {"__class__"}
    assert "query" in touched and "save_state" in touched and "load_state" in touched
    assert touched <= PUBLIC_ENV_API | public_dunders, touched - PUBLIC_ENV_API

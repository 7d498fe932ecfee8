"""rime_agent's imports run one way: no module imports one that (directly or not) imports it back.

The graph counts every import statement, at module level, under ``TYPE_CHECKING`` or inside a function,
because each is a dependency of the module's meaning even where it is not one at import time.
Layers, bottom up: ``variants`` (data) < the config modules (``config_checks`` < ``config_pebble``,
``config_rime``, ``config_baselines`` < ``config``) < ``presets`` < the agent's parts < ``agent`` <
``algorithms`` (the factories) and ``cli``; ``persistence``, ``feedback_session``, ``online_baselines``
and ``run_schedule`` are handed the agent and never import it.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import rime_agent

PACKAGE = Path(rime_agent.__file__).parent


def module_name(path: Path) -> str:
    parts = ("rime_agent", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imported(path: Path) -> set[str]:
    """The rime_agent modules that the file at ``path`` imports, anywhere in it."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from rime_agent.baselines import mrn`` imports the submodule; ``from x import Name`` x
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES else node.module
                     for a in node.names]  # fmt: skip
        else:
            continue
        found |= {n for n in names if n in MODULES}
    return found - {module_name(path)}


GRAPH = {name: imported(path) for name, path in MODULES.items()}
SECTION_MODULES = ("rime_agent.config_pebble", "rime_agent.config_rime", "rime_agent.config_baselines")
"""The config sections, grouped by what they configure: the PEBBLE pipeline, RIME's method, the baselines."""


def cycle_through(start: str) -> list[str] | None:
    """A chain of imports from ``start`` back to ``start``, if there is one."""
    stack, seen = [(start, [start])], set()
    while stack:
        node, chain = stack.pop()
        for nxt in sorted(GRAPH[node]):
            if nxt == start:
                return [*chain, start]
            if nxt not in seen:
                seen.add(nxt)
                stack.append((nxt, [*chain, nxt]))
    return None


def test_the_graph_sees_the_imports_it_should():
    # a sanity check of the parser itself: these edges exist (top level, submodule form, TYPE_CHECKING)
    assert "rime_agent.persistence" in GRAPH["rime_agent.agent"]
    assert {"rime_agent.baselines.mrn", "rime_agent.baselines.rune"} <= GRAPH["rime_agent.online_baselines"]
    assert "rime_agent.config" in GRAPH["rime_agent.reward_training"]  # under TYPE_CHECKING
    assert "rime_agent.agent" in GRAPH["rime_agent.algorithms"]  # inside the factory


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_itself_back(module):
    assert cycle_through(module) is None, " -> ".join(cycle_through(module) or [])


def test_config_and_presets_sit_below_the_agent_and_its_handed_parts_never_import_it():
    assert GRAPH["rime_agent.variants"] == set()
    assert GRAPH["rime_agent.config_checks"] == set()
    for sections in SECTION_MODULES:
        assert GRAPH[sections] == {"rime_agent.config_checks"}, sections
    assert GRAPH["rime_agent.config"] == {"rime_agent.variants", "rime_agent.config_checks", *SECTION_MODULES}
    assert GRAPH["rime_agent.presets"] == {"rime_agent.config", "rime_agent.variants"}
    for handed_the_agent in ("persistence", "feedback_session", "online_baselines", "run_schedule"):
        assert "rime_agent.agent" not in GRAPH[f"rime_agent.{handed_the_agent}"], handed_the_agent
    below_agent = set(MODULES) - {"rime_agent", "rime_agent.agent", "rime_agent.algorithms",
                                  "rime_agent.cli", "rime_agent.__main__"}  # fmt: skip
    for module in below_agent:
        assert not GRAPH[module] & {"rime_agent", "rime_agent.agent", "rime_agent.algorithms",
                                    "rime_agent.cli"}, module  # fmt: skip


def test_every_module_imports_first_in_a_fresh_interpreter():
    """Each module imported as the first rime_agent module (the package forgotten in between)."""
    names = sorted(m for m in MODULES if m != "rime_agent.__main__")
    script = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    for loaded in [m for m in sys.modules if m == 'rime_agent' or m.startswith('rime_agent.')]:\n"
        "        del sys.modules[loaded]\n"
        "    importlib.import_module(name)\n"
        "print('ok', len(" + repr(names) + "))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["ok", str(len(names))]

"""The ``Example:`` blocks of rime_agent's docstrings run and hold."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import rime_agent

MODULES = sorted(m.name for m in pkgutil.iter_modules(rime_agent.__path__, "rime_agent."))
MODULES.remove("rime_agent.__main__")


@pytest.mark.parametrize("name", ["rime_agent", *MODULES])
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0

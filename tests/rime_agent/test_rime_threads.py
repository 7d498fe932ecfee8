"""A run on the CPU uses one torch thread unless ``run.threads`` says otherwise (issue 19, item 12)."""

from __future__ import annotations

import pytest
import torch
from rime_helpers import FAST_ENV, tiny_config

from rime_agent import RIME


@pytest.fixture
def two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # torch's default on this 2-core machine: a thread per core
    yield
    torch.set_num_threads(before)


def test_a_cpu_run_uses_one_torch_thread_by_default(two_threads):
    agent = RIME(FAST_ENV, tiny_config())
    assert agent.config.run.threads is None and agent.device.type == "cpu"
    assert torch.get_num_threads() == 1


def test_run_threads_overrides_the_default(two_threads):
    RIME(FAST_ENV, tiny_config(**{"run.threads": 2}))
    assert torch.get_num_threads() == 2

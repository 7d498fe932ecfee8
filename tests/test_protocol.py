"""``Protocol.scaled``: the one rule that scales a protocol to a run, checked on values computed by hand."""

from __future__ import annotations

import doctest
import itertools

import gymnasium as gym
import pytest

import pbrl_envs
from pbrl_envs import protocol, protocol_for
from pbrl_envs.env import env_protocol


def test_walker_at_the_cpu_length_keeps_its_protocol():
    walker = protocol_for("Walker-walk", 0.3).scaled(120_000)
    assert (walker.total_feedback, walker.feedback_per_session, walker.feedback_every) == (1000, 100, 10_000)
    assert (walker.seed_steps, walker.unsupervised_steps, walker.total_steps) == (1000, 9000, 120_000)
    assert walker.session_steps == tuple(range(10_000, 100_001, 10_000))
    assert (walker.eval_every, walker.eval_episodes, walker.metric) == (10_000, 10, "return")
    assert "scaled to 120,000 env steps" in walker.source


@pytest.mark.parametrize(
    ("task", "eps", "steps", "expected"),
    [
        # (seed, unsupervised, total, every). Walker 15k: pre-training 10000 > 15000 // 3, so both parts
        # shrink to 5000 in proportion (500 + 4500); 10 sessions over 10000 steps: 10000 // 11 = 909 -> 900.
        ("Walker-walk", 0.3, 15_000, (500, 4500, 1000, 900)),
        # Cheetah as Walker: the protocol's 9000 unsupervised steps (RIME's 2000 is the agent's, not this).
        ("Cheetah-run", 0.3, 120_000, (1000, 9000, 1000, 10_000)),
        # Button-press: 200 sessions in a shorter run are cut to 10 (1000 labels), their interval grown to
        # 5000 * 200 // 10 = 100000; 10 sessions over 110000 steps: 110000 // 11 = 10000.
        ("Button-press", 0.3, 120_000, (1000, 9000, 1000, 10_000)),
        # Hammer at mistake 0.2 (200 sessions of 200) at 250k: 2000 labels; 240000 // 11 = 21818 -> 21800.
        ("Hammer", 0.2, 250_000, (1000, 9000, 2000, 21_800)),
        # Just below the protocol's length the cut applies (989999 // 11 = 89999 -> 89900); at it, the
        # protocol's own 200 sessions (the next case).
        ("Button-press", 0.3, 999_999, (1000, 9000, 1000, 89_900)),
        # At 1M the protocol's 5000 leaves no room after the 200th session: 990000 // 201 = 4925 -> 4900.
        ("Button-press", 0.3, 1_000_000, (1000, 9000, 20_000, 4900)),
        # Reacher 1200 (the smoke sweep): pre-training 400 (40 + 360); 10 sessions want 800 // 11 = 72 steps
        # apart, below the 100-step floor, so 800 // 100 = 8 sessions fit: 800 labels.
        ("Reacher", 0.3, 1200, (40, 360, 800, 100)),
        # 200 steps: pre-training 6 + 59 (rounded down), then room for one session: 135 // 100 = 1.
        ("Reacher", 0.3, 200, (6, 59, 100, 100)),
        # 120 steps: 80 steps after pre-training, not one 100-step interval: no labels at all.
        ("Reacher", 0.3, 120, (4, 36, 0, 100)),
    ],
)
def test_scaled_values_match_the_rule_by_hand(task, eps, steps, expected):
    p = protocol_for(task, eps).scaled(steps)
    assert (p.seed_steps, p.unsupervised_steps, p.total_feedback, p.feedback_every) == expected
    assert p.feedback_per_session == protocol_for(task, eps).feedback_per_session


def test_a_protocol_at_its_own_length_is_unchanged_when_its_sessions_fit():
    walker = protocol_for("Walker-walk", 0.1)
    assert walker.scaled(walker.total_steps) is walker
    assert protocol_for("Hopper-backflip", 0.0).scaled(1_000_000).feedback_every == 20_000


TASKS = ["Walker-walk", "Quadruped-walk", "Hammer", "Reacher", "Hopper-backflip", "Door-open"]
STEPS = [150, 800, 1200, 2000, 5000, 15_000, 50_000, 120_000, 500_000, 1_000_000, 2_000_000]


@pytest.mark.parametrize(("task", "steps"), list(itertools.product(TASKS, STEPS)))
def test_every_scaled_session_fits_the_run_and_scaling_again_changes_nothing(task, steps):
    for eps in (0.0, 0.3):
        full = protocol_for(task, eps)
        p = full.scaled(steps)
        assert p.scaled(steps) == p  # idempotent: the runner's protocol is a fixed point of the rule
        assert p.pretraining_steps <= steps // 3 or p.pretraining_steps == full.pretraining_steps
        assert p.total_feedback <= full.total_feedback and p.feedback_every >= 100
        sessions = p.session_steps
        assert len(sessions) == p.sessions and sum(
            min(p.feedback_per_session, p.total_feedback - k * p.feedback_per_session)
            for k in range(len(sessions))
        ) == p.total_feedback  # the sessions ask exactly the budget
        if sessions:
            assert sessions[0] == p.pretraining_steps and sessions[-1] + p.feedback_every <= steps


@pytest.mark.parametrize("bad", [0, -5, 1.5, True, "120000"])
def test_bad_lengths_are_refused(bad):
    with pytest.raises(ValueError, match=f"total_steps must be a positive int, got {bad!r}"):
        protocol_for("Walker-walk").scaled(bad)


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("PbRL/Walker-walk-mistake0.3-v0", {}),
        ("PbRL/Hammer-mistake0.2-v0", {"feedback_budget": 7}),
        ("PbRL/Reacher-oracle-v0", {"teacher": "mistake0.25", "protocol": {"feedback_every": 300}}),
        ("PbRL/Cartpole-swingup-human-v0", {}),
    ],
)
def test_env_protocol_is_the_protocol_the_env_gets(env_id, kwargs):
    made = gym.make(env_id, **kwargs)
    assert env_protocol(env_id, **kwargs) == made.unwrapped.protocol
    made.close()


def test_env_protocol_refuses_other_ids():
    with pytest.raises(ValueError, match=r"'CartPole-v1' is not a PbRL/\.\.\. env"):
        env_protocol("CartPole-v1")


def test_docstring_examples_run():
    result = doctest.testmod(protocol)
    assert result.attempted > 0 and result.failed == 0
    assert pbrl_envs.Protocol.scaled.__doc__

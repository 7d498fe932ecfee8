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
        # Button-press: of its 200 sessions of 100, 110000 // 5000 - 1 = 21 fit at its 5000-step interval:
        # 2100 labels, and 110000 // 22 = 5000 keeps the interval.
        ("Button-press", 0.3, 120_000, (1000, 9000, 2100, 5000)),
        # Hammer at mistake 0.2 (200 sessions of 200) at 250k: 240000 // 5000 - 1 = 47 sessions, 9400 labels.
        ("Hammer", 0.2, 250_000, (1000, 9000, 9400, 5000)),
        # Just below the protocol's length: 989999 // 5000 - 1 = 196 sessions at 5000; at it, the protocol's
        # own 200 sessions (the next case).
        ("Button-press", 0.3, 999_999, (1000, 9000, 19_600, 5000)),
        # At 50k too few fit at the protocol's interval (40000 // 5000 - 1 = 7): 10 sessions,
        # 40000 // 11 = 3636 -> 3600 apart.
        ("Button-press", 0.3, 50_000, (1000, 9000, 1000, 3600)),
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


def test_button_press_at_the_cpu_length_gets_the_papers_label_density():
    full = protocol_for("Button-press", 0.3)
    button = full.scaled(120_000)
    assert (button.total_feedback, button.feedback_per_session, button.feedback_every) == (2100, 100, 5000)
    assert button.sessions == 21 and button.session_steps == tuple(range(10_000, 110_001, 5000))
    assert (button.seed_steps, button.unsupervised_steps) == (1000, 9000)
    # The paper's density: 100 labels every 5000 steps, as its 200 sessions from step 10,000.
    assert button.session_steps == full.session_steps[:21]
    # Walker at the same length keeps its whole protocol, 10 sessions (the rule's floor).
    walker = protocol_for("Walker-walk", 0.3).scaled(120_000)
    assert (walker.total_feedback, walker.sessions, walker.feedback_every) == (1000, 10, 10_000)


PAPER_AT_120K = {
    # (task, eps): (labels, per session, sessions, every); every schedule starts at step 10,000.
    ("Walker-walk", 0.1): (500, 50, 10, 10_000), ("Walker-walk", 0.2): (1000, 100, 10, 10_000),
    ("Walker-walk", 0.3): (1000, 100, 10, 10_000), ("Cheetah-run", 0.1): (500, 50, 10, 10_000),
    ("Cheetah-run", 0.2): (1000, 100, 10, 10_000), ("Cheetah-run", 0.3): (1000, 100, 10, 10_000),
    ("Quadruped-walk", 0.1): (2000, 200, 10, 10_000), ("Quadruped-walk", 0.2): (4000, 400, 10, 10_000),
    ("Quadruped-walk", 0.3): (4000, 400, 10, 10_000), ("Button-press", 0.1): (1050, 50, 21, 5000),
    ("Button-press", 0.2): (2100, 100, 21, 5000), ("Button-press", 0.3): (2100, 100, 21, 5000),
    ("Sweep-into", 0.1): (1050, 50, 21, 5000), ("Sweep-into", 0.2): (2100, 100, 21, 5000),
    ("Sweep-into", 0.3): (2100, 100, 21, 5000), ("Hammer", 0.1): (2100, 100, 21, 5000),
    ("Hammer", 0.2): (4200, 200, 21, 5000), ("Hammer", 0.3): (8400, 400, 21, 5000),
}  # fmt: skip
"""The paper's tasks at the ``cpu`` length: the dm_control ones keep their 10 sessions, closer together;
Meta-World's 200 sessions are kept at their 5000-step interval as long as the run allows (21)."""


@pytest.mark.parametrize(("task", "eps"), list(PAPER_AT_120K))
def test_every_paper_task_at_the_cpu_length(task, eps):
    p = protocol_for(task, eps).scaled(120_000)
    schedule = (p.total_feedback, p.feedback_per_session, p.sessions, p.feedback_every)
    assert schedule == PAPER_AT_120K[task, eps]
    assert p.pretraining_steps == 10_000


def test_every_registered_env_s_scaled_schedule_fits_and_keeps_the_protocol_s_density():
    lengths = [1200, 15_000, 50_000, 120_000, 250_000, 600_000, 999_999, 1_000_000, 2_000_000]
    ids = [i for i in gym.registry if i.startswith("PbRL/")]
    assert len(ids) > 1000
    for env_id, steps in itertools.product(ids, lengths):
        full = env_protocol(env_id)
        p = full.scaled(steps)
        span = steps - p.pretraining_steps
        paced = span // full.feedback_every - 1  # the sessions that fit at the protocol's own interval
        sessions = p.session_steps
        assert p.feedback_per_session == full.feedback_per_session, env_id
        assert p.total_feedback <= full.total_feedback, env_id
        if sessions:
            assert sessions[-1] + p.feedback_every <= steps, (env_id, steps)  # an interval after the last
        if steps < full.total_steps:
            # Never more sessions than fit at the protocol's pace, but for the floor of 10 ...
            assert p.sessions <= max(min(full.sessions, protocol.MIN_SCALED_SESSIONS), paced), (env_id, steps)
            # ... and never fewer: the protocol's label density, as long as the run allows.
            assert p.sessions >= min(full.sessions, paced), (env_id, steps)
            if p.sessions > protocol.MIN_SCALED_SESSIONS:
                assert p.feedback_every == full.feedback_every, (env_id, steps)
        assert p.scaled(steps) == p


def test_an_explicit_budget_is_not_cut_by_rule_2():
    full = protocol_for("Button-press", 0.3)
    kept = full.scaled(120_000, cap_sessions=False)  # 200 sessions, 110000 // 201 = 547 -> 500 apart
    assert (kept.total_feedback, kept.feedback_every) == (20_000, 500)
    # Rules 3 and 4 still apply: at 25k (pre-training 833 + 7499) 100-step intervals fit 166 sessions.
    assert full.scaled(25_000, cap_sessions=False).total_feedback == 16_600
    assert full.scaled(25_000).total_feedback == 1000  # the env's budget: the floor of 10 sessions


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

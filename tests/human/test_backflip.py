"""The Hopper backflip task: its reward on constructed states, and the env that uses it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pbrl_envs
from pbrl_envs.suites.rewards import hopper_backflip

UPRIGHT_HEIGHT = 1.25
"""Hopper's torso height standing still (its initial qpos[1])."""


def observation(height=UPRIGHT_HEIGHT, angle=0.0, vx=0.0, pitch_rate=0.0, joint_velocities=(0.0, 0.0, 0.0)):
    """An 11-dim Hopper observation: qpos[1:] (height, angle, 3 joints), qvel (vx, vz, pitch, 3 joints)."""
    return np.array([height, angle, 0, 0, 0, vx, 0, pitch_rate, *joint_velocities], dtype=np.float32)


def test_upright_and_still_earns_nothing():
    assert hopper_backflip(observation(), np.zeros(3)) == 0.0
    # Pushing the joints while not rotating still earns nothing: every term is scaled by the rotation.
    assert hopper_backflip(observation(joint_velocities=(3, -2, 1)), np.ones(3)) == 0.0


def test_mid_backflip_is_rewarded_by_height_speed_and_effort():
    # Torso upside down (angle pi), 1.6 m up, rotating backwards at 6 rad/s, sliding back at 0.5 m/s,
    # joints moving with the torques: backroll 6, vel_act 1*2 + 1*1 + 1*0 = 3.
    mid_flip = observation(height=1.6, angle=np.pi, vx=-0.5, pitch_rate=-6.0, joint_velocities=(2, 1, 0))
    expected = 6.0 * (1 + 0.3 * 1.6 + 0.1 * 3.0 + 0.05 * 0.5)
    assert hopper_backflip(mid_flip, np.ones(3)) == pytest.approx(expected, rel=1e-6)
    # Higher is better, for the same rotation.
    low = observation(height=0.8, pitch_rate=-6.0)
    high = observation(height=1.8, pitch_rate=-6.0)
    assert hopper_backflip(high, np.zeros(3)) > hopper_backflip(low, np.zeros(3)) > 0


def test_forward_rotation_is_penalised_and_landing_ends_the_reward():
    assert hopper_backflip(observation(pitch_rate=+4.0), np.zeros(3)) == pytest.approx(
        -4.0 * (1 + 0.3 * 1.25)
    )
    # Landed after a full turn (angle -2 pi), no rotation left: nothing more to earn.
    landed = observation(height=1.2, angle=-2 * np.pi, vx=-0.3)
    assert hopper_backflip(landed, np.ones(3)) == 0.0


def test_the_env_scores_each_step_on_the_observation_it_was_taken_in():
    env = gym.make("PbRL/Hopper-backflip-oracle-v0", reveal_reward=True)
    observation_before, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(300):
        action = rng.uniform(-1, 1, size=3).astype(np.float32)
        observation_after, reward, terminated, truncated, _ = env.step(action)
        assert reward == pytest.approx(hopper_backflip(observation_before, action))
        assert not terminated  # no unhealthy termination: a fallen hopper keeps its episode
        observation_before = observation_after
    env.close()


def test_backflip_ids_protocol_and_human_teacher_are_registered():
    spec = pbrl_envs.tasks()["Hopper-backflip"]
    assert (spec.source, spec.native_id, spec.episode_length) == ("gymnasium_mujoco", "Hopper-v5", 1000)
    for teacher in ("oracle", "mistake0.4", "human"):
        assert f"PbRL/Hopper-backflip-{teacher}-v0" in gym.registry
    protocol = pbrl_envs.protocol_for("Hopper-backflip", 0.4)
    assert (protocol.total_feedback, protocol.feedback_per_session) == (100, 10)
    assert (protocol.feedback_every, protocol.unsupervised_steps) == (20000, 19000)

"""The replay buffer: reward hooks, on-demand labelling, wrap-around, seeded sampling, state round trip."""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces

from rime_agent.buffer import PbRLReplayBuffer

BOX = spaces.Box(-10, 10, (2,), np.float32)


def filled(capacity: int, n: int, seed: int = 0) -> PbRLReplayBuffer:
    buf = PbRLReplayBuffer(capacity, BOX, BOX, seed=seed)
    for i in range(n):
        obs = np.array([i, -i], np.float32)
        buf.add_step(obs, obs + 1, np.full(2, 0.5, np.float32), done=i % 10 == 9, timeout=i % 10 == 9,
                     step_id=1000 + i, episode=i // 10)  # fmt: skip
    return buf


def test_labeller_rewards_every_sampled_transition_even_new_ones():
    buf = filled(50, 20)
    buf.labeller = lambda obs, act: obs[:, 0] + act[:, 0]
    buf.relabel()
    for i in range(20, 35):  # new transitions, labelled only when a batch contains one
        o = np.array([i, -i], np.float32)
        buf.add_step(o, o, np.full(2, 0.5, np.float32), False, False, 1000 + i, i // 10)
        batch = buf.sample(16)
        assert torch.allclose(batch.rewards.squeeze(1), batch.observations[:, 0] + 0.5)


def test_sample_reward_hook_sees_the_batch_and_all_states():
    buf = filled(50, 20)
    seen = {}

    def hook(obs, actions, stored):
        seen["n"] = stored.shape[0]
        return obs[:, 0] * 0 + 7.0

    buf.sample_reward = hook
    batch = buf.sample(8)
    assert seen["n"] == 20 and (batch.rewards == 7.0).all()


def test_timeouts_do_not_end_bootstrapping():
    buf = filled(50, 20)
    batch = buf.sample(256)
    assert (batch.dones == 0).all()  # every episode end here is a time-limit truncation


def test_chronological_order_after_wrap_around():
    buf = filled(8, 13)
    rows, step_ids, episodes = buf.chronological()
    assert step_ids.tolist() == list(range(1005, 1013))
    assert episodes.tolist() == [0] * 5 + [1] * 3
    assert buf.observations[rows, 0, 0].tolist() == list(range(5, 13))


def test_relabel_handles_a_wrapped_buffer():
    buf = filled(8, 13)
    buf.labeller = lambda obs, act: obs[:, 0] * 2
    buf.relabel()
    rows, _, _ = buf.chronological()
    assert buf.rewards[rows, 0].tolist() == [2.0 * i for i in range(5, 13)]


def test_sampling_uses_its_own_seeded_generator():
    np.random.seed(123)  # noqa: NPY002
    a = filled(50, 30, seed=4).sample(10).observations
    np.random.seed(999)  # noqa: NPY002  (the global RNG does not matter)
    b = filled(50, 30, seed=4).sample(10).observations
    assert torch.equal(a, b)


def test_state_dict_round_trip():
    buf = filled(8, 13)
    buf.labeller = lambda obs, act: obs[:, 0]
    buf.relabel()
    buf.sample(4)
    copy = PbRLReplayBuffer(8, BOX, BOX, seed=99)
    copy.load_state_dict(buf.state_dict())
    assert copy.chronological()[1].tolist() == buf.chronological()[1].tolist()
    assert (copy.added, copy.labelled, len(copy)) == (buf.added, buf.labelled, len(buf))
    assert torch.equal(copy.sample(5).observations, buf.sample(5).observations)

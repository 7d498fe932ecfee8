"""People as a crowd (issue 44): the labelling app's export carries who answered in the labeller field that a
simulated crowd's export uses, so both load and aggregate alike."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from human_helpers import Labeller, human_env

from pbrl_envs.datasets import aggregate_dataset, labeller_rows, load_dataset
from pbrl_envs.human import LabelStore, write_dataset


def test_human_and_simulated_crowds_load_alike(tmp_path):
    """The labelling app's export fills the same labeller field, so one loader takes both."""
    env = human_env(tmp_path, run_name="run-h", labeller=None)
    people = [Labeller(LabelStore(tmp_path), name, lambda a, b: "left", count=2) for name in ("ann", "bo")]
    for person in people:
        person.start()
    env.query([0, 20, 40, 60], [100, 120, 140, 160])
    for person in people:
        person.join()
    human = load_dataset(write_dataset(LabelStore(tmp_path), tmp_path / "people.npz"))
    assert set(human["labeller"].tolist()) == {"ann", "bo"}
    rows = labeller_rows(human)
    merged = aggregate_dataset(human, "majority")
    assert rows.pair.tolist() == [0, 1, 2, 3] and merged["labels"].tolist() == [0.0] * 4
    env.close()


def test_a_simulated_crowd_export_aggregates_through_the_same_loader(tmp_path):
    env = gym.make("PbRL/Reacher-crowdadversary_k3-v0")
    env.reset(seed=0)
    for _ in range(100):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.unwrapped.query([0, 10, 50], [25, 20, 75])
    crowd = load_dataset(env.unwrapped.export_preferences(str(tmp_path / "crowd.npz")))
    rows = labeller_rows(crowd)
    assert rows.pair.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert np.isin(aggregate_dataset(crowd, "dawid-skene")["labels"], (0.0, 0.5, 1.0)).all()

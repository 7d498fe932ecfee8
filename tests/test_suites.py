"""Every task: the static table matches the installed suites, and each passes Gymnasium's checker."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pbrl_envs
from pbrl_envs.suites import table

TASKS = pbrl_envs.tasks()


def test_table_matches_the_installed_dm_control_suite():
    from dm_control import suite

    assert set(table.DM_CONTROL_TASKS) == set(suite.ALL_TASKS)


def test_table_matches_the_installed_metaworld():
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    assert set(table.METAWORLD_TASKS) == set(ALL_V3_ENVIRONMENTS)


def test_table_matches_the_registered_gymnasium_episode_lengths():
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    for native, length in table.GYMNASIUM_MUJOCO_TASKS + table.GYMNASIUM_ROBOTICS_TASKS:
        assert gym.spec(native).max_episode_steps == length, native


def test_tasks_lists_sources_lengths_and_the_paper_six():
    assert len(TASKS) == 51 + 50 + 11 + 4 + 1  # dm_control, Meta-World, MuJoCo, Fetch, Hopper-backflip
    assert {name for name, spec in TASKS.items() if spec.in_paper} == set(pbrl_envs.PAPER_TASKS)
    assert TASKS["Quadruped-walk"].source == "dm_control" and TASKS["Quadruped-walk"].episode_length == 1000
    assert TASKS["Sweep-into"].native_id == "sweep-into-v3" and TASKS["Sweep-into"].episode_length == 500
    assert TASKS["FetchPushDense"].segment_length == 25
    with pytest.raises(TypeError):
        TASKS["Hammer"] = TASKS["Walker-walk"]  # read-only view


@pytest.mark.parametrize("task", list(TASKS))
def test_gymnasium_check_env(task):
    env = gym.make(pbrl_envs.env_id(task, "mistake0.1"))
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.ndim == 1
    assert env.observation_space.contains(obs)
    env.close()


def test_stable_baselines3_check_env_on_the_paper_tasks():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for task in pbrl_envs.PAPER_TASKS:
        sb3_check_env(gym.make(pbrl_envs.env_id(task)), warn=True)


def test_dm_control_observations_are_flattened_in_spec_order():
    from dm_control import suite

    env = gym.make("PbRL/Walker-walk-oracle-v0")
    obs, _ = env.reset(seed=4)
    reference = suite.load("walker", "walk", task_kwargs={"random": 4})
    timestep = reference.reset()
    assert list(timestep.observation) == ["orientations", "height", "velocity"]
    expected = np.concatenate([np.ravel(v) for v in timestep.observation.values()]).astype(np.float32)
    np.testing.assert_array_equal(obs, expected)
    action = np.full(6, 0.3, dtype=np.float32)
    obs, *_ = env.step(action)
    expected = np.concatenate([np.ravel(v) for v in reference.step(action).observation.values()])
    np.testing.assert_allclose(obs, expected.astype(np.float32))


@pytest.mark.parametrize(
    ("task", "length"), [("Walker-walk", 1000), ("Hammer", 500), ("FetchReachDense", 50)]
)
def test_native_episode_length(task, length):
    env = gym.make(pbrl_envs.env_id(task), reveal_reward=True)
    env.reset(seed=0)
    for step in range(1, length + 1):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (step == length)
    assert info["true_episode"]["l"] == length


def test_shorter_episodes_through_episode_length():
    env = gym.make("PbRL/Walker-walk-oracle-v0", episode_length=120, segment_length=30)
    env.reset(seed=0)
    ends = [i for i in range(300) if env.step(env.action_space.sample())[3] and env.reset()]
    assert ends == [119, 239]


def _initial_observations(task: str, seed: int, resets: int) -> np.ndarray:
    env = gym.make(pbrl_envs.env_id(task))
    first, _ = env.reset(seed=seed)
    observations = [first]
    for _ in range(resets - 1):
        env.step(env.action_space.sample() * 0)
        observations.append(env.reset()[0])
    return np.array(observations)


@pytest.mark.parametrize("task", ["Hammer", "Sweep-into", "Button-press", "Walker-walk"])
def test_every_reset_rerandomises_reproducibly_from_the_seed(task):
    a = _initial_observations(task, seed=11, resets=4)
    np.random.seed(12345)  # noqa: NPY002  Meta-World's trap: its default draws from the global RNG
    b = _initial_observations(task, seed=11, resets=4)
    c = _initial_observations(task, seed=12, resets=4)
    np.testing.assert_array_equal(a, b)
    assert all(not np.array_equal(a[i], a[i + 1]) for i in range(3)), "positions must change every reset"
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("task", ["Cheetah-run", "Hammer", "HalfCheetah"])
def test_any_nonnegative_seed_works_and_seeds_beyond_32_bits_still_differ(task):
    big = _initial_observations(task, seed=2**40, resets=2)
    np.testing.assert_array_equal(big, _initial_observations(task, seed=2**40, resets=2))
    assert not np.array_equal(big, _initial_observations(task, seed=2**40 + 1, resets=2))


def test_lqr_is_the_same_task_in_every_process():
    def run() -> tuple[np.ndarray, np.ndarray]:
        env = gym.make("PbRL/Lqr-lqr_2_1-oracle-v0").unwrapped
        observation, _ = env.reset(seed=3)
        for _ in range(20):
            observation, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
        return observation, env._sim._dm_env.physics.model.jnt_stiffness.copy()

    np.random.seed(1)  # noqa: NPY002  LQR's default draws its model from the global RNG
    a = run()
    np.random.seed(2)  # noqa: NPY002
    b = run()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_metaworld_reports_success_every_step():
    env = gym.make("PbRL/Button-press-oracle-v0")
    env.reset(seed=0)
    for _ in range(5):
        info = env.step(env.action_space.sample())[-1]
        assert isinstance(info["is_success"], bool)
    assert set(info) == {"step_id", "episode_id", "is_success"}


def test_native_info_is_withheld_because_it_reveals_the_reward():
    env = gym.make("PbRL/HalfCheetah-oracle-v0")
    env.reset(seed=0)
    info = env.step(env.action_space.sample())[-1]
    assert set(info) == {"step_id", "episode_id"}


@pytest.mark.parametrize("task", ["Walker-walk", "Hammer", "HalfCheetah", "FetchReachDense"])
def test_rgb_array_rendering_of_every_source(task):
    env = gym.make(pbrl_envs.env_id(task), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    env.close()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5, "a blank frame means the renderer did not draw the scene"


@pytest.mark.parametrize("task", ["Walker-walk", "Hammer"])
def test_render_shows_the_view_that_clips_of_segments_are_drawn_from(task):
    from pbrl_envs.human.render import ClipConfig, ClipRenderer

    env = gym.make(pbrl_envs.env_id(task), render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    frame = env.render().astype(np.int16)
    clips = ClipRenderer(env.simulator, ClipConfig(shadows=True))
    clip_frame = clips.frames(env.simulator.physics_state()[None])[0].astype(np.int16)
    clips.close()
    env.close()
    # The free camera (dm_control's own default) or Meta-World's default view differ by 20-90 levels.
    assert np.abs(frame - clip_frame).mean() < 2.0


def _reach_then_leave(leave_at: int):
    """FetchReach: from the gripper (obs 10:13) to the goal (13:16), and up from step ``leave_at``."""
    steps = itertools.count()

    def act(obs: np.ndarray) -> np.ndarray:
        direction = obs[13:16] - obs[10:13] if next(steps) % 50 < leave_at else np.array([0.0, 0.0, 1.0])
        return np.clip(np.r_[10 * direction, 0.0], -1, 1).astype(np.float32)

    return act


@pytest.mark.parametrize(
    ("metric", "leave_at", "expected"),
    [("final_success_rate", 50, 100.0), ("final_success_rate", 30, 0.0), ("success_rate", 30, 100.0)],
)
def test_fetch_counts_success_at_the_last_step_and_meta_world_at_any_step(metric, leave_at, expected):
    assert pbrl_envs.protocol_for("FetchReachDense").metric == "final_success_rate"
    assert pbrl_envs.protocol_for("Door-open").metric == "success_rate"
    env = gym.make(pbrl_envs.env_id("FetchReachDense"), feedback_budget=0)
    assert env.unwrapped.episode_length == 50
    evaluator = pbrl_envs.Evaluator(env, metric, seed=0)
    assert evaluator.evaluate(_reach_then_leave(leave_at), episodes=3) == expected


def test_an_unknown_metric_names_the_allowed_ones():
    env = gym.make(pbrl_envs.env_id("Reacher"), feedback_budget=0)
    with pytest.raises(
        ValueError, match="unknown metric 'success'; allowed: return, success_rate, final_success_rate"
    ):
        pbrl_envs.Evaluator(env, "success", seed=0)

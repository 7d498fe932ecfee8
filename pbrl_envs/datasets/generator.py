"""Offline preference datasets with known noise: task x policy x teacher x pairs -> Minari + noisy pairs.

:func:`generate` rolls a policy (uniform random, or a SAC actor snapshot) out for some episodes in
``PbRL/{task}-{teacher}-v0``, draws pairs of segments uniformly from every episode, asks the env's teacher
about them (the same keyed noise an online run meets) and writes

- ``OUT/prefs.npz``: the pairs in the shared format, indexed into the Minari dataset (and, with
  ``include_truth``, the evaluation-only rational labels and corrupted flags);
- ``OUT/minari/{dataset_id}/``: every rolled-out episode as a Minari dataset (true rewards with
  ``include_truth``, else zeros).

Everything is drawn from the seed: the same spec writes byte-identical labels. So offline PbRL methods
(Preference Transformer, IPL-style, OPRL) can be compared on exactly the same corrupted labels, with the
corruption flags at hand for analysis.

Example:
    >>> import tempfile
    >>> from pbrl_envs.datasets import OfflineSpec, generate, load_dataset
    >>> spec = OfflineSpec("Reacher", teacher="mistake0.3", num_pairs=20, episodes=4, seed=0)
    >>> made = generate(spec, tempfile.mkdtemp())
    >>> data = load_dataset(made.pairs_path)
    >>> len(data["labels"]), made.dataset_id
    (20, 'pbrl/Reacher/random-mistake0_3-s0-v0')
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from pbrl_envs.datasets.export import default_dataset_id
from pbrl_envs.datasets.minari_export import write_minari
from pbrl_envs.datasets.pairs import pair_arrays
from pbrl_envs.datasets.policies import make_policy
from pbrl_envs.datasets.runs import run_from_env
from pbrl_envs.datasets.schema import write_dataset
from pbrl_envs.registration import env_id
from pbrl_envs.suites import TASKS
from pbrl_envs.teachers import parse_spec


@dataclass(frozen=True)
class OfflineSpec:
    """What :func:`generate` makes.

    Attributes:
        task: A task name from :func:`pbrl_envs.tasks` (e.g. ``"Walker-walk"``).
        teacher: Any teacher spec (``"mistake0.3"``, ``"mistake0.1_skip0.1"``, ``"stochastic1"``...), or a
            crowd (``"crowdmixed_k3"``: ``num_pairs`` pairs, each labelled by k members, one row a label).
        policy: ``"random"``, ``"linear"`` (:mod:`pbrl_envs.datasets.policies`), or the path of a SAC actor
            snapshot (``.npz``, as ``benchmarks/reward_robustness.py`` caches them under
            ``cache/snapshots/``).
        num_pairs: Pairs of segments labelled.
        episodes: Episodes rolled out (each of the task's episode length, or ``episode_length``).
        seed: Everything (the simulator, the policy's and the noise's draws, the pairs) comes from it.
        action_noise: Gaussian noise added to a snapshot's actions (standard deviation).
        segment_length: Steps per segment (default: the task's, H = 50).
        episode_length: Shorter episodes than the task's native length.
        include_truth: Write the evaluation-only keys and the true rewards (else zeros).
    """

    task: str
    teacher: str = "mistake0.3"
    policy: str = "random"
    num_pairs: int = 1000
    episodes: int = 10
    seed: int = 0
    action_noise: float = 0.0
    segment_length: int | None = None
    episode_length: int | None = None
    include_truth: bool = False

    def __post_init__(self) -> None:
        """Refuse a spec that cannot be generated, naming the field."""
        if self.task not in TASKS:
            raise ValueError(f"task {self.task!r} is not a task of pbrl_envs.tasks()")
        parse_spec(self.teacher)
        for name in ("num_pairs", "episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {self.seed!r}")


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` wrote.

    Attributes:
        pairs_path: The pairs file.
        minari_root: The folder to set ``MINARI_DATASETS_PATH`` to.
        dataset_id: The Minari dataset's id.
        steps: Transitions in the Minari dataset.
        corrupted: Fraction of answered labels that differ from the rational ones, the equal teacher's ties
            left out: a 0.5 the Equal rule gives (returns closer than ``eps_equal * H * |mean step reward|``)
            is that teacher's answer, not a corruption. ``eval_corrupted`` in the file marks every answered
            label other than the rational one, those ties included.
        ties: Fraction of answered labels the equal teacher set to 0.5 (and a mistake could not flip).
    """

    pairs_path: Path
    minari_root: Path
    dataset_id: str
    steps: int
    corrupted: float
    ties: float


def generate(spec: OfflineSpec, out_dir: str | Path) -> Generated:
    """Roll out, label and write one offline preference dataset (see the module docstring).

    Raises:
        ValueError: The policy does not fit the task, or the episodes hold too few segments for
            ``num_pairs`` distinct pairs; or ``out_dir`` already holds this dataset.
    """
    out_dir = Path(out_dir)
    reset_seq, policy_seq, pair_seq = np.random.SeedSequence(spec.seed).spawn(3)
    env = _make_env(spec)
    pbrl = env.unwrapped
    policy = make_policy(spec.policy, env.action_space, pbrl.observation_space.shape[0],
                         np.random.default_rng(policy_seq), spec.action_noise)  # fmt: skip
    observation, _ = env.reset(seed=int(reset_seq.generate_state(1)[0]))
    for episode in range(spec.episodes):
        done = False
        while not done:
            observation, _, terminated, truncated, _ = env.step(policy(observation))
            done = terminated or truncated
        if episode + 1 < spec.episodes:
            observation, _ = env.reset()
    starts0, starts1 = draw_pairs(pbrl, spec.num_pairs, np.random.default_rng(pair_seq))
    pbrl.query(starts0, starts1)

    run = dataclasses.replace(
        run_from_env(env, run=f"{policy.name}-{pbrl.teacher_name}-s{spec.seed}"),
        info={"policy": policy.name, "seed": spec.seed, "episodes": spec.episodes,
              "action_noise": spec.action_noise, "teacher_seed": str(pbrl.teacher_seed)},
    )  # fmt: skip
    dataset_id = default_dataset_id(run)  # the rule pbrl-envs export follows too
    arrays = pair_arrays(run, include_truth=spec.include_truth)
    root = out_dir / "minari"
    index = write_minari(
        run, arrays, root, dataset_id, episodes="all", include_truth=spec.include_truth, env_spec=env.spec,
        description=f"{spec.episodes} episodes of policy {policy.name} on {spec.task}; {spec.num_pairs} "
        f"pairs labelled by teacher {pbrl.teacher_name} (pbrl_envs offline preferences, seed {spec.seed})",
    )  # fmt: skip
    path = write_dataset(out_dir / "prefs.npz", {**arrays, **index})
    log = pbrl.feedback_log()
    answered = ~log.skipped
    env.close()

    def share(flags: np.ndarray) -> float:
        return float(flags[answered].mean()) if answered.any() else 0.0

    return Generated(
        pairs_path=path, minari_root=root, dataset_id=dataset_id, steps=pbrl.num_steps,
        corrupted=share(log.corrupted & ~log.equal), ties=share(log.equal),
    )  # fmt: skip


def draw_pairs(pbrl: object, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` distinct pairs of different segments, uniformly over every segment of the held episodes.

    A pair and its swap count as one; which segment comes first is drawn too.
    """
    history, h = pbrl._history, pbrl.segment_length  # type: ignore[attr-defined]
    ids = np.arange(history.oldest_id, history.num_steps - h + 1)
    episodes = history.episodes
    valid = ids[episodes[ids % history.capacity] == episodes[(ids + h - 1) % history.capacity]]
    possible = len(valid) * (len(valid) - 1) // 2
    if possible < count:
        raise ValueError(
            f"num_pairs={count}, but the episodes hold {len(valid)} segments: {possible} distinct pairs"
        )
    chosen: dict[tuple[int, int], tuple[int, int]] = {}
    while len(chosen) < count:
        draws = rng.choice(valid, size=(2 * (count - len(chosen)) + 8, 2))
        for a, b in draws.tolist():
            if a != b and len(chosen) < count:
                chosen.setdefault((min(a, b), max(a, b)), (a, b))
    pairs = np.array(list(chosen.values()), dtype=np.int64)
    return pairs[:, 0], pairs[:, 1]


def _make_env(spec: OfflineSpec) -> gym.Env:
    """``PbRL/{task}-{teacher}-v0`` for any teacher spec, sized to hold every rolled-out step.

    A teacher outside the registered grid gets its own id through an ``EnvSpec`` (not a registration), so
    the Minari dataset's stored spec remakes exactly this env in any process.
    """
    config = parse_spec(spec.teacher)
    teacher = config.name
    task = TASKS[spec.task]
    length = spec.episode_length or task.episode_length
    base = gym.spec(env_id(spec.task, "oracle"))
    kwargs = {"task": spec.task, "teacher": teacher, "history_capacity": spec.episodes * length,
              "feedback_budget": spec.num_pairs * getattr(config, "redundancy", 1)}  # fmt: skip
    if spec.segment_length is not None:
        kwargs["segment_length"] = spec.segment_length
    if spec.episode_length is not None:
        kwargs["episode_length"] = spec.episode_length
    return gym.make(dataclasses.replace(base, id=env_id(spec.task, teacher), kwargs=kwargs))

"""Fixed pools of segments per task, from policies of several qualities: made once, cached, hash-checked.

A pool is what ``benchmarks/reward_robustness.py`` builds, made by the offline generator's policies
(:func:`pbrl_envs.datasets.policies.make_policy`): for each policy of the spec, ``episodes`` episodes of
``PbRL/{task}-oracle-v0`` with the true reward passed through (``reveal_reward``: the pool stores it,
learners never see it), cut into non-overlapping ``H``-step segments (an episode that ends early keeps
its whole segments). Every ``heldout_every``-th episode of each policy (the 3rd, 6th, ...) goes to the
held-out pool; the others to the training pool, which the track's sampler draws the labelled pairs from.

Policies (:attr:`PoolSpec.policies`): ``random`` (uniform), ``linear`` (a fixed random linear map, a cheap
deterministic policy of another quality), ``sac:STEPS`` (the snapshot of a true-reward SAC run after
``STEPS`` steps, ``SNAPSHOTS/{task}_sac_{STEPS}.npz``, the layout ``reward_robustness.py`` trains and
caches them in; ``SNAPSHOTS`` is ``CACHE/snapshots`` unless given, and the repository's own are in
``benchmarks/results/reward_robustness/cache/snapshots``), or the path of such a snapshot. Every policy
but ``random`` adds seeded Gaussian action noise of ``action_noise``. The default set is
``reward_robustness.py``'s: random and the SAC snapshots at 3000, 8000 and 20,000 steps.

Everything is drawn from ``seed``: the env resets (one stream) and each policy's draws (a stream per
policy, spawned from the seed by index, so adding a policy at the end leaves the others' segments alone).

**Cache.** A pool lives in ``CACHE/reward_pools/{task}-{id}/``: ``pool.npz`` and ``spec.json``. ``id`` is
the first 12 hex digits of the SHA-256 of the spec's defining fields (:meth:`PoolSpec.defining`, which
hold each snapshot's own SHA-256, so another snapshot is another pool); ``spec.json`` holds them, the
pool's content hash (:func:`content_hash`: SHA-256 over every array's name, dtype, shape and bytes) and,
for information only, the package versions it was made with. Reading a pool recomputes the content hash
and refuses, in one line, a pool whose hash or spec does not match or that cannot be read: two users of
one spec train on byte-identical segments, or are told they do not.

Example:
    >>> import tempfile
    >>> spec = PoolSpec("Reacher", policies=("random", "linear"), episodes=3, seed=0)
    >>> pool = load_pool(spec, tempfile.mkdtemp())
    >>> pool.obs.shape, int(pool.held_out.sum()), pool.policy_names
    ((12, 25, 10), 4, ('random', 'linear'))
"""

from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.atomic import atomic_path

FORMAT = "pbrl_envs.reward_pool/1"
"""Written into every ``spec.json``."""
DEFAULT_POLICIES = ("random", "sac:3000", "sac:8000", "sac:20000")
"""``reward_robustness.py``'s four levels of quality."""
ARRAYS = ("obs", "act", "rewards", "policy", "episode", "held_out")
"""The arrays of ``pool.npz``, in the content hash's order."""


@dataclass(frozen=True)
class PoolSpec:
    """What a pool is made of.

    Attributes:
        task: A task of :func:`pbrl_envs.tasks`.
        policies: Policy sources, in order (see the module docstring).
        episodes: Episodes per policy (at least ``heldout_every``, so each policy has a held-out one).
        action_noise: Gaussian action noise of every policy but ``random`` (standard deviation).
        seed: The root of every draw.
        segment_length: Steps per segment (``None``: the task's, H = 50, or 25 for 50-step tasks).
        heldout_every: Every this-many-th episode of each policy is held out.
    """

    task: str
    policies: tuple[str, ...] = DEFAULT_POLICIES
    episodes: int = 6
    action_noise: float = 0.3
    seed: int = 0
    segment_length: int | None = None
    heldout_every: int = 3

    def __post_init__(self) -> None:
        """Refuse a spec that cannot be made, in one line naming the field."""
        from pbrl_envs.suites import TASKS

        if self.task not in TASKS:
            raise ValueError(
                f"task {self.task!r} is not a task of pbrl_envs.tasks() (e.g. Walker-walk, Hammer)"
            )
        object.__setattr__(self, "policies", tuple(self.policies))
        if not self.policies or not all(isinstance(p, str) and p for p in self.policies):
            raise ValueError(f"policies must be a non-empty list of policy names, got {self.policies!r}")
        for name, low in (("episodes", self.heldout_every), ("seed", 0), ("heldout_every", 2)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"pool {name} must be an int >= {low}, got {value!r}")
        length = self.segment_length
        if length is not None and (isinstance(length, bool) or not isinstance(length, int) or length < 1):
            raise ValueError(f"segment_length must be an int >= 1 or None, got {length!r}")
        if isinstance(self.action_noise, bool) or not (
            isinstance(self.action_noise, int | float) and self.action_noise >= 0
        ):
            raise ValueError(f"action_noise must be a number >= 0, got {self.action_noise!r}")

    def snapshot(self, policy: str, snapshots: Path) -> Path | None:
        """The snapshot file a policy source names in the folder ``snapshots`` (``None``: random, linear)."""
        if policy in ("random", "linear"):
            return None
        kind, colon, steps = policy.partition(":")
        if kind == "sac" and colon:
            return snapshots / f"{self.task}_sac_{steps}.npz"
        return Path(policy)

    def defining(self, snapshots: Path) -> dict[str, Any]:
        """The fields that decide the pool's content (its id hashes them), each snapshot by its SHA-256.

        Raises:
            ValueError: A policy is none of the allowed forms, or its snapshot file is missing.
        """
        hashes = {}
        for policy in self.policies:
            path = self.snapshot(policy, snapshots)
            if path is None:
                continue
            if path.suffix != ".npz" or not path.is_file():
                hint = (
                    "train and cache it with benchmarks/reward_robustness.py (a true-reward SAC run), or "
                    "give --snapshots the folder that holds it"
                    if policy.startswith("sac:")
                    else "allowed: random, linear, sac:STEPS (a cached snapshot) or the path of an .npz "
                    "snapshot"
                )
                raise ValueError(f"pool policy {policy!r}: no snapshot file {path}; {hint}")
            hashes[policy] = hashlib.sha256(path.read_bytes()).hexdigest()
        return {"format": FORMAT, **asdict(self), "policies": list(self.policies), "snapshots": hashes}


@dataclass(frozen=True)
class Pool:
    """One task's segments. ``S`` segments of ``H`` steps.

    Attributes:
        obs: float32 ``(S, H, obs_dim)``: each step's observation, the one its action was taken in.
        act: float32 ``(S, H, act_dim)``.
        rewards: float64 ``(S, H)``: the true per-step rewards (evaluation and teachers only).
        policy: int64 ``(S,)``: the index of the policy in :attr:`policy_names` that made the segment.
        episode: int64 ``(S,)``: the episode of that policy it comes from.
        held_out: bool ``(S,)``: in the held-out pool.
        policy_names: The spec's policy sources.
        content_hash: :func:`content_hash` of the arrays.
        folder: The cache folder it was read from.
    """

    obs: np.ndarray
    act: np.ndarray
    rewards: np.ndarray
    policy: np.ndarray
    episode: np.ndarray
    held_out: np.ndarray
    policy_names: tuple[str, ...]
    content_hash: str
    folder: Path

    @property
    def train(self) -> np.ndarray:
        """int64 indices of the training pool's segments."""
        return np.flatnonzero(~self.held_out)

    @property
    def heldout(self) -> np.ndarray:
        """int64 indices of the held-out pool's segments."""
        return np.flatnonzero(self.held_out)

    @property
    def returns(self) -> np.ndarray:
        """float64 ``(S,)``: each segment's true return."""
        return self.rewards.sum(axis=1)

    @property
    def pool_id(self) -> str:
        """The cache folder's name, ``{task}-{id}``."""
        return self.folder.name

    def summary(self) -> dict[str, Any]:
        """What a record keeps of the pool: id, content hash, spec and sizes."""
        spec = json.loads((self.folder / "spec.json").read_text())
        return {"id": self.pool_id, "content_hash": self.content_hash, "spec": spec["spec"],
                "segments": int(len(self.obs)), "train_segments": int((~self.held_out).sum()),
                "heldout_segments": int(self.held_out.sum()),
                "segment_length": int(self.obs.shape[1])}  # fmt: skip


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) over each of :data:`ARRAYS`' name, dtype, shape and C-order bytes, in that order.

    Example:
        >>> a = {k: np.zeros((2, 1)) for k in ARRAYS}
        >>> content_hash(a) == content_hash({k: v.copy() for k, v in a.items()}), len(content_hash(a))
        (True, 64)
    """
    digest = hashlib.sha256()
    for name in ARRAYS:
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def snapshots_folder(cache: str | Path, snapshots: str | Path | None = None) -> Path:
    """Where ``sac:STEPS`` snapshots are found: ``snapshots``, or else ``CACHE/snapshots``."""
    return Path(cache) / "snapshots" if snapshots is None else Path(snapshots)


def pool_folder(spec: PoolSpec, cache: str | Path, snapshots: str | Path | None = None) -> Path:
    """``CACHE/reward_pools/{task}-{id}``: ``id`` hashes :meth:`PoolSpec.defining`."""
    text = json.dumps(spec.defining(snapshots_folder(cache, snapshots)), sort_keys=True)
    return Path(cache) / "reward_pools" / f"{spec.task}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def load_pool(spec: PoolSpec, cache: str | Path, snapshots: str | Path | None = None) -> Pool:
    """The pool of ``spec`` from ``cache`` (snapshots from :func:`snapshots_folder`), made first if missing.

    Raises:
        ValueError: The cached pool is damaged (one line naming the folder: unreadable, another spec, or a
            content hash that does not match), or the spec cannot be made.
    """
    folder, found = pool_folder(spec, cache, snapshots), snapshots_folder(cache, snapshots)
    if not (folder / "spec.json").exists():
        make_pool(spec, found, folder)
    return read_pool(folder, spec.defining(found))


def read_pool(folder: Path, defining: dict[str, Any] | None = None) -> Pool:
    """The pool cached in ``folder``, its content hash (and spec, if ``defining`` is given) checked."""
    where = f"pool cache {folder}"
    fix = f"delete {folder} to make it again"
    try:
        stored = json.loads((folder / "spec.json").read_text())
        with np.load(folder / "pool.npz", allow_pickle=False) as data:
            arrays = {name: data[name] for name in ARRAYS}
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        zipfile.BadZipFile,
    ) as error:  # a cut, edited or missing file
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ValueError(f"{where} cannot be read ({reason}); {fix}") from None
    if not isinstance(stored, dict) or "content_hash" not in stored or "spec" not in stored:
        raise ValueError(f"{where}: spec.json is not a pool spec; {fix}")
    if defining is not None and stored["spec"] != json.loads(json.dumps(defining)):
        raise ValueError(f"{where}: spec.json describes another pool than its folder name's; {fix}")
    found = content_hash(arrays)
    if found != stored["content_hash"]:
        raise ValueError(
            f"{where} is damaged: pool.npz hashes to {found[:12]}, spec.json says "
            f"{stored['content_hash'][:12]}; {fix}"
        )
    return Pool(**arrays, policy_names=tuple(stored["spec"]["policies"]), content_hash=found, folder=folder)


def make_pool(spec: PoolSpec, snapshots: Path, folder: Path) -> None:
    """Roll the spec's policies out and write ``folder`` (through a temporary folder, renamed at the end)."""
    from pbrl_envs.benchmark.cell import provenance

    arrays = roll_out(spec, snapshots)
    temporary = folder.with_name(f".{folder.name}.making")
    shutil.rmtree(temporary, ignore_errors=True)
    temporary.mkdir(parents=True)
    with atomic_path(temporary / "pool.npz") as path, path.open("wb") as handle:
        np.savez_compressed(handle, **arrays)
    made_with = provenance()["versions"]
    document = {
        "spec": spec.defining(snapshots),
        "content_hash": content_hash(arrays),
        "made_with": made_with,
    }
    with atomic_path(temporary / "spec.json") as path:
        path.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    try:
        temporary.rename(folder)
    except OSError:  # another process made it first: keep theirs (the same content, or read_pool says not)
        shutil.rmtree(temporary, ignore_errors=True)


def roll_out(spec: PoolSpec, snapshots: Path) -> dict[str, np.ndarray]:
    """The pool's arrays (:data:`ARRAYS`), rolled out as the module docstring says."""
    import gymnasium as gym

    from pbrl_envs.datasets.policies import make_policy
    from pbrl_envs.registration import env_id

    kwargs = {"reveal_reward": True, "feedback_budget": 0}
    if spec.segment_length is not None:
        kwargs["segment_length"] = spec.segment_length
    env = gym.make(env_id(spec.task, "oracle"), **kwargs)
    h = env.unwrapped.segment_length
    resets, *streams = np.random.SeedSequence(spec.seed).spawn(1 + len(spec.policies))
    reset_rng = np.random.default_rng(resets)
    obs_dim = env.observation_space.shape[0]
    parts: dict[str, list[np.ndarray]] = {name: [] for name in ARRAYS}
    for k, (source, stream) in enumerate(zip(spec.policies, streams, strict=True)):
        snapshot = spec.snapshot(source, snapshots)
        noise = 0.0 if source == "random" else float(spec.action_noise)
        policy = make_policy(source if snapshot is None else str(snapshot), env.action_space, obs_dim,
                             np.random.default_rng(stream), noise)  # fmt: skip
        for episode in range(spec.episodes):
            observation, _ = env.reset(seed=int(reset_rng.integers(2**31)))
            o, a, r, done = [], [], [], False
            while not done:
                action = policy(observation)
                o.append(observation)
                a.append(action)
                observation, reward, terminated, truncated, _ = env.step(action)
                r.append(reward)
                done = terminated or truncated
            n = len(r) // h
            parts["obs"].append(np.asarray(o[: n * h], np.float32).reshape(n, h, -1))
            parts["act"].append(np.asarray(a[: n * h], np.float32).reshape(n, h, -1))
            parts["rewards"].append(np.asarray(r[: n * h], np.float64).reshape(n, h))
            parts["policy"].append(np.full(n, k, np.int64))
            parts["episode"].append(np.full(n, episode, np.int64))
            parts["held_out"].append(np.full(n, episode % spec.heldout_every == spec.heldout_every - 1))
    env.close()
    return {name: np.concatenate(values) for name, values in parts.items()}

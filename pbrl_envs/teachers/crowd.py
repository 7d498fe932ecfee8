"""Crowds of scripted teachers: many labellers with their own noise, each pair asked of 1 or ``k`` of them.

A crowd is a list of member teachers, each any scripted teacher spec (:class:`TeacherConfig`), and a
redundancy ``k``: every pair goes to ``k`` distinct members, who each give one label (and each label costs
one unit of an env's budget). Which members a pair meets is a seeded draw keyed on the canonical pair,
exactly as a teacher's noise is (:mod:`pbrl_envs.teachers.noise`): member ``m`` of pair ``(lo, hi)`` gets
the draw ``pair_uniform(assign_key[m], lo, hi)``, and the pair goes to the ``k`` members with the smallest
draws. So the same pair always meets the same members (and the swapped pair too), whatever was asked before
and in which order. Member ``m``'s own noise is that of ``ScriptedTeacher(member, seed=member_seed(m))``,
a seed derived from the crowd's seed and ``m``: two members with one spec still err independently.

Spec strings (the teacher part of an id, ``PbRL/Walker-walk-crowdmixed_k3-v0``)::

    crowd spec := "crowd" preset ["_k" k] | "crowd(" member ("," member)* ")" ["_k" k]
    preset     := "mixed" | "adversary" | "experts"        (see PRESETS)
    member     := any scripted teacher spec ("mistake0.3", "myopic0.9_mistake0.1", ...)

Example:
    >>> import numpy as np
    >>> crowd = CrowdTeacher("crowd(oracle,mistake1)_k2", seed=0)
    >>> out = crowd.label(np.ones((1, 3)), np.zeros((1, 3)), np.array([0]), np.array([5]), 0.5)
    >>> out.labels.tolist(), [crowd.config.labellers[m] for m in out.labeller], out.pair.tolist()
    ([0.0, 1.0], ['0:oracle', '1:mistake1'], [0, 0])
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from pbrl_envs.teachers.config import TeacherConfig
from pbrl_envs.teachers.noise import SeedLike, pair_uniform, resolve_seed
from pbrl_envs.teachers.scripted import Labels, ScriptedTeacher, _check_keys

__all__ = ["CROWD_TEACHERS", "PRESETS", "CrowdConfig", "CrowdLabels", "CrowdTeacher", "parse_spec"]

PRESETS: dict[str, tuple[str, ...]] = {
    # 5 members, mistake rates 0.05 to 0.4; the second is also myopic, the fourth also stochastic.
    "mixed": ("mistake0.05", "myopic0.9_mistake0.1", "mistake0.2", "stochastic1_mistake0.3", "mistake0.4"),
    # 4 careful members and one adversary who inverts every (non-tie) label.
    "adversary": ("mistake0.1", "mistake0.1", "mistake0.1", "mistake0.1", "mistake1"),
    # 10 members: 30% experts (mistake 0.05) and 70% novices (mistake 0.35).
    "experts": (*("mistake0.05",) * 3, *("mistake0.35",) * 7),
}
"""The crowd presets by name (``crowd{name}``), with their members in order (member ``m`` is index ``m``)."""

CROWD_TEACHERS: tuple[str, ...] = tuple(f"crowd{p}{k}" for p in PRESETS for k in ("", "_k3"))
"""Crowd teachers registered as env ids: each preset alone (``k = 1``) and with redundancy 3."""

_ASSIGN, _MEMBER = 0xC70BD, 0x3E3BE
"""Mixed with the crowd's seed: the assignment draws' keys, and each member's own seed."""
_SPEC = re.compile(r"crowd(?:(?P<preset>[a-z]+)|\((?P<members>[^()]*)\))(?:_k(?P<k>[^_]*))?")
_FORMS = (
    "allowed forms: crowd{preset}[_k{k}] with preset one of " + ", ".join(PRESETS)
    + ", or crowd(member,member,...)[_k{k}] with members any scripted teacher spec, "
    "e.g. 'crowdmixed_k3', 'crowd(mistake0.1,mistake0.3,myopic0.9)_k2'"
)  # fmt: skip


@dataclass(frozen=True)
class CrowdConfig:
    """A crowd of scripted teachers and how many of them label each pair.

    Attributes:
        members: The member teachers, ``M`` of them (specs are parsed into :class:`TeacherConfig`).
        redundancy: ``k`` in ``1..M``: distinct members asked per pair; each of their labels costs one unit.
        preset: The preset's name when ``members`` are a preset's (set by :meth:`parse`), else ``None``.

    Raises:
        ValueError: An empty crowd, a member spec that does not parse, a member that is itself a crowd, or
            a redundancy that is not an int in ``1..M`` (one line naming the value). Nothing is built then.

    Example:
        >>> CrowdConfig(("mistake0.1", "mistake0.3"), redundancy=2).name
        'crowd(mistake0.1,mistake0.3)_k2'
        >>> CrowdConfig.parse("crowdadversary").labellers[-1]
        '4:mistake1'
    """

    members: tuple[TeacherConfig, ...]
    redundancy: int = 1
    preset: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        """Check every field first, then store the parsed members (a refused config is never built)."""
        members = tuple(self.members) if not isinstance(self.members, str) else (self.members,)
        if not members:
            raise ValueError(f"a crowd needs at least one member, got 0 ({_FORMS})")
        parsed = []
        for index, member in enumerate(members):
            if isinstance(member, TeacherConfig):
                parsed.append(member)
                continue
            if isinstance(member, str) and member.startswith("crowd"):
                raise ValueError(
                    f"crowd member {index} is {member!r}, a crowd: members are scripted teachers"
                )
            try:
                parsed.append(TeacherConfig.parse(member))
            except ValueError as error:
                raise ValueError(f"unknown crowd member spec {member!r} (member {index}): {error}") from None
        k = self.redundancy
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise ValueError(f"crowd redundancy k must be an int in 1..{len(parsed)}, got {k!r}")
        if k < 1:
            raise ValueError(f"crowd redundancy k={k} is below 1: each pair needs at least one labeller")
        if k > len(parsed):
            raise ValueError(f"crowd redundancy k={k} is larger than the crowd ({len(parsed)} members)")
        if self.preset is not None and tuple(m.name for m in parsed) != PRESETS.get(self.preset):
            raise ValueError(f"crowd preset {self.preset!r} does not have these members")
        object.__setattr__(self, "members", tuple(parsed))
        object.__setattr__(self, "redundancy", int(k))

    @property
    def size(self) -> int:
        """``M``, the number of members."""
        return len(self.members)

    @property
    def name(self) -> str:
        """The canonical spec (``crowd{preset}[_k{k}]``, ``crowd(m0,m1,...)[_k{k}]``); :meth:`parse` reads it.

        Example:
            >>> CrowdConfig.parse("crowd(mistake0.30)_k1").name
            'crowd(mistake0.3)'
        """
        body = self.preset if self.preset is not None else f"({','.join(m.name for m in self.members)})"
        return f"crowd{body}" + (f"_k{self.redundancy}" if self.redundancy > 1 else "")

    @property
    def labellers(self) -> tuple[str, ...]:
        """Each member's labeller id, ``"{m}:{spec}"`` (``"0:mistake0.05"``), as labels carry it."""
        return tuple(f"{m}:{member.name}" for m, member in enumerate(self.members))

    @property
    def eps_mistake(self) -> float:
        """The members' mean mistake rate (what picks an env's protocol row, as a teacher's own rate does)."""
        return float(np.mean([m.eps_mistake for m in self.members]))

    @classmethod
    def parse(cls, spec: str) -> CrowdConfig:
        """The crowd of a spec string (the module docstring's grammar).

        Raises:
            ValueError: One line naming the bad part: an unknown preset, a member spec, a ``k``.

        Example:
            >>> CrowdConfig.parse("crowdmixed_k3").redundancy, CrowdConfig.parse("crowdexperts").size
            (3, 10)
        """
        found = _SPEC.fullmatch(spec) if isinstance(spec, str) else None
        if found is None:
            raise ValueError(f"crowd spec {spec!r} does not parse; {_FORMS}")
        k_text = found["k"]
        if k_text is not None and not re.fullmatch(r"-?\d+", k_text):
            raise ValueError(f"crowd redundancy '_k{k_text}' in {spec!r} is not an integer; {_FORMS}")
        k = 1 if k_text is None else int(k_text)
        preset = found["preset"]
        if preset is not None:
            if preset not in PRESETS:
                raise ValueError(f"unknown crowd preset {preset!r} in {spec!r}; {_FORMS}")
            return cls(PRESETS[preset], k, preset)
        listed = found["members"]
        return cls(tuple(listed.split(",")) if listed else (), k)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: the members' specs, ``k`` and the preset."""
        members = [m.name for m in self.members]
        return {"members": members, "redundancy": self.redundancy, "preset": self.preset}


@dataclass(frozen=True, eq=False)
class CrowdLabels(Labels):
    """A crowd's labels: one row per member label, ``R = N * k`` rows, pair-major, members ascending.

    The :class:`Labels` arrays (``labels``, ``rational``, ``flipped``, ``skipped``, ``equal``,
    ``corrupted``) are ``(R,)`` and describe each member's label, plus:

    Attributes:
        pair: int64 ``(R,)``: the row of the input pairs the label is of (``np.repeat(arange(N), k)``).
        labeller: int64 ``(R,)``: the member who gave it, an index into :attr:`CrowdConfig.labellers`.
    """

    pair: np.ndarray
    labeller: np.ndarray


def parse_spec(spec: str | TeacherConfig | CrowdConfig) -> TeacherConfig | CrowdConfig:
    """A teacher spec string (scripted or crowd) or config, as its config.

    Example:
        >>> parse_spec("mistake0.3").name, parse_spec("crowdmixed").size
        ('mistake0.3', 5)
    """
    if isinstance(spec, (TeacherConfig, CrowdConfig)):
        return spec
    if isinstance(spec, str) and spec.startswith("crowd"):
        return CrowdConfig.parse(spec)
    return TeacherConfig.parse(spec)


class CrowdTeacher:
    """A stateless crowd of scripted teachers: which members label a pair, and their noise, keyed on the pair.

    Args:
        config: A :class:`CrowdConfig`, or a crowd spec string such as ``'crowdmixed_k3'``.
        seed: An int >= 0, a ``np.random.SeedSequence``, or None for fresh entropy.

    Attributes:
        config: The crowd.
        seed: The int seed; ``CrowdTeacher(config, seed=crowd.seed)`` repeats every label.
        members: Each member's :class:`ScriptedTeacher`, seeded by :meth:`member_seed`.

    Example:
        >>> crowd = CrowdTeacher("crowdmixed_k3", seed=7)
        >>> crowd.assign(np.array([0, 40]), np.array([40, 0])).tolist()  # a pair and its swap
        [[1, 3, 4], [1, 3, 4]]
    """

    def __init__(self, config: CrowdConfig | str, seed: SeedLike = None) -> None:
        if isinstance(config, str):
            config = CrowdConfig.parse(config)
        elif not isinstance(config, CrowdConfig):
            raise ValueError(f"config must be a CrowdConfig or a crowd spec string, got {config!r}")
        self.config: CrowdConfig = config
        self.seed: int = resolve_seed(seed)
        self._assign_keys = np.random.SeedSequence([self.seed, _ASSIGN]).generate_state(
            config.size, dtype=np.uint64
        )
        self.members: tuple[ScriptedTeacher, ...] = tuple(
            ScriptedTeacher(member, seed=self.member_seed(m)) for m, member in enumerate(config.members)
        )

    def __repr__(self) -> str:
        return f"CrowdTeacher({self.config.name!r}, seed={self.seed})"

    def member_seed(self, member: int) -> int:
        """The seed of member ``member``'s own noise (derived from the crowd's seed and the index)."""
        return resolve_seed(np.random.SeedSequence([self.seed, _MEMBER, int(member)]))

    def assign(self, keys0: np.ndarray, keys1: np.ndarray) -> np.ndarray:
        """int64 ``(N, k)``: the members each pair goes to, ascending; a function of the canonical pair alone.

        Args:
            keys0: int64 ``(N,)`` ids of the first segments.
            keys1: int64 ``(N,)`` ids of the second segments.
        """
        k0 = _check_keys("keys0", keys0, len(np.asarray(keys0)))
        k1 = _check_keys("keys1", keys1, len(k0))
        lo, hi = np.minimum(k0, k1), np.maximum(k0, k1)
        draws = np.stack([pair_uniform(key, lo, hi) for key in self._assign_keys], axis=1)
        chosen = np.argsort(draws, axis=1, kind="stable")[:, : self.config.redundancy]
        return np.sort(chosen, axis=1).astype(np.int64).reshape(len(k0), self.config.redundancy)

    def label(
        self,
        rewards0: np.ndarray,
        rewards1: np.ndarray,
        keys0: np.ndarray,
        keys1: np.ndarray,
        mean_step_reward: float,
    ) -> CrowdLabels:
        """Each pair's ``k`` member labels, as :meth:`ScriptedTeacher.label` takes its arguments.

        Returns:
            ``N * k`` rows: pair ``i``'s labels are rows ``i * k`` to ``(i + 1) * k``, by ascending member.

        Raises:
            ValueError: As :meth:`ScriptedTeacher.label` (bad rewards, keys or mean step reward).
        """
        n = len(np.asarray(keys0))
        k0, k1 = _check_keys("keys0", keys0, n), _check_keys("keys1", keys1, n)
        r0, r1 = np.asarray(rewards0), np.asarray(rewards1)
        if r0.ndim != 2 or r0.shape[0] != n or r1.shape != r0.shape:
            raise ValueError(
                f"rewards0 and rewards1 must be (N, H) arrays of one shape with N={n} pairs, "
                f"got shapes {r0.shape} and {r1.shape}"
            )
        chosen = self.assign(k0, k1)
        pair = np.repeat(np.arange(n, dtype=np.int64), self.config.redundancy)
        labeller = chosen.reshape(-1)
        rows: dict[str, np.ndarray] = {}
        answers = {}
        for m, member in enumerate(self.members):
            asked = pair[labeller == m]
            answers[m] = member.label(r0[asked], r1[asked], k0[asked], k1[asked], mean_step_reward)
        for name in ("labels", "rational", "flipped", "skipped", "equal", "corrupted"):
            dtype = np.float32 if name in ("labels", "rational") else bool
            out = np.zeros(len(pair), dtype=dtype)
            for m, answer in answers.items():
                out[labeller == m] = getattr(answer, name)
            rows[name] = out
        return CrowdLabels(**rows, pair=pair, labeller=labeller.copy())


def make_crowd_or_teacher(
    spec: str | TeacherConfig | CrowdConfig, seed: SeedLike = None
) -> ScriptedTeacher | CrowdTeacher:
    """The :class:`ScriptedTeacher` or :class:`CrowdTeacher` of any teacher spec (:func:`make_teacher`)."""
    config = parse_spec(spec)
    if isinstance(config, CrowdConfig):
        return CrowdTeacher(config, seed=seed)
    return ScriptedTeacher(config, seed=seed)

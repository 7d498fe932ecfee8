"""Crowds of teachers (issue 44): specs and presets, pair-keyed assignment, member noise, aggregation."""

from __future__ import annotations

import numpy as np
import pytest

from pbrl_envs.teachers import (
    CROWD_TEACHERS,
    PRESETS,
    CrowdConfig,
    CrowdLabels,
    CrowdTeacher,
    ScriptedTeacher,
    TeacherConfig,
    make_teacher,
    parse_spec,
)
from pbrl_envs.teachers.aggregate import AGGREGATORS, aggregate, to_frame


def _pairs(n: int, seed: int = 0, horizon: int = 8):
    rng = np.random.default_rng(seed)
    keys = rng.permutation(10 * n)[: 2 * n].astype(np.int64)
    return rng.normal(size=(n, horizon)), rng.normal(size=(n, horizon)), keys[:n], keys[n:]


def test_presets_parse_and_name_round_trips():
    assert len(CROWD_TEACHERS) == 2 * len(PRESETS)
    for spec in CROWD_TEACHERS:
        config = CrowdConfig.parse(spec)
        assert config.name == spec and CrowdConfig.parse(config.name) == config
        assert [m.name for m in config.members] == list(PRESETS[config.preset])
    mixed = CrowdConfig.parse("crowdmixed")
    rates = sorted(m.eps_mistake for m in mixed.members)
    assert rates[0] == 0.05 and rates[-1] == 0.4 and mixed.size == 5
    assert sum(m.gamma < 1 for m in mixed.members) == 1
    assert sum(m.beta is not None for m in mixed.members) == 1
    assert CrowdConfig.parse("crowdadversary").members[-1].eps_mistake == 1.0
    experts = CrowdConfig.parse("crowdexperts")
    assert [m.eps_mistake for m in experts.members].count(0.05) == 3 and experts.size == 10
    custom = CrowdConfig.parse("crowd(mistake0.30,myopic0.9_mistake0.1)_k2")
    assert custom.name == "crowd(mistake0.3,myopic0.9_mistake0.1)_k2" and custom.redundancy == 2
    assert custom.labellers == ("0:mistake0.3", "1:myopic0.9_mistake0.1")
    assert parse_spec("mistake0.3") == TeacherConfig(eps_mistake=0.3) and parse_spec(custom) is custom


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("crowd()", "a crowd needs at least one member, got 0"),
        ("crowd(mistake0.1,mistake9)", "unknown crowd member spec 'mistake9' (member 1)"),
        ("crowd(mistake0.1,banana)", "unknown crowd member spec 'banana' (member 1)"),
        ("crowdmixed_k6", "crowd redundancy k=6 is larger than the crowd (5 members)"),
        ("crowd(oracle)_k2", "crowd redundancy k=2 is larger than the crowd (1 members)"),
        ("crowdmixed_k0", "crowd redundancy k=0 is below 1"),
        ("crowdmixed_k-2", "crowd redundancy k=-2 is below 1"),
        ("crowdmixed_kx", "crowd redundancy '_kx' in 'crowdmixed_kx' is not an integer"),
        ("crowdnobody", "unknown crowd preset 'nobody'"),
        ("crowd(mistake0.1,crowdmixed)", "crowd member 1 is 'crowdmixed', a crowd"),
    ],
)
def test_bad_crowds_are_one_line_naming_the_value(spec, message):
    with pytest.raises(ValueError) as error:
        make_teacher(spec, seed=0)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_bad_redundancy_of_a_config_and_nothing_is_built():
    for k, message in [(0, "below 1"), (4, r"larger than the crowd \(3 members\)"), (1.5, "must be an int")]:
        with pytest.raises(ValueError, match=message):
            CrowdConfig(("oracle", "mistake0.1", "mistake0.2"), redundancy=k)
    with pytest.raises(ValueError, match="at least one member"):
        CrowdConfig((), redundancy=1)


def test_the_same_pair_meets_the_same_members_and_noise_whatever_the_order():
    crowd = CrowdTeacher("crowdmixed_k3", seed=11)
    r0, r1, k0, k1 = _pairs(400)
    whole = crowd.label(r0, r1, k0, k1, 0.3)
    assert isinstance(whole, CrowdLabels) and len(whole) == 1200
    by_pair = {(int(k0[i]), int(k1[i])): i for i in range(400)}

    def rows_of(out, i):
        at = out.pair == i
        return out.labeller[at].tolist(), out.labels[at].tolist()

    order = np.random.default_rng(5).permutation(400)
    shuffled = crowd.label(r0[order], r1[order], k0[order], k1[order], 0.3)
    swapped = crowd.label(r1, r0, k1, k0, 0.3)
    # ...and asked one at a time, in reverse, by a fresh teacher of the same seed
    fresh = CrowdTeacher("crowdmixed_k3", seed=11)
    singles = [fresh.label(r0[[i]], r1[[i]], k0[[i]], k1[[i]], 0.3) for i in reversed(range(400))]
    for j, i in enumerate(order):
        assert rows_of(shuffled, j) == rows_of(whole, i)
    for i in range(400):
        members, labels = rows_of(whole, i)
        assert rows_of(singles[399 - i], 0) == (members, labels)
        swapped_members, swapped_labels = rows_of(swapped, i)
        assert swapped_members == members and swapped_labels == [1.0 - x for x in labels]
    assert by_pair  # the pairs are distinct: every comparison above is of one pair
    # another seed assigns differently
    other = CrowdTeacher("crowdmixed_k3", seed=12).label(r0, r1, k0, k1, 0.3)
    assert (other.labeller != whole.labeller).any()


def test_each_member_labels_as_its_own_scripted_teacher_and_the_load_spreads():
    crowd = CrowdTeacher("crowdadversary_k3", seed=3)
    r0, r1, k0, k1 = _pairs(2000, seed=1)
    out = crowd.label(r0, r1, k0, k1, 0.0)
    assert (out.pair == np.repeat(np.arange(2000), 3)).all()
    for m, member in enumerate(crowd.config.members):
        rows = out.labeller == m
        alone = ScriptedTeacher(member, seed=crowd.member_seed(m)).label(
            r0[out.pair[rows]], r1[out.pair[rows]], k0[out.pair[rows]], k1[out.pair[rows]], 0.0
        )
        assert (alone.labels == out.labels[rows]).all() and (alone.corrupted == out.corrupted[rows]).all()
        assert abs(rows.sum() - 2000 * 3 / 5) < 120  # about k / M of the pairs each
    assert out.corrupted[out.labeller == 4].all()  # the adversary inverts every (non-tie) label
    assert 0.05 < out.corrupted[out.labeller == 0].mean() < 0.15
    # members of one spec still err independently
    assert (out.flipped[out.labeller == 0][:50] != out.flipped[out.labeller == 1][:50]).any()
    assert len({crowd.member_seed(m) for m in range(5)}) == 5


def test_a_crowd_of_one_at_k1_is_its_member():
    crowd = CrowdTeacher("crowd(mistake0.3)", seed=4)
    r0, r1, k0, k1 = _pairs(300, seed=2)
    out = crowd.label(r0, r1, k0, k1, 0.1)
    alone = ScriptedTeacher("mistake0.3", seed=crowd.member_seed(0)).label(r0, r1, k0, k1, 0.1)
    assert (out.labels == alone.labels).all() and (out.labeller == 0).all()


def test_crowd_label_refuses_bad_input():
    crowd = CrowdTeacher("crowdmixed", seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        crowd.label(np.full((2, 3), np.inf), np.zeros((2, 3)), np.array([0, 1]), np.array([2, 3]), 0.5)
    with pytest.raises(ValueError, match="one shape"):
        crowd.label(np.zeros((2, 3)), np.zeros((2, 4)), np.array([0, 1]), np.array([2, 3]), 0.5)
    with pytest.raises(ValueError, match="keys1"):
        crowd.label(np.zeros((2, 3)), np.zeros((2, 3)), np.array([0, 1]), np.array([2]), 0.5)


# ---------------------------------------------------------------------------------------------- aggregation
def test_majority_vote_against_a_hand_computed_case():
    pair = np.array([7, 7, 7, 3, 3, 3, 9, 9, 5, 5, 5, 8])
    labeller = np.array(["a", "b", "c", "a", "b", "c", "a", "b", "a", "b", "c", "c"])
    labels = np.array([1, 1, 0, 0, 0.5, 0, 0, 1, 0.5, 0.5, 1, np.nan], dtype=np.float32)
    out = aggregate(pair, labeller, labels, "majority")
    # by hand: 7 -> 1 (2 of 3), 3 -> 0 (2 of 3), 9 -> a 0-1 tie: 0.5, 5 -> 0.5 (2 of 3); 8 only skipped
    assert out.pair.tolist() == [7, 3, 9, 5]
    assert out.labels.tolist() == [1.0, 0.0, 0.5, 0.5]
    assert out.votes.tolist() == [3, 3, 2, 3] and out.labels.dtype == np.float32


def test_dawid_skene_is_crowd_kits_own():
    from crowdkit.aggregation import DawidSkene

    crowd = CrowdTeacher("crowdadversary_k3", seed=9)
    r0, r1, k0, k1 = _pairs(300, seed=4)
    out = crowd.label(r0, r1, k0, k1, 0.0)
    names = np.array(crowd.config.labellers)[out.labeller]
    ours = aggregate(out.pair, names, out.labels, "dawid-skene")
    frame = to_frame(out.pair, names, out.labels)
    assert list(frame.columns) == ["task", "worker", "label"] and len(frame) == 900
    direct = DawidSkene(n_iter=100).fit_predict(frame)
    assert ours.labels.tolist() == [float(direct.loc[p]) for p in ours.pair.tolist()]
    truth = out.rational[::3]
    majority = aggregate(out.pair, names, out.labels, "majority")
    # the adversary is found out: Dawid-Skene beats the vote here
    assert (ours.labels == truth).mean() > (majority.labels == truth).mean()


@pytest.mark.parametrize("method", sorted(AGGREGATORS))
def test_every_aggregator_runs(method):
    crowd = CrowdTeacher("crowdmixed_k3", seed=1)
    r0, r1, k0, k1 = _pairs(60, seed=3)
    out = crowd.label(r0, r1, k0, k1, 0.0)
    found = aggregate(out.pair, np.array(crowd.config.labellers)[out.labeller], out.labels, method)
    assert len(found) == 60 and np.isin(found.labels, (0.0, 0.5, 1.0)).all()
    assert (found.labels == out.rational[::3]).mean() > 0.7


def test_aggregate_refuses_bad_input():
    with pytest.raises(ValueError, match="unknown aggregator 'mean'"):
        aggregate([0], ["a"], [1.0], "mean")
    with pytest.raises(ValueError, match="one length"):
        aggregate([0, 1], ["a"], [1.0, 0.0])
    with pytest.raises(ValueError, match="got 0.7"):
        aggregate([0], ["a"], [0.7])
    empty = aggregate([0], ["a"], [np.nan])
    assert len(empty) == 0


def test_without_crowd_kit_aggregating_names_the_extra_in_one_line(python_without):
    code = (
        "import pbrl_envs\n"
        "from pbrl_envs.teachers.aggregate import aggregate\n"
        "assert 'pandas' not in sys.modules and 'crowdkit' not in sys.modules\n"
        "aggregate([0, 0], ['a', 'b'], [1.0, 1.0])\n"
    )
    result = python_without(["crowdkit"], code)
    last = result.stderr.strip().splitlines()[-1]
    assert result.returncode == 1 and last.startswith("pbrl_envs.extras.MissingExtra: "), result.stderr
    assert last.endswith(
        "aggregating a crowd's labels needs the [crowd] extra: pip install 'pbrl-envs[crowd]' "
        "(missing module 'crowdkit')"
    ), last


@pytest.mark.parametrize("module", ["pbrl_envs.teachers.crowd", "pbrl_envs.teachers.aggregate"])
def test_docstring_examples_run(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

"""Configs, presets, algorithm switches and the generated CLI, including bad values and their errors."""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import fields
from pathlib import Path

import gymnasium as gym
import pytest
from rime_helpers import FAST_ENV

import pbrl_envs
from rime_agent import ALGORITHMS, PRESETS, RIMEConfig
from rime_agent.cli import build_parser, config_from_args, main
from rime_agent.config import SECTIONS
from rime_agent.presets import resolve


def walker():
    return gym.make("PbRL/Walker-walk-mistake0.3-v0").unwrapped


def test_presets_resolve_from_the_env_protocol_and_the_papers_tables():
    env = walker()
    paper = resolve(RIMEConfig.preset("paper"), env.task, env.protocol, env.feedback_left)
    assert (
        paper.sac.net_arch == (1024, 1024)
        and paper.sac.batch_size == 1024
        and paper.sac.learning_rate == 5e-4
    )
    assert (paper.feedback.total, paper.feedback.per_session, paper.feedback.every) == (1000, 100, 20000)
    assert (paper.pretrain.seed_steps, paper.pretrain.unsupervised_steps, paper.run.total_steps) == (
        1000,
        9000,
        10**6,
    )
    assert paper.denoise.beta_decay == pytest.approx(1 / 30) and paper.denoise.alpha == 0.5
    cpu = resolve(RIMEConfig.preset("cpu"), env.task, env.protocol, env.feedback_left)
    assert cpu.sac.net_arch == (256, 256) and cpu.sac.batch_size == 256
    assert (cpu.feedback.total, cpu.feedback.per_session, cpu.feedback.every, cpu.run.total_steps) == (
        1000, 100, 10_000, 120_000,
    )  # fmt: skip
    assert cpu.warm_start.reset_critic is False  # RIME keeps the critic
    assert cpu.mrn.outer_batch == 100  # one session's labels, as the official MRN's bilevel_update


@pytest.mark.parametrize("preset", ["paper", "cpu"])
def test_reward_training_follows_the_official_scripts(preset):
    # run_parallel.sh: reward_update 50 / least_reward_update 15 (DMControl), 10 / 5 (Meta-World); the stop
    # rule `epoch > least` on 0-based epochs runs at least least + 2; train_RIME.py's warm-up is
    # int(1/3 * max_feedback / reward_batch * least + 0.5): 50 on Walker, 333 on Button Press and Hammer
    # (200 sessions); the cpu preset's 21 Meta-World sessions (Protocol.scaled) give int(21 * 5 / 3 + 0.5)
    metaworld = 333 if preset == "paper" else 35
    for env_id, epochs, warmup in [("PbRL/Walker-walk-mistake0.3-v0", (17, 50), 50),
                                   ("PbRL/Button-press-mistake0.3-v0", (7, 10), metaworld),
                                   ("PbRL/Hammer-mistake0.3-v0", (7, 10), metaworld)]:  # fmt: skip
        env = gym.make(env_id).unwrapped
        cfg = resolve(RIMEConfig.preset(preset), env.task, env.protocol, env.feedback_left)
        assert (cfg.reward.min_epochs, cfg.reward.max_epochs) == epochs, env_id
        assert cfg.reward.warmup_epochs == warmup, env_id
        assert cfg.denoise.semantics == "official" and cfg.denoise.rho_ema == 0.9
        surf = resolve(RIMEConfig.preset(preset, "surf"), env.task, env.protocol, env.feedback_left)
        official = 1000 if env.task.source == "dm_control" else 20
        assert surf.surf.budget_epochs == (official if preset == "paper" else 50)  # cpu: a measured cut
        assert surf.reward.warmup_epochs == 0  # train_SURF.py, as train_PEBBLE.py, has no warm-up


def test_the_paper_semantics_and_explicit_values_resolve_as_given():
    env = walker()
    paper = RIMEConfig.preset("cpu").override({"denoise.semantics": "paper"})
    assert resolve(paper, env.task, env.protocol, env.feedback_left).denoise.rho_ema == 0.0
    given = RIMEConfig.preset("cpu").override({"reward.warmup_epochs": 7, "denoise.rho_ema": 0.5})
    cfg = resolve(given, env.task, env.protocol, env.feedback_left)
    assert (cfg.reward.warmup_epochs, cfg.denoise.rho_ema) == (7, 0.5)
    half = resolve(RIMEConfig.preset("cpu").override({"feedback.total": 500}), env.task, env.protocol, 1000)
    assert half.reward.warmup_epochs == 25  # int(5 * 15 / 3 + 0.5)
    smoke = resolve(RIMEConfig.preset("smoke").override({"reward.warmup_epochs": None}), env.task,
                    env.protocol, env.feedback_left)  # fmt: skip
    assert smoke.reward.warmup_epochs == 0  # min_epochs 1: no official least_reward_update left
    capped = RIMEConfig.preset("cpu").override({"reward.max_epochs": 10})
    cfg = resolve(capped, env.task, env.protocol, env.feedback_left)
    assert (cfg.reward.min_epochs, cfg.reward.max_epochs) == (10, 10)  # the official 17 capped by a given max
    with pytest.raises(ValueError, match=r"reward.min_epochs=12 exceeds reward.max_epochs=10"):
        resolve(capped.override({"reward.min_epochs": 12}), env.task, env.protocol, env.feedback_left)
    with pytest.raises(ValueError, match=r"semantics='text' is not allowed; allowed: official, paper"):
        RIMEConfig().override({"denoise.semantics": "text"})


def test_meta_world_gets_its_own_paper_values():
    env = gym.make("PbRL/Hammer-mistake0.3-v0").unwrapped
    cfg = resolve(RIMEConfig.preset("paper"), env.task, env.protocol, env.feedback_left)
    assert cfg.sac.net_arch == (256, 256, 256) and cfg.sac.batch_size == 512 and cfg.sac.learning_rate == 3e-4
    assert cfg.denoise.beta_decay == pytest.approx(1 / 300) and cfg.denoise.adt_drop_rate == pytest.approx(
        3e-4
    )
    # 200 sessions every 5000 steps from step 10,000 would end past 1M: the paper preset spreads them by
    # Protocol.scaled at the protocol's own length, every 4900 (the official code asked 199 of them).
    assert cfg.feedback.total == 80000 and cfg.feedback.every == 4900 and env.protocol.feedback_every == 5000
    assert cfg.pretrain.seed_steps + cfg.pretrain.unsupervised_steps + 199 * 4900 < cfg.run.total_steps


@pytest.mark.parametrize(("algo", "unsupervised"), [("rime", 2000), ("rime-no-ws", 9000), ("pebble", 9000),
                                                      ("surf", 9000), ("mrn", 9000)])  # fmt: skip
def test_cheetah_gets_the_pebble_tables_learning_rate_and_only_rime_the_short_pre_training(
    algo, unsupervised
):
    env = gym.make("PbRL/Cheetah-run-mistake0.3-v0").unwrapped
    cfg = resolve(RIMEConfig.preset("paper", algo=algo), env.task, env.protocol, env.feedback_left)
    assert cfg.sac.learning_rate == 5e-4  # the PEBBLE table; the SAC table's 1e-3 is the true-reward SAC's
    assert cfg.pretrain.unsupervised_steps == unsupervised  # RIME's table: 2000 on Cheetah, with warm start
    assert env.protocol.unsupervised_steps == 9000


def test_pebble_has_the_three_switches_off():
    rime, pebble = RIMEConfig.preset("cpu"), RIMEConfig.preset("cpu", algo="pebble")
    assert (rime.warm_start.enabled, rime.denoise.lower_bound, rime.denoise.upper_bound) == (True, True, True)
    assert (pebble.warm_start.enabled, pebble.denoise.lower_bound, pebble.denoise.upper_bound) == (False,) * 3
    env = walker()
    assert resolve(pebble, env.task, env.protocol, env.feedback_left).warm_start.reset_critic is True
    assert RIMEConfig.preset("cpu", algo="pebble-tce").reward.loss == "tce"
    assert RIMEConfig.preset("cpu", algo="pebble-adt").denoise.adt
    assert RIMEConfig.preset("cpu", algo="rime-no-lower").denoise.lower_bound is False


def test_unknown_preset_and_algo_name_the_allowed_values():
    with pytest.raises(ValueError, match=r"unknown preset 'laptop'; allowed: paper, cpu, demo, smoke"):
        RIMEConfig.preset("laptop")
    allowed = r"allowed: rime, pebble, .*pebble-ls, surf, rune, mrn, surf\+rime, rune\+rime, mrn\+rime$"
    with pytest.raises(ValueError, match=rf"unknown algo 'pt'; {allowed}"):
        RIMEConfig.preset("cpu", algo="pt")


def test_bad_values_name_the_field_and_what_is_allowed():
    cfg = RIMEConfig.preset("cpu")
    with pytest.raises(
        ValueError, match=r"feedback.total must be non-negative \(or None for the default\), got -5"
    ):
        cfg.override({"feedback.total": -5})
    with pytest.raises(ValueError, match=r"reward.batch_size must be positive, got 0"):
        cfg.override({"reward.batch_size": 0})
    with pytest.raises(
        ValueError, match=r"feedback.sampling='random' is not allowed; allowed: uniform, disagreement"
    ):
        cfg.override({"feedback.sampling": "random"})
    with pytest.raises(ValueError, match=r"sac.batch_size must be int or NoneType, got 2.5"):
        cfg.override({"sac.batch_size": 2.5})
    with pytest.raises(ValueError, match=r"unknown field 'denoise.gamma'; denoise has: semantics, lower_"):
        cfg.override({"denoise.gamma": 1})
    with pytest.raises(ValueError, match=r"unknown config section in 'pebble.x'; allowed: sac, pretrain"):
        cfg.override({"pebble.x": 1})
    with pytest.raises(ValueError, match=r"denoise.beta_min=4.0 is above denoise.beta_max=3.0"):
        cfg.override({"denoise.beta_min": 4})


def test_budget_beyond_the_envs_and_a_schedule_that_does_not_fit_are_refused():
    env = walker()
    with pytest.raises(ValueError, match=r"feedback.total=5000 exceeds the env's feedback budget of 1000"):
        resolve(RIMEConfig.preset("paper").override({"feedback.total": 5000}), env.task, env.protocol, 1000)
    explicit = RIMEConfig.preset("paper").override({"feedback.spread_budget": False})  # the protocol as given
    short = explicit.override({"run.total_steps": 5000})
    with pytest.raises(ValueError, match=r"pre-training .* = 10000\) must end before run.total_steps=5000"):
        resolve(short, env.task, env.protocol, 1000)
    # The cpu preset spreads the budget by Protocol.scaled, which shrinks pre-training to a third of the run:
    # 1000 and 9000 in proportion to 5000 // 3 = 1666, rounded down.
    spread = RIMEConfig.preset("cpu").override({"run.total_steps": 5000})
    spread = resolve(spread, env.task, env.protocol, 1000)
    assert (spread.pretrain.seed_steps, spread.pretrain.unsupervised_steps) == (166, 1499)


@pytest.mark.parametrize("task", ["Walker-walk", "Cheetah-run", "Quadruped-walk", "Button-press", "Reacher"])
@pytest.mark.parametrize("algo", ["rime", "pebble", "surf"])
def test_the_spread_presets_take_their_schedule_from_protocol_scaled(task, algo):
    env = gym.make(pbrl_envs.env_id(task, "mistake0.3")).unwrapped
    cpu = resolve(RIMEConfig.preset("cpu", algo), env.task, env.protocol, env.feedback_left)
    scaled = env.protocol.scaled(120_000)
    assert (cpu.feedback.total, cpu.feedback.per_session, cpu.feedback.every, cpu.pretrain.seed_steps) == (
        scaled.total_feedback, scaled.feedback_per_session, scaled.feedback_every, scaled.seed_steps,
    )  # fmt: skip
    warm = task == "Cheetah-run" and algo == "rime"  # the RIME table's 2000; the sessions stay the protocol's
    assert cpu.pretrain.unsupervised_steps == (2000 if warm else scaled.unsupervised_steps)
    demo = resolve(RIMEConfig.preset("demo", algo), env.task, env.protocol, env.feedback_left)
    assert (demo.feedback.total, demo.feedback.every, demo.pretrain.unsupervised_steps) == (1000, 1000, 1500)


@pytest.mark.parametrize("env_id", ["PbRL/Button-press-mistake0.3-v0", "PbRL/Hammer-mistake0.2-v0"])
@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_every_algorithm_resolves_one_schedule_and_budget_on_meta_world(env_id, preset):
    from pbrl_envs import AlgorithmConfig

    env = gym.make(env_id).unwrapped
    steps = PRESETS[preset].get("run.total_steps", env.protocol.total_steps)
    scaled = env.protocol.scaled(steps)
    expected = (scaled.total_feedback, scaled.feedback_per_session, scaled.feedback_every, scaled.seed_steps,
                scaled.unsupervised_steps, steps)  # fmt: skip
    # cpu: the paper's 5000-step interval for 21 sessions (the paper's density); paper: its 200, every 4900.
    per_session = env.protocol.feedback_per_session
    sessions, every = {"cpu": (21, 5000), "paper": (200, 4900)}[preset]
    assert expected == (sessions * per_session, per_session, every, 1000, 9000, steps)
    runner = AlgorithmConfig(total_steps=steps, preset=preset).run_protocol(env)
    for algo in ALGORITHMS:
        standalone = resolve(RIMEConfig.preset(preset, algo), env.task, env.protocol, env.feedback_left)
        given = RIMEConfig.preset(preset, algo).override({"feedback.spread_budget": False})  # as the runner
        cell = resolve(given, env.task, runner, env.feedback_left)
        for cfg in (standalone, cell):
            f, p, run = cfg.feedback, cfg.pretrain, cfg.run
            schedule = (f.total, f.per_session, f.every, p.seed_steps, p.unsupervised_steps, run.total_steps)
            assert schedule == expected, (algo, schedule)  # no Meta-World variant has its own pre-training


@pytest.mark.parametrize("algo", ["rime", "pebble"])
def test_the_preset_refuses_a_budget_that_does_not_fit_the_run_on_meta_world(algo):
    env = gym.make("PbRL/Button-press-mistake0.3-v0").unwrapped
    whole = RIMEConfig.preset("cpu", algo).override({"feedback.total": 20_000})  # the env's whole budget
    # At 120k steps it fits: pre-training 1000 + 9000, then 200 sessions of 100, every 500 steps.
    fits = resolve(whole, env.task, env.protocol, env.feedback_left)
    assert (fits.feedback.total, fits.feedback.per_session, fits.feedback.every) == (20_000, 100, 500)
    # At 25k steps pre-training shrinks to 833 + 7499 and sessions come at the minimum interval (100 steps):
    # 166 of them before the end, 16,600 labels. The rule would cut an env's budget to that; an explicit
    # budget is refused instead, with the values named.
    short = whole.override({"run.total_steps": 25_000})
    message = (r"feedback.total=20000 does not fit the run: sessions of 100 every 100 steps from step 8332 "
               r"ask at most 16600 labels before run.total_steps=25000; lower feedback.total or lengthen")
    with pytest.raises(ValueError, match=message):
        resolve(short, env.task, env.protocol, env.feedback_left)
    cut = resolve(short.override({"feedback.total": None}), env.task, env.protocol, env.feedback_left)
    # The env's budget by rules 2 and 3: only 16668 // 5000 - 1 = 2 sessions fit at the protocol's interval,
    # so the rule's floor, 10 sessions of 100, spread over the 16,668 steps left (1500 apart).
    assert (cut.feedback.total, cut.feedback.every) == (1000, 1500)
    # At 120k the env's budget is cut to the sessions that fit at the paper's interval: 21 of 100.
    cpu = resolve(whole.override({"feedback.total": None}), env.task, env.protocol, env.feedback_left)
    assert (cpu.feedback.total, cpu.feedback.per_session, cpu.feedback.every) == (2100, 100, 5000)


def test_the_runner_s_protocol_decides_the_schedule_of_every_variant():
    from pbrl_envs import AlgorithmConfig, protocol_for
    from rime_agent.algorithms import pebble, rime

    protocol = dataclasses.replace(
        protocol_for("Cheetah-run", 0.3), total_steps=6000, total_feedback=90, feedback_per_session=30,
        feedback_every=800, seed_steps=200, unsupervised_steps=2600,
    )  # fmt: skip
    env = gym.make("PbRL/Cheetah-run-mistake0.3-v0", protocol=protocol)
    sessions = {}
    for factory in (rime, pebble):
        config = AlgorithmConfig(total_steps=6000, preset="smoke", protocol=protocol)
        resolved = factory(env, 0, config).config
        feedback = resolved.feedback
        assert (feedback.total, feedback.per_session, feedback.every) == (90, 30, 800)  # not the preset's 60
        assert resolved.pretrain.seed_steps == 200 and resolved.run.total_steps == 6000
        start = resolved.pretrain.seed_steps + resolved.pretrain.unsupervised_steps
        sessions[factory.__name__] = [start + k * feedback.every for k in range(3)]
    # PEBBLE pre-trains for the protocol's 2600 unsupervised steps, RIME for its table's 2000: RIME asks
    # 600 steps earlier, the same labels at the same interval.
    assert sessions == {"rime": [2200, 3000, 3800], "pebble": [2800, 3600, 4400]}
    assert rime.description.startswith("RIME: warm start")

    full = protocol_for("Cheetah-run", 0.3).scaled(120_000)
    cpu = AlgorithmConfig(total_steps=120_000, preset="cpu", protocol=full)
    cheetah = gym.make("PbRL/Cheetah-run-mistake0.3-v0")
    rime_cpu, pebble_cpu = (f(cheetah, 0, cpu).config for f in (rime, pebble))
    assert rime_cpu.pretrain.unsupervised_steps == 2000 and pebble_cpu.pretrain.unsupervised_steps == 9000
    assert rime_cpu.feedback == pebble_cpu.feedback and rime_cpu.feedback.every == 10_000  # one schedule

    overridden = AlgorithmConfig(6000, "smoke", {"feedback.total": 60}, protocol=protocol)
    assert rime(env, 0, overridden).config.feedback.total == 60  # explicit settings win; the report flags it


def test_dict_round_trip():
    cfg = RIMEConfig.preset("demo", algo="rime-no-ws")
    assert RIMEConfig.from_dict(cfg.to_dict()) == cfg


def test_the_cli_has_an_option_for_every_config_field():
    options = {a.dest for a in build_parser()._actions}
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            assert f"{section}.{f.name}" in options
    assert {"env", "algo", "preset", "seed", "resume", "run_dir"} <= options


def test_cli_values_are_parsed_by_field_type():
    args = build_parser().parse_args(
        ["--env", FAST_ENV, "--algo", "pebble", "--preset", "smoke", "--sac.net_arch", "128,64",
         "--feedback.total", "none", "--warm_start.enabled", "true", "--denoise.alpha", "0.4",
         "--feedback.sampling", "entropy", "--sac.batch_size", "16"]
    )  # fmt: skip
    cfg = config_from_args(args)
    assert cfg.algo == "pebble" and cfg.warm_start.enabled  # the option wins over the algo switch
    assert cfg.sac.net_arch == (128, 64) and cfg.feedback.total is None and cfg.denoise.alpha == 0.4
    assert cfg.feedback.sampling == "entropy" and cfg.sac.batch_size == 16


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--env", FAST_ENV, "--preset", "laptop"],
            "invalid choice: 'laptop' (choose from 'paper', 'cpu', 'demo', 'smoke')",
        ),
        (["--env", FAST_ENV, "--algo", "pt"], "invalid choice: 'pt' (choose from 'rime', 'pebble'"),
        (
            ["--env", FAST_ENV, "--feedback.total", "-5"],
            "feedback.total must be non-negative (or None for the default), got -5",
        ),
        (["--env", FAST_ENV, "--feedback.total", "1e9"], "--feedback.total takes an int, got '1e9'"),
        (["--env", FAST_ENV, "--warm_start.enabled", "maybe"], "--warm_start.enabled takes true or false"),
        (
            ["--env", FAST_ENV, "--feedback.total", "5000"],
            "feedback.total=5000 exceeds the env's feedback budget",
        ),
        (
            ["--env", "PbRL/Button-press-mistake0.3-v0", "--preset", "cpu", "--feedback.total", "20000",
             "--run.total_steps", "25000"],
            "feedback.total=20000 does not fit the run: sessions of 100 every 100 steps from step 8332",
        ),
        (["--env", "PbRL/Walker-walk-mistake0.9-v0"], "--env PbRL/Walker-walk-mistake0.9-v0: Environment"),
        (["--preset", "smoke"], "--env is required"),
        (["--resume", "/nonexistent/run"], "not a run directory"),
        (["--resume", "/tmp", "--seed", "1", "--sac.tau", "0.01"], "drop --sac.tau"),
        (["--env", FAST_ENV, "--env-kwargs", "[1]"], "must be a JSON object of gym.make keyword arguments"),
        (["--env", FAST_ENV, "--env-kwargs", "{human"], "not JSON"),
        (
            ["--env", "PbRL/Hopper-backflip-human-v0", "--env-kwargs", '{"human": {"timeout": 1}}'],
            "unknown human teacher fields ['timeout']",
        ),
        (["--resume", "/tmp", "--env-kwargs", '{"a": 1}'], "drop --env-kwargs"),
        (["--resume", "/tmp", "--seed", "1"], "saved config; drop --seed\n"),  # not silently ignored
        (["--resume", "/tmp", "--preset=smoke", "--algo", "pebble"], "drop --algo --preset\n"),
    ],
)
def test_cli_errors_name_the_bad_value(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_every_preset_and_algo_builds():
    for preset in PRESETS:
        for algo in ALGORITHMS:
            assert RIMEConfig.preset(preset, algo).algo == algo


def test_entry_points_build_each_variant():
    """The pyproject's ``pbrl_envs.algorithms`` group names every variant and points at its factory."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    pyproject = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())
    group = pyproject["project"]["entry-points"]["pbrl_envs.algorithms"]
    group = {name: target for name, target in group.items() if target.startswith("rime_agent.")}
    assert set(group) == set(ALGORITHMS)
    # rime-train runs rime_agent.cli:main through the one catch of missing extras
    assert pyproject["project"]["scripts"]["rime-train"] == "pbrl_envs.scripts:rime_train"
    for name, target in group.items():
        module, attr = target.split(":")
        factory = getattr(importlib.import_module(module), attr)
        assert name in factory.__doc__
    module, attr = group["pebble-tce"].split(":")
    agent = getattr(importlib.import_module(module), attr)(FAST_ENV, 3, RIMEConfig.preset("smoke"))
    assert agent.config.algo == "pebble-tce" and agent.config.reward.loss == "tce" and agent.seed == 3


def test_an_explicit_budget_is_not_cut_by_the_scaling_rule():
    env = gym.make("PbRL/Button-press-mistake0.3-v0").unwrapped
    cut = resolve(RIMEConfig.preset("cpu"), env.task, env.protocol, env.feedback_left)
    assert (cut.feedback.total, cut.feedback.every) == (2100, 5000)  # the protocol's 20,000: 21 sessions fit
    explicit = RIMEConfig.preset("cpu").override({"feedback.total": 2000})
    given = resolve(explicit, env.task, env.protocol, 20_000)
    assert (given.feedback.total, given.feedback.per_session, given.feedback.every) == (2000, 100, 5000)

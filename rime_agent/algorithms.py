"""The factories of the named algorithm variants: RIME, PEBBLE, the ablations and the baselines.

Every variant is the same agent with different switches; ``ALGORITHMS[name].overrides`` are the config
fields it sets (dotted ``section.field`` keys; the table is data in :mod:`rime_agent.variants`, below the
config, and re-exported here). The module-level factories (``rime``, ``pebble``, ...), which build the
agent, are what the ``pbrl_envs.algorithms`` entry-point group points at.

The paper's other PbRL baselines (SURF, RUNE, MRN; :mod:`rime_agent.baselines`) are switches on the same
pipeline, and each combines with RIME where the two mechanisms touch different things: ``rune+rime``
(the bonus changes SAC's reward, the discriminator the reward model's labels), ``mrn+rime`` (the
discriminator's trusted and flipped labels feed MRN's outer loss too) and ``surf+rime`` (the discriminator
judges the teacher's labels only: SURF's pseudo-labels are the model's own confident predictions, whose KL
to the model is small by construction, so filtering them would be circular).

Example:
    >>> from rime_agent.algorithms import ALGORITHMS
    >>> sorted(ALGORITHMS["pebble"].overrides.items())[:3]
    [('denoise.lower_bound', False), ('denoise.upper_bound', False), ('reward.min_epochs', 1)]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from pbrl_envs import AlgorithmConfig
from rime_agent.variants import ALGORITHMS
from rime_agent.variants import Algorithm as Algorithm  # re-exported: the table's row type

if TYPE_CHECKING:
    from rime_agent.agent import RIME
    from rime_agent.config import RIMEConfig


def _factory(name: str) -> Callable[..., RIME]:
    def make(
        env: str | gym.Env, seed: int = 0, config: RIMEConfig | AlgorithmConfig | None = None, **kwargs: Any
    ) -> RIME:
        from rime_agent.agent import RIME
        from rime_agent.config import RIMEConfig

        if isinstance(config, AlgorithmConfig):
            from rime_agent.presets import SCHEDULE_FIELDS, resolve

            kwargs.setdefault("run_dir", config.work_dir)
            env = gym.make(env, **kwargs.pop("env_kwargs", None) or {}) if isinstance(env, str) else env
            # The schedule is the runner's protocol as it is, not the preset's: those fields come from it.
            schedule = {**dict.fromkeys(SCHEDULE_FIELDS), "feedback.spread_budget": False}
            preset = RIMEConfig.preset(config.preset, name).override(
                {**_runner_settings(config), **schedule, **config.overrides}
            )
            pbrl = env.unwrapped
            rime_config = resolve(preset, pbrl.task, config.run_protocol(env), pbrl.feedback_left)
        else:
            rime_config = (config if config is not None else RIMEConfig.preset("cpu")).with_algo(name)
        return RIME(env, rime_config, seed=seed, **kwargs)

    make.__name__ = name.replace("-", "_").replace("+", "_")
    make.resumable = True  # type: ignore[attr-defined]  (the runner continues a killed cell's agent)
    make.description = ALGORITHMS[name].description  # type: ignore[attr-defined]  (pbrl-bench list)
    make.__doc__ = f"""Build the ``{name}`` agent: {ALGORITHMS[name].description}.

    ``config`` is a :class:`RIMEConfig` (default: the ``cpu`` preset), or the benchmark runner's
    :class:`pbrl_envs.AlgorithmConfig`: then its preset's networks and training, with the run length,
    threads and device it gives, the budget, sessions and pre-training of its ``protocol`` (RIME's table's
    shorter unsupervised phase on Cheetah with warm start, the sessions unchanged), and its ``overrides``
    (dotted ``section.field`` keys); RIME's own evaluation is off (the runner evaluates), it checkpoints
    every ``checkpoint_every`` steps (at the next episode end) with the runner's evaluation state, and the
    run directory is the runner's ``work_dir``; the runner continues a killed cell from its checkpoint
    (:meth:`RIME.resume_from_checkpoint`).
    """
    return make


def _runner_settings(config: AlgorithmConfig) -> dict[str, Any]:
    """The RIMEConfig fields that an :class:`AlgorithmConfig` from the benchmark runner decides."""
    return {
        "run.total_steps": config.total_steps, "run.threads": config.threads, "run.device": config.device,
        "run.eval_every": 0, "run.checkpoint_every": config.checkpoint_every, "run.progress_bar": False,
        "run.tensorboard": False,
    }  # fmt: skip


rime = _factory("rime")
pebble = _factory("pebble")
rime_components_off = _factory("rime-components-off")
rime_paper_ws = _factory("rime-paper-ws")
rime_ws_only = _factory("rime-ws-only")
rime_no_ws = _factory("rime-no-ws")
rime_no_lower = _factory("rime-no-lower")
rime_no_upper = _factory("rime-no-upper")
pebble_adt = _factory("pebble-adt")
pebble_mae = _factory("pebble-mae")
pebble_tce = _factory("pebble-tce")
pebble_ls = _factory("pebble-ls")
surf = _factory("surf")
rune = _factory("rune")
mrn = _factory("mrn")
surf_rime = _factory("surf+rime")
rune_rime = _factory("rune+rime")
mrn_rime = _factory("mrn+rime")

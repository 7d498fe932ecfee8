"""The named algorithm variants: RIME, PEBBLE, the ablations, the robust-training and the PbRL baselines.

Every variant is the same agent with different switches; ``ALGORITHMS[name].overrides`` are the config
fields it sets (dotted ``section.field`` keys). The module-level factories (``rime``, ``pebble``, ...) are
what the ``pbrl_envs.algorithms`` entry-point group points at.

The paper's other PbRL baselines (SURF, RUNE, MRN; :mod:`rime_agent.baselines`) are switches on the same
pipeline, and each combines with RIME where the two mechanisms touch different things: ``rune+rime``
(the bonus changes SAC's reward, the discriminator the reward model's labels), ``mrn+rime`` (the
discriminator's trusted and flipped labels feed MRN's outer loss too) and ``surf+rime`` (the discriminator
judges the teacher's labels only: SURF's pseudo-labels are the model's own confident predictions, whose KL
to the model is small by construction, so filtering them would be circular).

Example:
    >>> from rime_agent.algorithms import ALGORITHMS
    >>> sorted(ALGORITHMS["pebble"].overrides.items())[:2]
    [('denoise.lower_bound', False), ('denoise.upper_bound', False)]
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from pbrl_envs import AlgorithmConfig

if TYPE_CHECKING:
    from rime_agent.agent import RIME
    from rime_agent.config import RIMEConfig


@dataclass(frozen=True)
class Algorithm:
    """One named variant.

    Attributes:
        name: The ``--algo`` value.
        description: What it is, in one line (the paper's component table or comparison table row).
        overrides: Config fields it sets, as ``{"section.field": value}``.
    """

    name: str
    description: str
    overrides: Mapping[str, Any]


def _switches(ws: bool, lower: bool, upper: bool) -> dict[str, Any]:
    return {"warm_start.enabled": ws, "denoise.lower_bound": lower, "denoise.upper_bound": upper}


_PEBBLE = _switches(False, False, False)
_RIME = _switches(True, True, True)
_SURF, _RUNE, _MRN = {"surf.enabled": True}, {"rune.enabled": True}, {"mrn.enabled": True}

_TABLE: tuple[Algorithm, ...] = (
    Algorithm(
        "rime",
        "RIME: warm start + denoising discriminator (lower and upper bound)",
        _RIME,
    ),
    Algorithm(
        "pebble", "PEBBLE: RIME with all three switches off (critic reset after pre-training)", _PEBBLE
    ),
    Algorithm(
        "rime-ws-only", "ablation: warm start only (component table row WS)", _switches(True, False, False)
    ),
    Algorithm("rime-no-ws", "ablation: no warm start (tau_lower + tau_upper)", _switches(False, True, True)),
    Algorithm(
        "rime-no-lower", "ablation: no lower bound (warm start + tau_upper)", _switches(True, False, True)
    ),
    Algorithm(
        "rime-no-upper", "ablation: no upper bound (warm start + tau_lower)", _switches(True, True, False)
    ),
    Algorithm(
        "pebble-adt", "baseline: PEBBLE + adaptive denoising training", {**_PEBBLE, "denoise.adt": True}
    ),
    Algorithm("pebble-mae", "baseline: PEBBLE + mean absolute error loss", {**_PEBBLE, "reward.loss": "mae"}),
    Algorithm("pebble-tce", "baseline: PEBBLE + t-CE loss (t = 4)", {**_PEBBLE, "reward.loss": "tce"}),
    Algorithm(
        "pebble-ls",
        "baseline: PEBBLE + label smoothing (r = 0.1)",
        {**_PEBBLE, "reward.loss": "label_smoothing"},
    ),
    Algorithm("surf", "baseline: SURF, PEBBLE + pseudo-labels and temporal cropping", {**_PEBBLE, **_SURF}),
    Algorithm("rune", "baseline: RUNE, PEBBLE + the ensemble-std exploration bonus", {**_PEBBLE, **_RUNE}),
    Algorithm("mrn", "baseline: MRN, PEBBLE + the bi-level reward update", {**_PEBBLE, **_MRN}),
    Algorithm("surf+rime", "RIME + SURF (the discriminator judges the labels, not the pseudo-labels)",
              {**_RIME, **_SURF}),
    Algorithm("rune+rime", "RIME + RUNE's exploration bonus", {**_RIME, **_RUNE}),
    Algorithm("mrn+rime", "RIME + MRN (the outer loss on the discriminator's trusted, flipped labels)",
              {**_RIME, **_MRN}),
)  # fmt: skip

ALGORITHMS: Mapping[str, Algorithm] = MappingProxyType({a.name: a for a in _TABLE})
"""Every ``--algo`` value by name."""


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
    make.description = ALGORITHMS[name].description  # type: ignore[attr-defined]  (pbrl-bench list)
    make.__doc__ = f"""Build the ``{name}`` agent: {ALGORITHMS[name].description}.

    ``config`` is a :class:`RIMEConfig` (default: the ``cpu`` preset), or the benchmark runner's
    :class:`pbrl_envs.AlgorithmConfig`: then its preset's networks and training, with the run length,
    threads and device it gives, the budget, sessions and pre-training of its ``protocol`` (RIME's table's
    shorter unsupervised phase on Cheetah with warm start, the sessions unchanged), and its ``overrides``
    (dotted ``section.field`` keys); RIME's own evaluation and periodic checkpoints are off (the runner
    evaluates), and the run directory is the runner's ``work_dir``.
    """
    return make


def _runner_settings(config: AlgorithmConfig) -> dict[str, Any]:
    """The RIMEConfig fields that an :class:`AlgorithmConfig` from the benchmark runner decides."""
    return {
        "run.total_steps": config.total_steps, "run.threads": config.threads, "run.device": config.device,
        "run.eval_every": 0, "run.checkpoint_every": 0, "run.progress_bar": False, "run.tensorboard": False,
    }  # fmt: skip


rime = _factory("rime")
pebble = _factory("pebble")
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

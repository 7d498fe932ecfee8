"""The named override sets of the default config: the algorithm variants and the presets.

Pure data, at the bottom of ``rime_agent``'s imports (it imports nothing from the package), so that
:mod:`rime_agent.config` can validate ``algo`` and build presets without importing the agent.
``ALGORITHMS[name].overrides`` are the config fields a variant sets and ``PRESETS[name]`` those a preset
sets, both as dotted ``section.field`` keys. The variants' entry-point factories live in
:mod:`rime_agent.algorithms` (above the agent), the resolution of a preset's ``None`` fields from the
env in :mod:`rime_agent.presets`.

Example:
    >>> from rime_agent.variants import ALGORITHMS, PRESETS
    >>> sorted(ALGORITHMS["pebble"].overrides.items())[:3]
    [('denoise.lower_bound', False), ('denoise.upper_bound', False), ('reward.min_epochs', 1)]
    >>> PRESETS["cpu"]["run.total_steps"]
    120000
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any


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


_OFF = _switches(False, False, False)
_PEBBLE = {**_OFF, "reward.stop_accuracy": 0.97, "reward.min_epochs": 1, "reward.warmup_epochs": 0}
"""train_PEBBLE.py's reward training: up to ``reward_update`` epochs (``reward.max_epochs``: 50 DMControl,
10 Meta-World), stopping at the first whose mean accuracy exceeds 0.97, at the full learning rate. Its
k-NN reward (the raw distance, ``clip((d - mean) / (3 std))``) and critic reset are the defaults without
warm start. Every PEBBLE-based baseline (ADT, MAE, t-CE, LS, SURF, RUNE, MRN) inherits it, as their
official trainers copy it."""
_RIME = _switches(True, True, True)
_SURF, _RUNE, _MRN = {"surf.enabled": True}, {"rune.enabled": True}, {"mrn.enabled": True}

_TABLE: tuple[Algorithm, ...] = (
    Algorithm(
        "rime",
        "RIME: warm start + denoising discriminator (lower and upper bound)",
        _RIME,
    ),
    Algorithm(
        "pebble", "PEBBLE as train_PEBBLE.py runs it (0.97 stop, no lr warm-up, critic reset)", _PEBBLE
    ),
    Algorithm(
        "rime-components-off",
        "ablation: RIME with all three switches off (RIME's reward schedule; critic reset)",
        _OFF,
    ),
    Algorithm(
        "rime-paper-ws",
        "RIME with the paper's warm start (Algorithm 1: one step on SAC's batch and reward, log distance)",
        {**_RIME, "warm_start.target": "paper"},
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


PRESETS: Mapping[str, Mapping[str, Any]] = {
    "paper": {"run.device": "auto", "feedback.spread_budget": True},
    "cpu": {
        "sac.net_arch": (256, 256),
        "sac.batch_size": 256,
        "run.total_steps": 120_000,
        "feedback.spread_budget": True,
        "surf.budget_epochs": 50,
    },
    "demo": {
        "sac.net_arch": (128, 128),
        "sac.batch_size": 128,
        "run.total_steps": 9000,
        "pretrain.unsupervised_steps": 1500,
        "feedback.total": 1000,
        "feedback.per_session": 200,
        "feedback.spread_budget": True,
        "reward.min_epochs": 10,
        "reward.max_epochs": 20,
        "surf.budget_epochs": 10,
        "run.eval_every": 3000,
        "run.eval_episodes": 5,
        "run.checkpoint_every": 3000,
    },
    "smoke": {
        "sac.net_arch": (64, 64),
        "sac.batch_size": 64,
        "reward.hidden_dim": 64,
        "reward.min_epochs": 1,
        "reward.max_epochs": 3,
        "reward.warmup_epochs": 4,
        "surf.budget_epochs": 3,
        "pretrain.seed_steps": 200,
        "pretrain.unsupervised_steps": 300,
        "feedback.total": 60,
        "feedback.per_session": 20,
        "feedback.every": 400,
        "feedback.candidate_factor": 5,
        "run.total_steps": 2000,
        "run.eval_every": 1000,
        "run.eval_episodes": 2,
        "run.checkpoint_every": 500,
        "run.log_every": 250,
    },
}
"""Each preset's overrides of the defaults (which are the paper's)."""

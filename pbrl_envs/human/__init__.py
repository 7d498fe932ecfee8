"""People as teachers: clips of queried segments, a labelling web app, and the labels' durable store.

- :mod:`pbrl_envs.human.teacher`: the ``human`` teacher behind ``query()`` (``PbRL/{Task}-human-v0``).
- :mod:`pbrl_envs.human.render`: clips drawn from recorded physics states (nothing re-simulated).
- :mod:`pbrl_envs.human.encode`: the clip files, VP9 WebM (through imageio-ffmpeg) or animated WebP.
- :mod:`pbrl_envs.human.store`: the labelling directory (SQLite and clips), shared by runs and the server.
- :mod:`pbrl_envs.human.app`: the page people label on and its JSON API (a Starlette app).
- :mod:`pbrl_envs.human.server`: ``pbrl-label serve``: the app served by uvicorn, with its limits.
- :mod:`pbrl_envs.human.export`: the collected preferences as a ``.npz`` dataset.

Importing this package imports no simulator, renderer or server.
"""

from __future__ import annotations

from pbrl_envs.human.export import load_dataset, write_dataset
from pbrl_envs.human.render import ClipConfig
from pbrl_envs.human.store import LabelStore
from pbrl_envs.human.teacher import HumanConfig, HumanFeedbackTimeout, HumanTeacher

__all__ = [
    "ClipConfig",
    "HumanConfig",
    "HumanFeedbackTimeout",
    "HumanTeacher",
    "LabelStore",
    "load_dataset",
    "write_dataset",
]

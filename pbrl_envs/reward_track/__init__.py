"""The reward-learning track of ``pbrl-bench``: any preference-learning method against the same noisy labels.

A cell of the RL track trains an agent for 45-90 CPU minutes; a cell of this track trains a reward learner
alone, on fixed pools of segments, in minutes, and scores it on held-out pairs. One module a job:

- :mod:`~pbrl_envs.reward_track.learner`: the :class:`RewardLearner` interface and how learners are found
  (entry-point group ``pbrl_envs.reward_learners``, ``module:attr`` or ``file.py:Class``);
- :mod:`~pbrl_envs.reward_track.pools`: the fixed segment pools per task, made once per spec, cached with
  a content hash checked on read;
- :mod:`~pbrl_envs.reward_track.sessions`: the track's uniform sampler and the teacher's labels, keyed on
  the cell's seed, so every learner meets the same pairs and the same noise;
- :mod:`~pbrl_envs.reward_track.metrics`: held-out agreement, Spearman, detection precision and recall,
  and both by the pairs' true return gap;
- :mod:`~pbrl_envs.reward_track.cells` and :mod:`~pbrl_envs.reward_track.records`: one cell run and its
  validated record; :mod:`~pbrl_envs.reward_track.sweep`: the grid, resumable, on the RL track's backends;
- :mod:`~pbrl_envs.reward_track.report`: tables, IQM, P(X > Y) and the agreement-against-noise figure;
  :mod:`~pbrl_envs.reward_track.predict`: how the track's ranking of learners relates to the RL track's
  final returns of their algorithms (rank correlation with its interval, and where they disagree);
- :mod:`~pbrl_envs.reward_track.cli`: ``pbrl-bench reward run|status|report|list``.

Importing this package imports neither a simulator nor torch.
"""

from __future__ import annotations

from pbrl_envs.reward_track.learner import RewardLearner, RewardLearnerConfig

__all__ = ["RewardLearner", "RewardLearnerConfig"]

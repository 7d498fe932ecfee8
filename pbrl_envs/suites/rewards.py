"""Reward functions that define tasks of their own on top of a suite's dynamics.

A task that names one (``TaskSpec.reward``) has its suite reward replaced by ``f(observation, action)``,
evaluated on the observation the action was taken in, which is what the teachers compare.
"""

from __future__ import annotations

import numpy as np


def hopper_backflip(observation: np.ndarray, action: np.ndarray) -> float:
    """The expert-designed backflip reward of Christiano et al. (2017) on Gymnasium's Hopper.

    The RIME paper uses it as the scripted ground truth of its human-teacher experiment (the official
    code's ``train_RIME_with_actual_human_labeller.py``, which takes it from OpenAI's backflip blog post).
    On Hopper's 11-dim observation (``qpos[1:]``, then ``qvel`` clipped to +-10)::

        backroll = -observation[7]          # minus the torso's pitch rate: rotating backwards
        height   = observation[0]           # torso height
        vel_act  = action . observation[8:11]  # joint speeds in the direction of the torques
        backslide = -observation[5]         # moving backwards
        reward   = backroll * (1 + 0.3 height + 0.1 vel_act + 0.05 backslide)

    There is no control cost and no alive bonus: a still hopper earns 0, a backward rotation earns more
    the higher it happens, a forward rotation is penalised.

    Example:
        >>> import numpy as np
        >>> upright = np.zeros(11); upright[0] = 1.25
        >>> hopper_backflip(upright, np.zeros(3)) == 0
        True
        >>> flipping = upright.copy(); flipping[7] = -5.0
        >>> round(hopper_backflip(flipping, np.zeros(3)), 4)
        6.875
    """
    backroll = -float(observation[7])
    height = float(observation[0])
    vel_act = float(np.dot(action, observation[8:11]))
    backslide = -float(observation[5])
    return backroll * (1.0 + 0.3 * height + 0.1 * vel_act + 0.05 * backslide)

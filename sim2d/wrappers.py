"""Wrappers for libraries that expect the common conventions (Stable-Baselines3 and most of Gymnasium's users).

The plmr envs keep the paper's semantics: the master's actions are -1, 0, 1 (eq. 9), and an operation policy
commands joint torques in N*m (the local ones within half the global range, Sect. 2.2.2). SB3's DQN does not
accept a ``Discrete`` space with ``start != 0``, and its continuous algorithms assume actions in [-1, 1].
:func:`library_env` builds a registered env with both conventions, without changing what the env does:

* :class:`MasterActionsFromZero`: ``Discrete(3)`` with 0, 1, 2 standing for -1, 0, 1;
* ``gymnasium.wrappers.RescaleAction`` to [-1, 1] for the torque (and bolt-frame twist) envs.

    env = sim2d.wrappers.library_env("master")             # SB3 DQN
    env = sim2d.wrappers.library_env("approach", frame="bolt")   # SB3 TD3 / SAC / DDPG
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class MasterActionsFromZero(gym.ActionWrapper):
    """The master env with ``Discrete(3)`` actions 0, 1, 2 for the sub-policies -1, 0, 1 (eq. 9)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, spaces.Discrete):
            raise ValueError(f"action space {space}: allowed a Discrete space (the master env)")
        self._start = int(space.start)
        self.action_space = spaces.Discrete(int(space.n))

    def action(self, action: Any) -> int:
        try:
            value = float(np.asarray(action).item())
        except (TypeError, ValueError):
            value = float("nan")
        if value not in range(self.action_space.n):  # NaN, inf and fractions included
            raise ValueError(f"master action {action!r}: allowed 0, 1, 2 (for the sub-policies -1, 0, 1)")
        return int(value) + self._start


def library_env(policy: str, **kwargs: Any) -> gym.Env:
    """``sim2d.make_env(policy, **kwargs)`` with the conventions of the module doc."""
    import sim2d

    env = sim2d.make_env(policy, **kwargs)
    if isinstance(env.action_space, spaces.Discrete):
        return MasterActionsFromZero(env)
    return gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))

"""sim2d: the planar pymunk model of robot, quad bundle, dampers and wind, with Gymnasium envs.

Importing the package registers the environments (``plmr/GlobalAvoid-v0`` and friends).
"""
from __future__ import annotations

from typing import Any

from sim2d.envs import MAX_EPISODE_STEPS, POLICY_ENV_IDS, SUB_POLICIES, register_envs
from sim2d.params import damper_models, difficulty_levels

POLICIES = ("global", "approach", "tighten", "single", "master")
DAMPERS = tuple(damper_models())
DIFFICULTIES = tuple(difficulty_levels())

register_envs()


def make_env(policy: str, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
             **kwargs: Any):
    """``gymnasium.make`` of the env for ``policy`` (one of :data:`POLICIES`), with checked options."""
    import gymnasium as gym

    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}: allowed {', '.join(POLICIES)}")
    if damper not in DAMPERS:
        raise ValueError(f"unknown damper {damper!r}: allowed {', '.join(DAMPERS)}")
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"unknown difficulty {difficulty!r}: allowed {', '.join(DIFFICULTIES)}")
    return gym.make(POLICY_ENV_IDS[policy], damper=damper, difficulty=difficulty, wind=wind, **kwargs)


__all__ = ["DAMPERS", "DIFFICULTIES", "MAX_EPISODE_STEPS", "POLICIES", "POLICY_ENV_IDS", "SUB_POLICIES", "make_env"]

"""Demonstrations of the scripted reference controller for any operation policy (departure A18).

The paper initialises only the global policy from an expert (Sect. 2.2.3). Our DDPG does not find
the local approach's 8 mm / 0.08 rad sub-goal by exploration (results/learning/README.md), so a run
can opt in (``[demos] source = "scripted"``) to start with the scripted controller's transitions in
its replay buffer and, with ``[ddpg] bc_alpha > 0``, its actions as the behaviour-cloning target of
the actor loss (A17) — DDPG from demonstrations (Vecerik et al. 2017) rather than the paper's DDPG.
Episode i of the demonstrations is reset with ``seed + DEMO_SEED_OFFSET + i``, apart from training
and evaluation seeds.
"""
from __future__ import annotations

from typing import Any

import numpy as np

DEMO_SEED_OFFSET = 2_000_000


def scripted_demonstrations(policy: str, damper: str, difficulty: str, episodes: int, seed: int = 0,
                            env_kwargs: dict[str, Any] | None = None) -> tuple[list[Any], np.ndarray, np.ndarray]:
    """(transitions, states, actions) of ``episodes`` scripted episodes in ``policy``'s env.

    Transitions are (S, u, r, S', terminated), the action clipped to the env's bounds; the last step of
    a truncated episode is kept (its S' is the env's real next observation).
    """
    import sim2d
    from agents.base import Transition
    from sim2d.scripted import ScriptedController

    env = sim2d.make_env(policy, damper=damper, difficulty=difficulty, **(env_kwargs or {}))
    ctrl = ScriptedController(env, seed=seed)
    low, high = env.action_space.low, env.action_space.high
    out: list[Any] = []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + DEMO_SEED_OFFSET + i)
            done = False
            while not done:
                act = np.clip(np.asarray(ctrl.predict(obs), np.float32), low, high).astype(np.float32)
                nxt, r, term, trunc, _ = env.step(act)
                out.append(Transition(np.asarray(obs, np.float32), act, float(r), np.asarray(nxt, np.float32), bool(term)))
                obs, done = nxt, term or trunc
    finally:
        env.close()
    states = np.array([t.obs for t in out], np.float32).reshape(-1, env.observation_space.shape[0])
    actions = np.array([t.action for t in out], np.float32).reshape(-1, env.action_space.shape[0])
    return out, states, actions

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

import time
from typing import Any

import numpy as np

DEMO_SEED_OFFSET = 2_000_000


def _scripted_action(ctrl: Any, obs: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The scripted controller's action for the env's current state, clipped to the bounds, float32."""
    return np.clip(np.asarray(ctrl.predict(obs), np.float32), low, high).astype(np.float32)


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
                act = _scripted_action(ctrl, obs, low, high)
                nxt, r, term, trunc, _ = env.step(act)
                out.append(Transition(np.asarray(obs, np.float32), act, float(r), np.asarray(nxt, np.float32), bool(term)))
                obs, done = nxt, term or trunc
    finally:
        env.close()
    states = np.array([t.obs for t in out], np.float32).reshape(-1, env.observation_space.shape[0])
    actions = np.array([t.action for t in out], np.float32).reshape(-1, env.action_space.shape[0])
    return out, states, actions


DAGGER_SEED_OFFSET = 2_500_000  #: DAgger roll-out i of round r is reset with seed + offset + 10_000 r + i


def scripted_labels(env: Any, ctrl: Any, driver: Any, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """DAgger roll-outs: ``driver`` acts, the scripted controller labels every visited state.

    Returns (states, labels, the driver's success rate). The controller reads the env's own state
    (``env.unwrapped.episode``), so a label is what it would do from exactly where the actor got to.
    """
    low, high = env.action_space.low, env.action_space.high
    states, labels, successes = [], [], 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, info = False, {}
        while not done:
            states.append(np.asarray(obs, np.float32))
            labels.append(_scripted_action(ctrl, obs, low, high))
            obs, _, term, trunc, info = env.step(driver.predict(obs, deterministic=True))
            done = term or trunc
        successes += bool(info.get("success"))
    n_obs, n_act = env.observation_space.shape[0], env.action_space.shape[0]
    return (np.array(states, np.float32).reshape(-1, n_obs), np.array(labels, np.float32).reshape(-1, n_act),
            successes / max(episodes, 1))


def clone_scripted(agent: Any, config: Any, log: Any = None) -> tuple[dict[str, Any], list[Any], np.ndarray, np.ndarray]:
    """``init = "scripted"`` (departure A19): behaviour cloning (eq. 5) of the scripted controller, then DAgger.

    ``config`` is the run's :class:`agents.run_config.TrainConfig`: ``demo_episodes`` scripted episodes
    give the first data set, ``config.imitation`` the cloning settings (epochs, batch, lr, schedule,
    input standardisation, DAgger rounds/roll-outs/epochs), exactly as for the global policy's expert.
    Returns (info, demonstration transitions for the replay buffer, all states, their scripted labels),
    the last two for the ``bc_alpha`` term of fine-tuning.
    """
    import sim2d
    from agents.imitation import _ActorPolicy, behaviour_clone, seeded_torch
    from sim2d.scripted import ScriptedController

    say = log or (lambda msg: None)
    cfg, seed = config.imitation, config.seed
    t0 = time.perf_counter()
    transitions, states, actions = scripted_demonstrations(config.policy, config.damper, config.difficulty,
                                                           config.demo_episodes, seed, config.env_kwargs)
    say(f"scripted imitation: {config.demo_episodes} demonstrations, {len(states)} samples")
    fit = dict(batch_size=cfg.batch_size, lr=cfg.lr, weight_decay=cfg.weight_decay,
               normalise_inputs=cfg.normalise_inputs, lr_schedule=cfg.lr_schedule)
    with seeded_torch(seed):
        behaviour_clone(agent.actor, states, actions, epochs=cfg.epochs, seed=seed, **fit)
        env = sim2d.make_env(config.policy, damper=config.damper, difficulty=config.difficulty,
                             **(config.env_kwargs or {}))
        ctrl, driver = ScriptedController(env, seed=seed), _ActorPolicy(agent.actor)
        all_s, all_a, rounds = [states], [actions], []
        try:
            for r in range(cfg.dagger_rounds):
                s, a, success = scripted_labels(env, ctrl, driver, cfg.dagger_episodes,
                                                seed + DAGGER_SEED_OFFSET + 10_000 * r)
                rounds.append({"round": r, "samples": len(s), "actor_success": success})
                say(f"scripted imitation: DAgger round {r + 1}/{cfg.dagger_rounds}: actor success {success:.0%}")
                all_s.append(s)
                all_a.append(a)
                behaviour_clone(agent.actor, np.concatenate(all_s), np.concatenate(all_a), epochs=cfg.dagger_epochs,
                                seed=seed + r + 1, **fit)
        finally:
            env.close()
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    info = {"source": "scripted", "demo_episodes": config.demo_episodes, "demo_samples": len(states),
            "dagger": rounds, "aggregated_samples": int(sum(len(s) for s in all_s)),
            "wall_time_s": time.perf_counter() - t0}
    return info, transitions, np.concatenate(all_s), np.concatenate(all_a)


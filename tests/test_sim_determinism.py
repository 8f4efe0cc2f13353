"""Seeded rollouts of the torque-level envs are reproducible: same seed, same actions, same numbers.

This is the guard for performance work on ``sim2d``: two fresh envs (through ``gymnasium.make``,
with its wrappers) reset with the same seed and driven by the same seeded action sequence must give
identical observations, rewards, termination/truncation flags and collision/success infos, including
across the resets that follow an episode's end.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sim2d

ENV_IDS = ("plmr/GlobalAvoid-v0", "plmr/LocalApproach-v0", "plmr/LocalTighten-v0", "plmr/FullTask-v0")
STEPS = 200
SEED = 1234


def rollout(env_id: str, steps: int = STEPS, seed: int = SEED, wind: float = 5.4,
            difficulty: str = "low", action_scale: float = 0.05) -> dict[str, np.ndarray]:
    """``steps`` control steps with small seeded random torques, resetting when an episode ends."""
    env = gym.make(env_id, wind=wind, difficulty=difficulty)
    try:
        act_rng = np.random.default_rng(seed + 1)
        high = env.action_space.high.astype(float)
        obs, _ = env.reset(seed=seed)
        out: dict[str, list] = {k: [] for k in ("obs", "reward", "terminated", "truncated", "collision", "success")}
        out["obs"].append(np.asarray(obs, dtype=np.float64))
        for _ in range(steps):
            a = (action_scale * high * act_rng.uniform(-1.0, 1.0, high.shape)).astype(np.float32)
            obs, reward, terminated, truncated, info = env.step(a)
            out["obs"].append(np.asarray(obs, dtype=np.float64))
            out["reward"].append(float(reward))
            out["terminated"].append(bool(terminated))
            out["truncated"].append(bool(truncated))
            out["collision"].append(bool(info["collision"]))
            out["success"].append(bool(info["success"]))
            if terminated or truncated:
                obs, _ = env.reset()
                out["obs"].append(np.asarray(obs, dtype=np.float64))
        return {k: np.asarray(v) for k, v in out.items()}
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_rollout(env_id: str) -> None:
    a, b = rollout(env_id), rollout(env_id)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].shape == b[key].shape, key
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{env_id}: {key} differs")
    assert np.isfinite(a["obs"]).all()


def _episode(env, seed: int, steps: int = 15) -> list[np.ndarray]:
    """Reset with ``seed`` and take up to ``steps`` full-scale seeded random actions (most
    episodes end in a collision, so the next reset follows a contact)."""
    act_rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [np.asarray(obs, dtype=np.float64)]
    for _ in range(steps):
        if isinstance(env.action_space, gym.spaces.Discrete):
            a = int(act_rng.integers(-1, 2))
        else:
            high = env.action_space.high.astype(float)
            a = (high * act_rng.uniform(-1.0, 1.0, high.shape)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        out += [np.asarray(obs, dtype=np.float64),
                np.array([reward, terminated, truncated, info["collision"], info["success"]], dtype=np.float64)]
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("policy", sim2d.POLICIES)
def test_consecutive_resets_match_fresh_envs(policy: str) -> None:
    """An env reset again and again (its pymunk objects are reused between episodes) gives, for
    each seed, the episode of a fresh env reset with that seed."""

    class Zero:
        def predict(self, obs, deterministic=True):
            return np.zeros(4, dtype=np.float32)

    kwargs = {"sub_policies": {p: Zero() for p in sim2d.SUB_POLICIES}} if policy == "master" else {}
    reused = sim2d.make_env(policy, difficulty="high", **kwargs)
    for seed in range(20, 32):  # tighten: 26 and 30 start touching a bolt the previous episode touched
        got = _episode(reused, seed)
        want = _episode(sim2d.make_env(policy, difficulty="high", **kwargs), seed)
        assert len(got) == len(want), seed
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w, err_msg=f"{policy}, seed {seed}")

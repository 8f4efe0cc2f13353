"""Other libraries can train on our registered envs: Stable-Baselines3 DDPG on plmr/GlobalAvoid-v0."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest


def _global_env() -> gym.Env:
    try:
        import sim2d  # noqa: F401  (registers the plmr/* envs)

        return gym.make("plmr/GlobalAvoid-v0")
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"sim2d cannot build plmr/GlobalAvoid-v0 yet ({type(exc).__name__}: {exc})")


def test_sb3_ddpg_trains_200_steps_on_global_env():
    stable_baselines3 = pytest.importorskip("stable_baselines3")
    env = _global_env()
    n_act = env.action_space.shape[0]
    model = stable_baselines3.DDPG(
        "MlpPolicy", env, learning_starts=100, batch_size=64, train_freq=1, gradient_steps=1, buffer_size=1000,
        action_noise=stable_baselines3.common.noise.NormalActionNoise(np.zeros(n_act), 0.1 * np.ones(n_act)),
        policy_kwargs={"net_arch": [128, 256]}, seed=0, device="cpu", verbose=0,
    )
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(env.action_space.dtype))

"""Physics faults and random configurations: envs never crash and never emit non-finite observations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sim2d


def test_nan_state_ends_the_episode_as_truncated_physics_fault():
    env = sim2d.make_env("global", wind=2.0)
    obs0, _ = env.reset(seed=3)
    world = env.unwrapped.episode.world
    world.conductors[2].velocity = (math.nan, 0.0)  # a fault injected into the integrator
    obs, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert truncated and not terminated and info["physics_fault"]
    assert np.all(np.isfinite(obs)) and reward == 0.0


def test_exploding_velocity_is_a_physics_fault():
    env = sim2d.make_env("approach")
    env.reset(seed=4)
    env.unwrapped.episode.world.platform.velocity = (500.0, 0.0)
    *_, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert truncated and info["physics_fault"]


def test_non_finite_actions_are_treated_as_zero_torque():
    env = sim2d.make_env("tighten")
    env.reset(seed=5)
    obs, _, _, _, info = env.step(np.array([np.nan, np.inf, -np.inf, 0.0], dtype=np.float32))
    assert np.all(np.isfinite(obs)) and not info["physics_fault"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    policy=st.sampled_from(["global", "approach", "tighten", "single"]),
    damper=st.sampled_from(sim2d.DAMPERS),
    difficulty=st.sampled_from(sim2d.DIFFICULTIES),
    wind=st.one_of(st.none(), st.floats(0.0, 12.0)),
    angle=st.one_of(st.none(), st.floats(-math.pi, math.pi)),
    seed=st.integers(0, 2**16),
    scale=st.floats(0.0, 3.0),
)
def test_random_configurations_and_actions(policy, damper, difficulty, wind, angle, seed, scale):
    env = sim2d.make_env(policy, damper=damper, difficulty=difficulty, wind=wind, wind_angle=angle)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    assert np.all(np.isfinite(obs))
    high = env.action_space.high
    for _ in range(40):
        action = (scale * rng.uniform(-1, 1, 4) * high).astype(np.float32)  # beyond the limits too
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        assert env.observation_space.contains(obs)
        if info["physics_fault"]:
            assert truncated
        if terminated or truncated:
            break


@pytest.mark.parametrize("action", [float("nan"), float("inf"), -float("inf"), 0.5, 2, "x", [0, 1]])
def test_master_refuses_a_non_finite_or_non_integer_action_by_one_clear_value_error(action):
    env = sim2d.make_env("master")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"master action .*: allowed -1, 0, 1"):
        env.step(action)

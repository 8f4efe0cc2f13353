"""Gymnasium conformance of every registered env, and the task's solvability by the scripted controller."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim2d
from sim2d.scripted import ScriptedController, ScriptedMaster


class _Zero:
    def predict(self, obs, deterministic=True):
        return np.zeros(4, dtype=np.float32)


@pytest.mark.parametrize("policy", sim2d.POLICIES)
def test_check_env_passes(policy):
    kwargs = {"sub_policies": {p: _Zero() for p in sim2d.SUB_POLICIES}} if policy == "master" else {}
    env = gym.make(sim2d.POLICY_ENV_IDS[policy], damper="FDZ-5F", difficulty="high", **kwargs)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == sim2d.MAX_EPISODE_STEPS[policy]


@pytest.mark.parametrize("policy", ["global", "master"])
def test_rgb_render(policy):
    env = sim2d.make_env(policy, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0


def test_bad_options_fail_naming_the_value():
    with pytest.raises(ValueError, match="FD-9"):
        sim2d.make_env("global", damper="FD-9")
    with pytest.raises(ValueError, match="medium"):
        sim2d.make_env("global", difficulty="medium")
    with pytest.raises(ValueError, match="-3"):
        sim2d.make_env("global", wind=-3.0)
    with pytest.raises(ValueError, match="walk"):
        sim2d.make_env("walk")


def test_info_keys_and_float32_observations():
    env = sim2d.make_env("single", wind=3.0)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(env.action_space.sample() * 0)
    for key in ("success", "collision", "physics_fault", "tool_path_length", "time_s"):
        assert key in info
    assert info["time_s"] == pytest.approx(0.1)


def test_random_torques_collide_in_most_episodes():
    env = sim2d.make_env("global", difficulty="low")
    env.action_space.seed(0)
    collided = 0
    for ep in range(10):
        env.reset(seed=100 + ep)
        while True:
            _, _, term, trunc, info = env.step(env.action_space.sample())
            if term or trunc:
                break
        collided += info["collision"]
    assert collided >= 6


def _run(env, policy, seed):
    obs, info = env.reset(seed=seed)
    while True:
        obs, r, term, trunc, info = env.step(policy.predict(obs))
        if term or trunc:
            return info


def test_scripted_controller_solves_the_full_task_fd5_low():
    """The task is solvable without learning (the 100-episode rate is `plmr evaluate scripted`)."""
    env = sim2d.make_env("single", damper="FD-5", difficulty="low")
    ctrl = ScriptedController(env)
    results = [_run(env, ctrl, 2000 + k) for k in range(6)]
    assert sum(r["success"] for r in results) >= 5
    ok = [r for r in results if r["success"]]
    assert all(0.2 < r["tool_path_length"] < 3.0 for r in ok)


def test_scripted_sub_tasks_and_master():
    for policy in ("approach", "tighten"):
        env = sim2d.make_env(policy)
        ctrl = ScriptedController(env)
        assert sum(_run(env, ctrl, 30 + k)["success"] for k in range(4)) >= 3
    env = sim2d.make_env("master")  # scripted sub-policies
    master = ScriptedMaster(env)
    info = _run(env, master, 2001)
    assert info["success"] and [t["policy"] for t in info["trace"]][-1] == "tighten"


def test_scripted_master_keeps_local_phases_within_their_half_scale_bounds():
    """In the master env the local sub-policies are clipped to half the torque range; the scripted
    servo must plan within it, or the clipping bends its path off the bolt axis (Table 2's scripted
    reference on FD-5 low collided with the bolt in 3 of 10 episodes: seeds 2000003, 2000004, 2000008)."""
    env = sim2d.make_env("master", damper="FD-5", difficulty="low")
    master = ScriptedMaster(env)
    results = [_run(env, master, seed) for seed in (2_000_003, 2_000_004, 2_000_008)]
    assert all(r["success"] for r in results), [(r["success"], r["contacts"]) for r in results]
    inner = env.unwrapped
    approach = inner._policy("approach")
    obs, _ = env.reset(seed=2_000_004)
    u = np.asarray(approach.predict(obs[inner._driver._index["approach"]]))
    assert np.all(np.abs(u) <= inner.sub_policy_limits["approach"] + 1e-5)


def test_approach_start_distance_moves_the_start_along_the_axis():
    """``start_distance`` (departure A20) draws each start that far in front of the head; the default is 0.10 m."""
    def head_distances(**kwargs):
        env = sim2d.make_env("approach", **kwargs)
        out = []
        for seed in range(6):
            env.reset(seed=seed)
            out.append(env.unwrapped.episode.errors()[1].eps_tp_head)
        env.close()
        return np.array(out)

    near = head_distances(start_distance=(0.015, 0.03))
    default = head_distances()
    assert np.all(near < 0.04) and np.all(default > 0.06), (near, default)
    env = sim2d.make_env("approach")
    env.reset(seed=0, options={"standoff": 0.02})  # one episode's distance by reset option
    assert env.unwrapped.episode.errors()[1].eps_tp_head < 0.03
    env.close()


@pytest.mark.parametrize("bad", [(0.1, 0.05), (0.0, 0.1), (0.01, 1.0), "near", (0.01,)])
def test_bad_start_distance_fails_naming_the_value(bad):
    with pytest.raises(ValueError, match="start_distance"):
        sim2d.make_env("approach", start_distance=bad)

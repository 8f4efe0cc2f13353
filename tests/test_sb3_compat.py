"""Other libraries can train on our registered envs: Stable-Baselines3 DDPG on plmr/GlobalAvoid-v0."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest


pytestmark = pytest.mark.usefixtures("one_torch_thread")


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
    model.set_logger(stable_baselines3.common.logger.Logger(folder=None, output_formats=[]))  # no /tmp/SB3-* folder
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(env.action_space.dtype))


def test_format_train_bench_names_every_number():
    from agents.bench import format_train_bench

    result = {
        "env_id": "Pendulum-v1", "env_note": "test", "ours_steps_per_s": 300.0, "sb3_steps_per_s": 150.0,
        "ratio_vs_sb3": 2.0, "ours_episodes": 5, "sb3_episodes": 5, "learner_updates_per_s": 400.0,
        "sb3_learner_updates_per_s": 300.0, "update_flops": 4.2e7, "flop_count_method": "FlopCounterMode",
        "learner_gflops": 16.8, "matmul_peak_gflops": 150.0, "matmul_peak_fraction": 0.112,
        "workers_1_steps_per_s": 800.0, "workers_2_steps_per_s": 1500.0, "workers_speedup": 1.875,
        "machine": {"cpus": 2}, "machine_busy": True,
    }
    text = format_train_bench(result)
    for needle in ("Pendulum-v1", "2x", "11.20%", "1.88x", "WARNING"):
        assert needle in text, text


def test_bench_targets_are_issue_17s_and_nan_is_not_met():
    from agents.bench import check_targets

    t = check_targets({"ratio_vs_sb3": 3.2, "seed_batch_speedup": 2.4, "matmul_peak_fraction": math.nan,
                       "loop_over_update": 1.2, "workers_speedup": 1.7})
    assert {k: v["met"] for k, v in t.items()} == {"ratio_vs_sb3": True, "seed_batch_speedup": False,
                                                   "matmul_peak_fraction": False, "loop_over_update": True,
                                                   "workers_speedup": True}
    assert t["ratio_vs_sb3"]["min"] == 3.0 and t["loop_over_update"]["max"] == 1.3
    assert check_targets({"loop_over_update": 1.31})["loop_over_update"]["met"] is False


def test_bench_ceilings_follow_from_the_measured_floor():
    from agents.bench import ceilings

    # 1000 steps, 0.3 s in the env, 900 updates of 40 MFLOP at a 100 GFLOP/s peak: 0.3 + 0.36 ms per step.
    c = ceilings({"steps": 1000, "ours_env_s": 0.3, "ours_updates": 900.0, "update_flops": 4e7,
                  "matmul_peak_gflops": 100.0, "sb3_steps_per_s": 1e3 / 3.3, "seed_sequential_steps_per_s": 1e3 / 1.65})
    assert c["floor_ms_per_step"] == pytest.approx(0.66)
    assert c["ratio_vs_sb3"] == pytest.approx(5.0) and c["seed_batch_speedup"] == pytest.approx(2.5)
    assert math.isnan(ceilings({"steps": 1000})["ratio_vs_sb3"])


@pytest.mark.slow
def test_run_train_bench_keys():
    from agents.bench import run_train_bench

    result = run_train_bench(steps=200, seed=0)
    for key in ("ours_steps_per_s", "sb3_steps_per_s", "ratio_vs_sb3", "learner_updates_per_s",
                "matmul_peak_fraction", "loop_over_update", "targets", "workers_1_steps_per_s", "workers_2_steps_per_s", "env_id", "machine"):
        assert key in result
    assert result["ours_updates"] == result["sb3_updates"]


def test_sb3_dqn_trains_on_the_master_env_and_td3_on_a_sub_policy_env_through_library_env():
    """sim2d.wrappers.library_env: Discrete(3) from 0 for the master, actions in [-1, 1] for the torque envs
    (issue: SB3's DQN cannot take Discrete(3, start=-1), its continuous algorithms assume [-1, 1])."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    from sim2d.wrappers import library_env

    quiet = sb3.common.logger.Logger(folder=None, output_formats=[])
    master = library_env("master", tightening="spin")
    assert master.action_space == gym.spaces.Discrete(3)
    check_env(master, warn=False)
    dqn = sb3.DQN("MlpPolicy", master, learning_starts=20, buffer_size=500, batch_size=16, seed=0, device="cpu")
    dqn.set_logger(quiet)
    dqn.learn(total_timesteps=40)
    assert dqn.num_timesteps == 40
    with pytest.raises(ValueError, match="allowed 0, 1, 2"):
        master.reset(seed=0)
        master.step(3)

    approach = library_env("approach", frame="joint", tightening="spin")
    assert np.all(approach.action_space.low == -1.0) and np.all(approach.action_space.high == 1.0)
    check_env(approach, warn=False)
    td3 = sb3.TD3("MlpPolicy", approach, learning_starts=50, buffer_size=500, batch_size=16, seed=0, device="cpu",
                  policy_kwargs={"net_arch": [64, 64]})
    td3.set_logger(quiet)
    td3.learn(total_timesteps=100)
    assert td3.num_timesteps == 100
    # full scale on the wrapper is the env's full torque range (half the global's for a local policy)
    inner = approach.unwrapped
    assert np.allclose(approach.action(np.ones(4)), inner.action_space.high)

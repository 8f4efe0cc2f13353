"""Peer check: Stable-Baselines3 TD3 (or DDPG) on plmr/LocalApproach-v0, FD-5 low (results/learning/start_distance).

SB3 defaults (lr 1e-3, tau 0.005, Gaussian action noise 0.1 of the half-range, twin critics, delayed
actor, target smoothing) with the paper's 128-256 networks, 1,000 warm-up steps, seed 0. Training envs
start ``start_distance=(LO, HI)`` in front of the head (departure A20; LO = HI = 0: the default 0.10 m
stand-off starts); every 2,500 steps 20 deterministic evaluation episodes (seeds 1,000,000 + i) from the
default stand-off print (success rate, collision rate) and the wall-clock (s).

    python experiments/sb3_td3_approach.py td3|ddpg LO HI STEPS
"""
from __future__ import annotations

import argparse

EVAL_EVERY, EVAL_EPISODES, SEED0 = 2500, 20, 1_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("algo", choices=("td3", "ddpg"), help="SB3 algorithm")
    p.add_argument("lo", type=float, help="nearest training start in front of the head (m)")
    p.add_argument("hi", type=float, help="farthest training start (m); 0: the default stand-off starts")
    p.add_argument("steps", type=int, help="env steps to train")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Imports after the arguments, so --help answers without loading torch.
    import time

    import numpy as np
    import torch
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    import sim2d

    torch.set_num_threads(1)
    env = sim2d.make_env("approach", **({"start_distance": (args.lo, args.hi)} if args.hi > 0 else {}))
    eval_env = sim2d.make_env("approach")
    noise = NormalActionNoise(np.zeros(env.action_space.shape[0]), 0.1 * env.action_space.high)
    cls = TD3 if args.algo == "td3" else DDPG
    model = cls("MlpPolicy", env, action_noise=noise, policy_kwargs=dict(net_arch=[128, 256]), learning_starts=1000,
                seed=0, verbose=0)
    model.set_logger(Logger(None, []))

    def evaluate() -> tuple[float, float]:
        s = c = 0
        for i in range(EVAL_EPISODES):
            obs, _ = eval_env.reset(seed=SEED0 + i)
            while True:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, term, trunc, info = eval_env.step(action)
                if term or trunc:
                    s += info["success"]
                    c += info["collision"]
                    break
        return s / EVAL_EPISODES, c / EVAL_EPISODES

    t0, done = time.time(), 0
    while done < args.steps:
        model.learn(EVAL_EVERY, reset_num_timesteps=False)
        done += EVAL_EVERY
        print(done, evaluate(), round(time.time() - t0), flush=True)


if __name__ == "__main__":
    main()

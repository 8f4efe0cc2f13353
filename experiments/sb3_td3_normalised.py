"""Peer check: Stable-Baselines3 TD3 (or SAC) on plmr/LocalApproach-v0, FD-5 low, seed 0, with the observation
scaled as our networks see it (A14) and actions in [-1, 1] (results/learning/README.md, Diagnosis).

SB3 TD3 defaults (lr 1e-3, tau 0.005, batch 256, twin critics, delayed actor, target smoothing) with
256-256 networks, Gaussian action noise 0.1, 1,000 warm-up steps. ``--sac``: SB3 SAC with its defaults
(lr 3e-4, tau 0.005, batch 256, twin critics, automatic entropy coefficient, 256-256 networks, warm-up
changed to the same 1,000) instead. ``--start-distance LO,HI``: training episodes start LO-HI m in front
of the head (departure A20). Every 2,500 steps 20 deterministic evaluation episodes (seeds 1,000,000 + i)
from the default stand-off print (success rate, collision rate, mean return) and the wall-clock (s).

    python experiments/sb3_td3_normalised.py [--sac] [--start-distance LO,HI] STEPS

(The collision-free mode of the diagnosis patched ``sim2d.episode.Episode.step`` and was dropped; its rows
in results/learning/README.md keep their numbers and logs.)
"""
from __future__ import annotations

import argparse

EVAL_EVERY, EVAL_EPISODES, SEED0 = 2500, 20, 1_000_000


def _pair(text: str) -> tuple[float, float]:
    lo, hi = (float(x) for x in text.split(","))
    return lo, hi


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("steps", type=int, help="env steps to train")
    p.add_argument("--sac", action="store_true", help="SB3 SAC instead of TD3")
    p.add_argument("--start-distance", type=_pair, metavar="LO,HI", help="training starts LO-HI m in front of the head")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Imports after the arguments, so --help answers without loading torch.
    import time

    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    import sim2d
    from agents.obsnorm import policy_obs_scale

    torch.set_num_threads(1)
    _, scale = policy_obs_scale("approach")

    class Normalised(gym.Wrapper):
        """Observation divided by the A14 indicator scales, actions in [-1, 1] scaled to the torque bounds."""

        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.high = env.action_space.high
            self.action_space = gym.spaces.Box(-1, 1, self.high.shape, np.float32)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32)

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            return (obs / scale).astype(np.float32), info

        def step(self, action):
            obs, r, term, trunc, info = self.env.step(np.asarray(action) * self.high)
            return (obs / scale).astype(np.float32), r, term, trunc, info

    near = {"start_distance": args.start_distance} if args.start_distance else {}
    env = Normalised(sim2d.make_env("approach", **near))
    eval_env = Normalised(sim2d.make_env("approach"))
    if args.sac:
        model = SAC("MlpPolicy", env, policy_kwargs=dict(net_arch=[256, 256]), learning_starts=1000, seed=0, verbose=0)
    else:
        model = TD3("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(4), 0.1 * np.ones(4)),
                    policy_kwargs=dict(net_arch=[256, 256]), learning_starts=1000, seed=0, verbose=0)
    model.set_logger(Logger(None, []))

    def evaluate() -> tuple[float, float, float]:
        s = c = ret = 0.0
        for i in range(EVAL_EPISODES):
            obs, _ = eval_env.reset(seed=SEED0 + i)
            while True:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, info = eval_env.step(action)
                ret += r
                if term or trunc:
                    s += info["success"]
                    c += info["collision"]
                    break
        return s / EVAL_EPISODES, c / EVAL_EPISODES, ret / EVAL_EPISODES

    t0, done = time.time(), 0
    while done < args.steps:
        model.learn(EVAL_EVERY, reset_num_timesteps=False)
        done += EVAL_EVERY
        print(done, evaluate(), round(time.time() - t0), flush=True)


if __name__ == "__main__":
    main()

"""Peer check (not part of the package): Stable-Baselines3 TD3 (or SAC) on plmr/LocalApproach-v0, FD-5 low,
seed 0, with the observation scaled as our networks see it (A14) and actions in [-1, 1].

    python sb3_td3_normalised.py [--sac] STEPS collision-free|real [LO,HI]

``--sac``: SB3 SAC with its defaults (lr 3e-4, tau 0.005, batch 256, twin critics, automatic entropy
coefficient, 256-256 networks, 100 warm-up steps changed to the same 1,000) instead of TD3.

SB3 TD3 defaults (lr 1e-3, tau 0.005, batch 256, twin critics, delayed actor, target smoothing) with
256-256 networks, Gaussian action noise 0.1, 1,000 warm-up steps. ``collision-free``: training and
evaluation ignore collisions (a plain reach); ``LO,HI``: training episodes start LO-HI m in front of
the head (departure A20). Every 2,500 steps 20 deterministic evaluation episodes (seeds 1,000,000 + i)
from the default stand-off print (success rate, collision rate, mean return) and the wall-clock (s).
"""
import dataclasses
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise

import sim2d
from agents.obsnorm import policy_obs_scale
from sim2d.episode import Episode

torch.set_num_threads(1)
sac = sys.argv[1] == "--sac"
if sac:
    del sys.argv[1]
steps, rule = int(sys.argv[1]), sys.argv[2]
near = tuple(float(x) for x in sys.argv[3].split(",")) if len(sys.argv) > 3 else None
if rule == "collision-free":
    step = Episode.step
    Episode.step = lambda self, u: dataclasses.replace(step(self, u), collision=False, contacts=[])
_, scale = policy_obs_scale("approach")


class Normalised(gym.Wrapper):
    def __init__(self, env):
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


env = Normalised(sim2d.make_env("approach", **({"start_distance": near} if near else {})))
eval_env = Normalised(sim2d.make_env("approach"))
if sac:
    model = SAC("MlpPolicy", env, policy_kwargs=dict(net_arch=[256, 256]), learning_starts=1000, seed=0, verbose=0)
else:
    model = TD3("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(4), 0.1 * np.ones(4)),
                policy_kwargs=dict(net_arch=[256, 256]), learning_starts=1000, seed=0, verbose=0)
model.set_logger(Logger(None, []))


def evaluate(k: int = 20) -> tuple[float, float, float]:
    s = c = ret = 0.0
    for i in range(k):
        obs, _ = eval_env.reset(seed=10**6 + i)
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = eval_env.step(action)
            ret += r
            if term or trunc:
                s += info["success"]
                c += info["collision"]
                break
    return s / k, c / k, ret / k


t0, done = time.time(), 0
while done < steps:
    model.learn(2500, reset_num_timesteps=False)
    done += 2500
    print(done, evaluate(), round(time.time() - t0), flush=True)

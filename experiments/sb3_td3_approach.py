"""Peer check (not part of the package): Stable-Baselines3 TD3 on plmr/LocalApproach-v0, FD-5 low.

    python sb3_td3_approach.py td3|ddpg LO HI STEPS     (LO = HI = 0: the default 0.10 m stand-off starts)

SB3 defaults (lr 1e-3, tau 0.005, Gaussian action noise 0.1 of the half-range, twin critics, delayed
actor, target smoothing) with the paper's 128-256 networks, 1,000 warm-up steps, seed 0. Training envs
start ``start_distance=(LO, HI)`` in front of the head (departure A20); every 2,500 steps 20
deterministic evaluation episodes (seeds 1,000,000 + i) from the default stand-off print
(success rate, collision rate) and the wall-clock.
"""
import sys, time, numpy as np, torch
torch.set_num_threads(1)
import sim2d
from stable_baselines3 import TD3, DDPG
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.logger import Logger
algo, lo, hi, steps = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
kw = dict(start_distance=(lo, hi)) if hi > 0 else {}
env = sim2d.make_env("approach", **kw)
eval_env = sim2d.make_env("approach")
n = env.action_space.shape[0]
noise = NormalActionNoise(np.zeros(n), 0.1 * env.action_space.high)
cls = TD3 if algo == "td3" else DDPG
model = cls("MlpPolicy", env, action_noise=noise, policy_kwargs=dict(net_arch=[128, 256]), learning_starts=1000, seed=0, verbose=0)
model.set_logger(Logger(None, []))
def evaluate(k=20):
    s = c = 0
    for i in range(k):
        o, _ = eval_env.reset(seed=10**6 + i)
        while True:
            a, _ = model.predict(o, deterministic=True)
            o, r, te, tr, info = eval_env.step(a)
            if te or tr:
                s += info["success"]; c += info["collision"]; break
    return s / k, c / k
t = time.time()
done = 0
while done < steps:
    model.learn(2500, reset_num_timesteps=False)
    done += 2500
    print(done, evaluate(), round(time.time() - t), flush=True)

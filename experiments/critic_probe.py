"""Scratch: a trained DDPG approach agent's critic at six 8 mm starts (evaluation seeds 1,000,000-5), its own action
against zero torque, and what each does in one step.

    python critic_probe.py AGENT.pt
"""
import sys

import numpy as np
import torch

import sim2d
from agents.checkpoint import load_agent

agent, _ = load_agent(sys.argv[1])
for i in range(6):
    outcome = {}
    for name in ("mu", "zero"):
        env = sim2d.make_env("approach")
        obs, _ = env.reset(seed=10**6 + i, options={"standoff": 0.008})
        action = agent.predict(obs, deterministic=True) if name == "mu" else np.zeros(4, dtype=np.float32)
        with torch.no_grad():
            q = float(agent.critic(torch.as_tensor(obs[None]), torch.as_tensor(action[None])))
        _, _, _, _, info = env.step(action)
        outcome[name] = (np.round(action, 1), q, info["success"], info["collision"])
    (mu, q_mu, s_mu, c_mu), (_, q0, s0, c0) = outcome["mu"], outcome["zero"]
    print(i, "mu", mu, f"Q(mu) {q_mu:.1f} Q(0) {q0:.1f} | mu -> success {s_mu} collision {c_mu} "
          f"| zero -> success {s0} collision {c0}")

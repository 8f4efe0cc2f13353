"""Check of diagnose_approach.py --caps: with L = 0 its autograd actor step equals the package's hand-written one
(one update of a fresh sb3_like agent on a random batch; prints the step size and the largest difference)."""
import sys

import numpy as np
import torch

sys.argv = ['x', 'sway']
exec(open('diagnose_approach.py').read().split('def apply_leading_flags')[0])
import sim2d
from agents.ddpg import DDPG
from agents.replay import Batch
from agents.run_config import make_config
cfg = make_config('sb3_like.config.toml')
env = sim2d.make_env('approach')
def agent():
    return DDPG(env.observation_space, env.action_space, cfg.ddpg, seed=0)
rng = np.random.default_rng(0)
K = 64
b = Batch(obs=torch.tensor(rng.normal(size=(K, 31)), dtype=torch.float32), actions=torch.tensor(rng.uniform(-1, 1, (K, 4)) * env.action_space.high, dtype=torch.float32),
          rewards=torch.tensor(rng.normal(size=K), dtype=torch.float32), next_obs=torch.tensor(rng.normal(size=(K, 31)), dtype=torch.float32),
          terminated=torch.zeros(K))
a1 = agent(); a1.update(b); p1 = torch.cat([p.flatten() for p in a1.actor.parameters()])
temporal_smoothness(0.0)
a2 = agent(); a2.update(b); p2 = torch.cat([p.flatten() for p in a2.actor.parameters()])
p0 = torch.cat([p.flatten() for p in agent().actor.parameters()])
print("step size", (p1 - p0).abs().max().item(), "manual vs autograd", (p1 - p2).abs().max().item())

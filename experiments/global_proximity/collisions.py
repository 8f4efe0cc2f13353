"""Where and when a shipped global policy collides: the contact pairs, the step of the collision and the tool's
distance to the stand-off point then (the evidence for departure A32).

    python experiments/global_proximity/collisions.py results/policies/global/FD-5-low-s0.pt --episodes 60
"""
from __future__ import annotations

import argparse
import collections
import sys

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policy")
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--seed", type=int, default=3_000_000, help="first episode seed (held-out: 3,000,000)")
    a = p.parse_args(argv)
    from agents.checkpoint import load_meta, load_policy, trainer_env_factory
    from agents.trainer import EnvFactory
    from sim2d.tasks import INDICATOR_SLICES

    pol = load_policy(a.policy)
    env = EnvFactory(**trainer_env_factory(load_meta(a.policy)))()
    ends, contacts, steps, dist = collections.Counter(), collections.Counter(), [], []
    for i in range(a.episodes):
        obs, info = env.reset(seed=a.seed + i)
        t = 0
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(pol.predict(obs, deterministic=True))
            done, t = term or trunc, t + 1
        if info.get("success"):
            ends["success"] += 1
        elif info.get("collision"):
            ends["collision"] += 1
            contacts.update(info["contacts"])
            steps.append(t)
            full = env.unwrapped.episode.full_state(None)
            dist.append(float(np.linalg.norm(full[INDICATOR_SLICES["M_tp_g"]][1:])))
        else:
            ends["timeout"] += 1
    print(f"{a.policy}, {a.episodes} episodes from seed {a.seed}: {dict(ends)}")
    print("contacts:", ", ".join(f"{k} {v}" for k, v in contacts.most_common()))
    print("collision step (0.1 s):", sorted(steps))
    print(f"within 0.8 s (8 control steps) of the start: {sum(s <= 8 for s in steps)} of {len(steps)}")
    print("tool to stand-off point at the collision (m):", np.round(sorted(dist), 3).tolist())
    return 0


if __name__ == "__main__":
    sys.exit(main())

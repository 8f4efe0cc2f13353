"""A trained DDPG approach agent's critic at six 8 mm starts (evaluation seeds 1,000,000-5): its own action
against zero torque, and what each does in one step (results/learning/README.md, Diagnosis).

    python experiments/critic_probe.py AGENT.pt
"""
from __future__ import annotations

import argparse

SEED0, STARTS, STANDOFF = 1_000_000, 6, 0.008  # m


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("agent", help="agent.pt of a local-approach DDPG run")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    import numpy as np
    import torch

    import sim2d
    from agents.checkpoint import load_agent

    agent, _ = load_agent(args.agent)
    for i in range(STARTS):
        outcome = {}
        for name in ("mu", "zero"):
            env = sim2d.make_env("approach")
            obs, _ = env.reset(seed=SEED0 + i, options={"standoff": STANDOFF})
            action = agent.predict(obs, deterministic=True) if name == "mu" else np.zeros(4, dtype=np.float32)
            with torch.no_grad():
                q = float(agent.critic(torch.as_tensor(obs[None]), torch.as_tensor(action[None])))
            _, _, _, _, info = env.step(action)
            outcome[name] = (np.round(action, 1), q, info["success"], info["collision"])
        (mu, q_mu, s_mu, c_mu), (_, q0, s0, c0) = outcome["mu"], outcome["zero"]
        print(i, "mu", mu, f"Q(mu) {q_mu:.1f} Q(0) {q0:.1f} | mu -> success {s_mu} collision {c_mu} "
              f"| zero -> success {s0} collision {c0}")


if __name__ == "__main__":
    main()

"""Held-out evaluation of a run's final online actor and of its target (Polyak-averaged, tau 1e-3) actor.

    python results/learning/bolt_frame/target_actor_eval.py RUN/agent.pt

100 deterministic episodes of ``plmr/LocalApproach-v0`` (frame="bolt") from seed 2,000,000, as the
``heldout_*.json`` files here. Prints success and collision rates of both actors.
"""
import sys

import sim2d
from agents.checkpoint import load_agent
from agents.evaluate import evaluate_policy


def main(path: str) -> None:
    agent, _ = load_agent(path)

    def make():
        return sim2d.make_env("approach", frame="bolt")

    for name in ("online", "target"):
        if name == "target":
            agent.actor.load_state_dict(agent.actor_target.state_dict())
        r = evaluate_policy(agent, make, 100, 2_000_000)
        print(f"{name} actor: success {r['success_rate']:.2f}, collision {r['collision_rate']:.2f}")


if __name__ == "__main__":
    main(sys.argv[1])

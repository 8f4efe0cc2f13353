"""The learned bolt-frame approach policy inside the master env (a check of MasterEnv's bolt-frame path).

FD-5 low, the scripted master (oracle phase choice) and the scripted global and tightening phases; the
approach phase is either the scripted one or the learned checkpoint's target actor (A25), on the same
episodes (seeds 3,000,000 + i). Prints success and collision counts of both
(results/learning/bolt_frame/in_hierarchy_seed*.txt).

    python experiments/bolt_frame_in_hierarchy.py RUN/agent.pt [EPISODES]
"""
from __future__ import annotations

import argparse
from typing import Any

SEED0 = 3_000_000


def run(approach: Any, n: int) -> tuple[int, int]:
    """(successes, collisions) in n episodes; ``approach`` None: the scripted approach phase."""
    import sim2d
    from sim2d.scripted import ScriptedController, ScriptedMaster

    env = sim2d.make_env("master", damper="FD-5", difficulty="low")
    master = ScriptedMaster(env)
    inner = env.unwrapped
    scripted = ScriptedController(inner)  # what MasterEnv(sub_policies=None) runs
    subs = {name: scripted.phase_policy(name) for name in ("global", "approach", "tighten")}
    if approach is not None:
        subs["approach"] = approach
    inner.sub_policies = subs
    wins = hits = 0
    for i in range(n):
        obs, _ = env.reset(seed=SEED0 + i)
        while True:
            obs, _, term, trunc, info = env.step(master.predict(obs))
            if term or trunc:
                break
        wins += info["success"]
        hits += info["collision"]
    return wins, hits


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="agent.pt of a bolt-frame local-approach run")
    p.add_argument("episodes", type=int, nargs="?", default=20, help="episodes per arm (default: %(default)s)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    from agents.checkpoint import load_policy

    learned = load_policy(args.checkpoint, expect_policy="approach").target_policy()  # carries the bolt-frame interface
    for name, approach in (("scripted approach", None), ("learned approach (target actor)", learned)):
        wins, hits = run(approach, args.episodes)
        print(f"{name}: {wins} successes, {hits} collisions in {args.episodes} episodes")


if __name__ == "__main__":
    main()

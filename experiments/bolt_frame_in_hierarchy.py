"""The learned bolt-frame approach policy inside the master env (a check of MasterEnv's bolt-frame path).

    python results/learning/bolt_frame/in_hierarchy.py RUN/agent.pt [EPISODES]

FD-5 low, the scripted master (oracle phase choice) and the scripted global and tightening phases; the
approach phase is either the scripted one or the learned checkpoint's target actor (A25), on the same
episodes (seeds 3,000,000 + i). Prints success and collision counts of both.
"""
import sys

import sim2d
from agents.checkpoint import load_policy
from sim2d.scripted import ScriptedMaster


def run(approach, n: int) -> tuple[int, int]:
    env = sim2d.make_env("master", damper="FD-5", difficulty="low")
    master = ScriptedMaster(env)
    inner = env.unwrapped
    subs = {name: inner._policy(name) for name in ("global", "approach", "tighten")}
    if approach is not None:
        subs["approach"] = approach
    inner.sub_policies = subs
    wins = hits = 0
    for i in range(n):
        obs, _ = env.reset(seed=3_000_000 + i)
        while True:
            obs, _, term, trunc, info = env.step(master.predict(obs))
            if term or trunc:
                break
        wins += info["success"]
        hits += info["collision"]
    return wins, hits


def main(path: str, n: int) -> None:
    learned = load_policy(path, expect_policy="approach").target_policy()  # carries the bolt-frame interface
    for name, approach in (("scripted approach", None), ("learned approach (target actor)", learned)):
        wins, hits = run(approach, n)
        print(f"{name}: {wins} successes, {hits} collisions in {n} episodes")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 20)

"""The learned sub-policies under the oracle master (results/hierarchy_with_demos).

``sim2d.scripted.ScriptedMaster`` switches global -> approach -> tightening from the true errors
(stand-off reached, then the bolt head), while the three *learned* checkpoints drive the arm in
``plmr/Master-v0`` (FD-5, low). Episode i is reset with seed 1,000,000 + i, as ``plmr evaluate
--seed 1000000``, so the numbers sit beside the learned master's on the same episodes. Prints the
success and collision rates.

    python experiments/oracle_master.py GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES
"""
from __future__ import annotations

import argparse

SEED0 = 1_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name in ("global", "approach", "tighten"):
        p.add_argument(name, help=f"checkpoint (agent.pt) of the {name} policy")
    p.add_argument("episodes", type=int, help="number of episodes (seeds 1,000,000 + i)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    from agents.evaluate import evaluate_policy
    from agents.trainer import EnvFactory
    from sim2d.scripted import ScriptedMaster

    subs = {"global": getattr(args, "global"), "approach": args.approach, "tighten": args.tighten}
    env = EnvFactory(policy="master", damper="FD-5", difficulty="low", sub_policies=subs)()
    res = evaluate_policy(ScriptedMaster(env), lambda: env, args.episodes, SEED0, max_steps=100)
    print({k: res[k] for k in ("success_rate", "collision_rate", "episodes")})


if __name__ == "__main__":
    main()

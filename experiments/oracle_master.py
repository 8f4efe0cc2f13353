"""The learned sub-policies under the oracle master (results/hierarchy_with_demos; sub-policy selection).

``sim2d.scripted.ScriptedMaster`` switches global -> approach -> tightening from the true errors
(stand-off reached, then the bolt head), while the three *learned* checkpoints drive the arm in
``plmr/Master-v0`` under the chosen interface (``bolt``: spin tightening, sub-goal periods, A26, A30).
Episode i is reset with seed ``--seed`` + i (default 1,000,000, the validation episodes of
``plmr policies ship``), so a candidate sub-policy can be chosen on where the hierarchy takes it, never on the
held-out (3,000,000) or Table 2 (2,000,000) episodes. Prints the success, collision, physics-fault and time-out rates.

    python experiments/oracle_master.py GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES [--damper FD-5 --difficulty low]
"""
from __future__ import annotations

import argparse
import json

SEED0 = 1_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name in ("global", "approach", "tighten"):
        p.add_argument(name, help=f"checkpoint (agent.pt or a shipped policy) of the {name} policy")
    p.add_argument("episodes", type=int, help="number of episodes (seeds --seed + i)")
    p.add_argument("--damper", default="FD-5", choices=("FD-5", "FDZ-5F"))
    p.add_argument("--difficulty", default="low", choices=("low", "high"))
    p.add_argument("--interface", default="bolt", choices=("bolt", "paper"))
    p.add_argument("--seed", type=int, default=SEED0, help="seed of episode 0 (default: the validation episodes)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    from agents.evaluate import evaluate_policy
    from agents.trainer import EnvFactory
    from sim2d.interface import interface_kwargs
    from sim2d.scripted import ScriptedMaster

    subs = {"global": getattr(args, "global"), "approach": args.approach, "tighten": args.tighten}
    env = EnvFactory(policy="master", damper=args.damper, difficulty=args.difficulty, sub_policies=subs,
                     env_kwargs=interface_kwargs("master", args.interface))()
    res = evaluate_policy(ScriptedMaster(env), lambda: env, args.episodes, args.seed, max_steps=100)
    out = {k: res[k] for k in ("success_rate", "collision_rate", "physics_fault_rate", "episodes")}
    out["timeout_rate"] = round(1.0 - out["success_rate"] - out["collision_rate"] - out["physics_fault_rate"], 6)
    print(json.dumps({**vars(args), **out}))


if __name__ == "__main__":
    main()

"""The learned sub-policies under the oracle master (results/hierarchy_with_demos; sub-policy selection).

``sim2d.scripted.ScriptedMaster`` switches global -> approach -> tightening from the true errors
(stand-off reached, then the bolt head), while the three *learned* checkpoints drive the arm in
``plmr/Master-v0`` under the chosen interface (``bolt``: spin tightening, sub-goal periods, A26, A30).
Episode i is reset with seed ``--seed`` + i (default 1,000,000, the validation episodes of
``plmr policies ship``), so a candidate sub-policy can be chosen on where the hierarchy takes it, never on the
held-out (3,000,000) or Table 2 (2,000,000) episodes. Prints the success, collision, physics-fault and time-out rates,
and each failure by the sub-policy that was acting when it happened (``failures``, e.g. ``collision@tighten``).

    python experiments/oracle_master.py GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES [--damper FD-5 --difficulty low]
"""
from __future__ import annotations

import argparse
import json
from collections import Counter

SEED0 = 1_000_000
MAX_DECISIONS = 100  #: the 100 s episode cap, at one decision a second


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
    from agents.evaluate import run_episode
    from agents.trainer import EnvFactory
    from sim2d.envs import SUB_POLICIES
    from sim2d.interface import interface_kwargs
    from sim2d.scripted import ScriptedMaster

    subs = {"global": getattr(args, "global"), "approach": args.approach, "tighten": args.tighten}
    env = EnvFactory(policy="master", damper=args.damper, difficulty=args.difficulty, sub_policies=subs,
                     env_kwargs=interface_kwargs("master", args.interface))()
    master = LastOption(ScriptedMaster(env))
    outcomes = Counter()
    for i in range(args.episodes):
        row = run_episode(master, env, args.seed + i, max_steps=MAX_DECISIONS)
        outcome = next((k for k in ("success", "collision", "physics_fault") if row[k]), "timeout")
        outcomes[outcome, SUB_POLICIES[master.last + 1]] += 1
    out = {f"{k}_rate": round(sum(v for (o, _), v in outcomes.items() if o == k) / args.episodes, 6)
           for k in ("success", "collision", "physics_fault", "timeout")}
    out["failures"] = {f"{o}@{stage}": v for (o, stage), v in sorted(outcomes.items()) if o != "success"}
    print(json.dumps({**vars(args), **out}))


class LastOption:
    """The oracle master, remembering the option (-1 global, 0 approach, 1 tighten) it chose last: the sub-policy
    acting when an episode ends."""

    def __init__(self, master) -> None:
        self.master, self.last = master, 0

    def predict(self, obs, deterministic: bool = True) -> int:
        self.last = int(self.master.predict(obs, deterministic))
        return self.last


if __name__ == "__main__":
    main()

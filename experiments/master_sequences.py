"""Which sub-policies the learned master runs, per episode (results/hierarchy_with_demos/sequences.txt).

The run-length-compressed sequence of active sub-policies of every episode (FD-5 low by default, episode i
reset with seed 1,000,000 + i, as the evaluations of that folder), with its outcome: S success,
C collision, T time limit. Prints the most common sequences, how many successes ran tightening, and
the failures by the sub-policy that was active when the episode ended.

    python experiments/master_sequences.py MASTER.pt GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES [--damper D --difficulty X]
"""
from __future__ import annotations

import argparse
import collections

SEED0 = 1_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name in ("master", "global", "approach", "tighten"):
        p.add_argument(name, help=f"checkpoint (agent.pt) of the {name} policy")
    p.add_argument("episodes", type=int, help="number of episodes (seeds 1,000,000 + i)")
    p.add_argument("--damper", default="FD-5", choices=("FD-5", "FDZ-5F"))
    p.add_argument("--difficulty", default="low", choices=("low", "high"))
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    import numpy as np

    from reproductions.hierarchy import HierarchicalAgent

    hier = HierarchicalAgent.load(args.master, {"global": getattr(args, "global"), "approach": args.approach,
                                                "tighten": args.tighten})
    env = hier.make_env(args.damper, args.difficulty)
    counts: collections.Counter = collections.Counter()
    successes = with_tighten = 0
    failed_in: collections.Counter = collections.Counter()  # (outcome, the sub-policy active at the end)
    for i in range(args.episodes):
        obs, info = env.reset(seed=SEED0 + i)
        seq: list[str] = []
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(int(np.asarray(hier.predict(obs, deterministic=True)).item()))
            for step in info["trace"]:
                if not seq or seq[-1] != step["policy"]:
                    seq.append(step["policy"])
            done = terminated or truncated
        outcome = "S" if info["success"] else ("C" if info["collision"] else "T")
        successes += outcome == "S"
        with_tighten += outcome == "S" and "tighten" in seq
        if outcome != "S":
            failed_in[(outcome, seq[-1] if seq else "none")] += 1
        text = ">".join(seq)
        counts[(text if len(text) <= 60 else text[:57] + "...", outcome)] += 1
    print(f"{successes} successes in {args.episodes} episodes; {with_tighten} of them ran the tightening policy")
    for (text, outcome), n in counts.most_common(8):
        print(f"{n:4d}  {outcome}  {text}")
    print("failures by the sub-policy active at the end: "
          + (", ".join(f"{o} in {policy} {n}" for (o, policy), n in sorted(failed_in.items())) or "none"))


if __name__ == "__main__":
    main()

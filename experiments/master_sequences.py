"""Which sub-policies the learned master runs, per episode (results/hierarchy_with_demos/sequences.txt).

The run-length-compressed sequence of active sub-policies of every episode (FD-5 low, episode i
reset with seed 1,000,000 + i, as the evaluations of that folder), with its outcome: S success,
C collision, T time limit. Prints the most common sequences, and how many successes ran tightening.

    python experiments/master_sequences.py MASTER.pt GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES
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
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    import numpy as np

    from reproductions.hierarchy import HierarchicalAgent

    hier = HierarchicalAgent.load(args.master, {"global": getattr(args, "global"), "approach": args.approach,
                                                "tighten": args.tighten})
    env = hier.make_env("FD-5", "low")
    counts: collections.Counter = collections.Counter()
    successes = with_tighten = 0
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
        text = ">".join(seq)
        counts[(text if len(text) <= 60 else text[:57] + "...", outcome)] += 1
    print(f"{successes} successes in {args.episodes} episodes; {with_tighten} of them ran the tightening policy")
    for (text, outcome), n in counts.most_common(8):
        print(f"{n:4d}  {outcome}  {text}")


if __name__ == "__main__":
    main()

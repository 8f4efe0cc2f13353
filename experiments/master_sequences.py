"""Which sub-policies the learned master runs, per episode (not part of the package).

    python sequences.py MASTER.pt GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES

The run-length-compressed sequence of active sub-policies of every episode (FD-5 low, episode i
reset with seed 1,000,000 + i, as the evaluations of this folder), with its outcome: S success,
C collision, T time limit. Prints the most common sequences, and how many successes ran tightening.
"""
import collections
import sys

import numpy as np

from reproductions.hierarchy import HierarchicalAgent

master, glob, approach, tighten, episodes = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
hier = HierarchicalAgent.load(master, {"global": glob, "approach": approach, "tighten": tighten})
env = hier.make_env("FD-5", "low")
counts: collections.Counter = collections.Counter()
successes = with_tighten = 0
for i in range(episodes):
    obs, info = env.reset(seed=1_000_000 + i)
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
print(f"{successes} successes in {episodes} episodes; {with_tighten} of them ran the tightening policy")
for (text, outcome), n in counts.most_common(8):
    print(f"{n:4d}  {outcome}  {text}")

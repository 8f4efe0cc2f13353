"""The shipped global policies by the target bolt head's orientation (results/subpolicies/global_by_head.csv).

The high difficulty differs from the low one in two ways (sim2d/data/difficulty.toml): the target head may face
out of the bundle ("outward", reachable only by passing the arm between two sub-conductors), and the wind reaches
Beaufort 3 with gusts. This splits each shipped global policy's held-out episodes (seed 3,000,000 + i, the
episodes of ``index.csv``'s ``heldout_success``, which no training or selection used) by the target head
(``info["head"]``), so that a success rate below a target can be traced to one of the two. Writes OUT (one row per
setting, seed and head, and a ``head = all`` row; success and collision in per cent) and prints, per setting and
head, the mean over seeds with its 95 % bootstrap CI (two-level: seeds, then episodes).

    python experiments/global_by_head.py --damper FDZ-5F --difficulty high --episodes 100
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--damper", default="FDZ-5F", choices=["FD-5", "FDZ-5F"])
    parser.add_argument("--difficulty", default="high", choices=["low", "high"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--index", type=Path, default=Path("results/policies/index.csv"))
    parser.add_argument("--out", type=Path, default=Path("results/subpolicies/global_by_head.csv"))
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of episode 0 (default: the held-out episodes, 3,000,000; 1,000,000 validates)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: allowed >= 1")

    import numpy as np

    from agents.checkpoint import load_meta, load_policy, trainer_env_factory
    from agents.evaluate import run_episode
    from agents.trainer import EnvFactory
    from reproductions.stats import bootstrap_ci
    from reproductions.subpolicies import HELDOUT_SEED, read_index, replace_rows

    entries = [r for r in read_index(args.index)
               if (r["policy"], r["damper"], r["difficulty"]) == ("global", args.damper, args.difficulty)]
    if not entries:
        print(f"no shipped global policy of {args.damper} {args.difficulty} in {args.index}", file=sys.stderr)
        return 2
    first = HELDOUT_SEED if args.seed is None else args.seed
    rows, per_head = [], {}
    for entry in entries:
        path = Path(entry["path"])
        policy = load_policy(path)
        env = EnvFactory(**trainer_env_factory(load_meta(path)))()
        outcomes: dict[str, list[tuple[bool, bool]]] = {}
        for i in range(args.episodes):
            head = env.reset(seed=first + i)[1]["head"]  # the target head is drawn at reset
            row = run_episode(policy, env, first + i)
            outcomes.setdefault(head, []).append((row["success"], row["collision"]))
        outcomes["all"] = [o for head in sorted(outcomes) for o in outcomes[head]]
        for head, got in sorted(outcomes.items()):
            arr = np.array(got, float)
            per_head.setdefault(head, []).append(arr[:, 0])
            rows.append({"policy": "global", "damper": args.damper, "difficulty": args.difficulty,
                         "seed": entry["seed"], "episode_seed": first, "head": head, "episodes": len(got),
                         "success": round(100 * float(arr[:, 0].mean()), 1),
                         "collision": round(100 * float(arr[:, 1].mean()), 1), "path": entry["path"]})
    for head, values in sorted(per_head.items()):
        lo, hi = bootstrap_ci(values)
        seeds = " / ".join(f"{100 * v.mean():.0f}" for v in values)
        print(f"global {args.damper} {args.difficulty} {head}: {100 * np.mean([v.mean() for v in values]):.1f} % "
              f"[{100 * lo:.1f}, {100 * hi:.1f}] (seeds {seeds} %, {sum(v.size for v in values)} episodes)")
    setting = (args.damper, args.difficulty, str(first))  # the rows of other settings and episode seeds stay
    replace_rows(args.out, rows, lambda r: (r["damper"], r["difficulty"], r.get("episode_seed")) == setting)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

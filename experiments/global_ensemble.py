"""A shipped ensemble against its own members (A35): each member's actor alone and the members' mean action, on
the same held-out episodes (seed 3,000,000, which no training or selection used).

For every shipped ensemble of a policy and setting (results/policies/index.csv, actor ``ensemble``), the members
are read from the ensemble checkpoint itself, so nothing outside the repository is needed. Writes OUT (CSV, one
row per ensemble and member, ``member = mean`` for the ensemble) and prints the ensemble's gain over the mean of
its members (percentage points) with its 95 % bootstrap CI over the ensembles.

    python experiments/global_ensemble.py --damper FD-5 --difficulty low --episodes 100
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--policy", default="global", choices=["global", "approach", "tighten"])
    parser.add_argument("--damper", default="FD-5", choices=["FD-5", "FDZ-5F"])
    parser.add_argument("--difficulty", default="low", choices=["low", "high"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--index", type=Path, default=Path("results/policies/index.csv"))
    parser.add_argument("--out", type=Path, default=Path("results/subpolicies/global_ensemble.csv"))
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: allowed >= 1")

    import numpy as np

    from agents.checkpoint import load_meta, load_policy, trainer_env_factory
    from agents.evaluate import evaluate_policy
    from agents.trainer import EnvFactory
    from reproductions.stats import bootstrap_ci
    from reproductions.subpolicies import HELDOUT_SEED, read_index, replace_rows, start_kwargs

    index = read_index(args.index)
    entries = [r for r in index if (r["policy"], r["damper"], r["difficulty"], r["actor"]) ==
               (args.policy, args.damper, args.difficulty, "ensemble")]
    if not entries:
        print(f"no shipped {args.policy} ensemble of {args.damper} {args.difficulty} in {args.index}", file=sys.stderr)
        return 2
    rows, gains = [], []
    for entry in entries:
        path = Path(entry["path"])
        ensemble = load_policy(path)
        start = start_kwargs(entry, index, Path("."))
        extra = start.get("handover", start.get("free", {}))  # where its lead really hands over (A29), if local
        factory = EnvFactory(**trainer_env_factory(load_meta(path))).with_kwargs(extra)
        results = {"mean": evaluate_policy(ensemble, factory, args.episodes, HELDOUT_SEED)}
        for seed, member in zip(ensemble.member_seeds, ensemble.members):
            results[str(seed)] = evaluate_policy(member, factory, args.episodes, HELDOUT_SEED)
        for name, res in results.items():
            rows.append({"policy": args.policy, "damper": args.damper, "difficulty": args.difficulty,
                         "ensemble_seed": entry["seed"], "member": name, "episodes": args.episodes,
                         "success": 100 * res["success_rate"], "collision": 100 * res["collision_rate"],
                         "path": entry["path"]})
        won = np.array([r["success"] for r in results["mean"]["rows"]], float)
        alone = np.mean([[r["success"] for r in res["rows"]] for name, res in results.items() if name != "mean"], 0)
        gains.append(100 * (won - alone))
        print(f"{args.policy} {args.damper} {args.difficulty} ensemble s{entry['seed']}: "
              + ", ".join(f"{name} {100 * res['success_rate']:.0f} %" for name, res in results.items()))
    lo, hi = bootstrap_ci(gains)
    mean = float(np.mean([g.mean() for g in gains]))
    setting = (args.policy, args.damper, args.difficulty)  # the other settings' rows of an earlier run stay
    replace_rows(args.out, rows, lambda r: (r["policy"], r["damper"], r["difficulty"]) == setting)
    print(f"ensemble - mean of its members: {mean:+.1f} points, 95 % CI over ensembles [{lo:+.1f}, {hi:+.1f}] "
          f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

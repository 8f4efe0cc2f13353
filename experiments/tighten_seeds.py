"""How reliably the tightening recipe learns from scratch: its runs at training seeds nobody selected on, each
run's periodic evaluations (the trainer's own, 20 episodes from seated starts) and its final actor on held-out
episodes (seed 3,000,000, which no training or selection used), from the seated starts the paper preset trains
and evaluates it on (``recipes/tighten.toml`` with ``env_kwargs.start = "seated"``).

Each RUN is a finished training folder (``config.json``, ``eval.csv``, ``agent.pt``, ``summary.json``), e.g. ``runs/t25/s12`` of

    plmr train --config TIGHTEN_SEATED.toml --seeds 12,13,14,15,16 --out runs/t25

or a paper-preset run of ``plmr reproduce table2 --preset paper --first-seed 10`` from its cache. Writes OUT
(CSV, one row per run: seed, steps, the periodic success at each of --at, the held-out success and collision)
and prints how many runs reach --target held-out success.

    python experiments/tighten_seeds.py runs/t25/s12 runs/t25/s13 --at 50000,80000 --out tighten_seeds.csv
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path


def periodic_success(run: Path, at: list[int]) -> dict[str, str]:
    """The trainer's periodic evaluation success (%) at each env step of ``at`` ('' where it did not evaluate)."""
    with open(run / "eval.csv", newline="") as fh:
        by_step = {int(r["env_steps"]): 100 * float(r["success_rate"]) for r in csv.DictReader(fh)}
    return {f"periodic_success_at_{s}": f"{by_step[s]:.0f}" if s in by_step else "" for s in at}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--at", default="50000,80000", help="env steps whose periodic evaluation to report")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--target", type=float, default=90.0, help="held-out success (%%) a run must reach")
    parser.add_argument("--out", type=Path, default=Path("results/paper_preset_fd5_low/tighten_seeds.csv"))
    args = parser.parse_args(argv)
    try:
        at = [int(s) for s in args.at.split(",")]
    except ValueError:
        parser.error(f"--at {args.at!r}: allowed comma-separated env steps, e.g. 50000,80000")
    files = ("agent.pt", "eval.csv", "summary.json")  # summary.json: written when the run has finished
    missing = [str(r) for r in args.runs if not all((r / f).is_file() for f in files)]
    if missing:
        parser.error(f"not a finished training run ({', '.join(files)}): {missing[0]}")

    from agents.checkpoint import load_meta, load_policy, trainer_env_factory
    from agents.evaluate import evaluate_policy
    from agents.trainer import EnvFactory
    from reproductions.subpolicies import HELDOUT_SEED

    rows = []
    for run in args.runs:
        config = json.loads((run / "config.json").read_text())
        if config.get("policy") != "tighten":
            parser.error(f"{run}: a {config.get('policy')!r} run, allowed tightening runs only")
        path = run / "agent.pt"
        factory = EnvFactory(**trainer_env_factory(load_meta(path))).with_kwargs({"start": "seated"})
        res = evaluate_policy(load_policy(path), factory, args.episodes, HELDOUT_SEED)
        rows.append({"run": str(run), "seed": config["seed"], "steps": config["steps"], **periodic_success(run, at),
                     "heldout_episodes": args.episodes, "heldout_success": round(100 * res["success_rate"], 1),
                     "heldout_collision": round(100 * res["collision_rate"], 1)})
        print(f"seed {config['seed']} ({config['steps']} steps): held-out {rows[-1]['heldout_success']:.0f} %")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    reached = sum(r["heldout_success"] >= args.target for r in rows)
    print(f"{reached} of {len(rows)} runs reach {args.target:.0f} % held-out success -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Train the published policies of one setting and ship them into results/policies/ (the ninth session's runs).

Stage by stage, each seed's run of a stage in parallel, every finished run shipped with `plmr policies ship`
before the next stage starts, because the local recipes evaluate where the seed's shipped lead policy hands
over (A29):

1. the global policy (reproductions/recipes/global.toml: RRT-forest expert -> random forest -> cloned actor
   + DAgger -> DDPG fine-tuning, 8k steps);
2. the local approach (reproductions/recipes/approach.toml), evaluated from the shipped global's hand-overs;
3. the local tightening (reproductions/recipes/tighten.toml), from the shipped approach's hand-overs;
4. the DDQN master over those three (reproductions/recipes/master.toml) and the DQN master of Fig. 4a
   (its training curve only).

Runs go to RUNS/<policy>-<damper>-<difficulty>-s<seed>; a finished run (summary.json) is skipped and an
interrupted one resumed, so the script can be re-run after a kill.

    python experiments/train_shipped_policies.py --damper FD-5 --difficulty low --seeds 0 1 2 --jobs 2
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

SUBS = ("global", "approach", "tighten")


def _run(cmd: list[str], log: Path) -> None:
    with log.open("a") as fh:
        subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=True)


def train(policy: str, damper: str, difficulty: str, seed: int, runs: Path, extra: list[str],
          name: str | None = None) -> Path:
    out = runs / f"{name or policy}-{damper}-{difficulty}-s{seed}"
    if (out / "summary.json").is_file():
        return out
    config = Path(f"reproductions/recipes/{'master' if policy.startswith('master') else policy}.toml")
    cmd = ["plmr", "train", "--config", str(config), "--damper", damper, "--difficulty", difficulty,
           "--seed", str(seed), "--out", str(out), "-q", *extra]
    if (out / "resume.pt").is_file():
        cmd.append("--resume")
    _run(cmd, runs / f"{out.name}.log")
    return out


def ship(run: Path, policy: str, damper: str, difficulty: str, seed: int, extra: list[str] = ()) -> None:
    subprocess.run(["plmr", "policies", "ship", str(run), "--policy", policy, "--damper", damper,
                    "--difficulty", difficulty, "--seed", str(seed), *extra], check=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--damper", default="FD-5", choices=["FD-5", "FDZ-5F"])
    parser.add_argument("--difficulty", default="low", choices=["low", "high"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2, help="training runs side by side (default 2: one per core)")
    parser.add_argument("--runs", type=Path, default=Path("runs/sub"), help="training runs' folder")
    args = parser.parse_args(argv)
    args.runs.mkdir(parents=True, exist_ok=True)
    d, x = args.damper, args.difficulty
    with ThreadPoolExecutor(args.jobs) as pool:
        for p in SUBS:  # stage by stage: a local recipe leads in from the shipped policy of the stage before
            futures = {s: pool.submit(train, p, d, x, s, args.runs, []) for s in args.seeds}
            for s, fut in futures.items():
                ship(fut.result(), p, d, x, s)
        masters = {}
        for s in args.seeds:
            subs = [f"--sub-policy={p}=results/policies/{p}/{d}-{x}-s{s}.pt" for p in SUBS]
            masters[s, "ddqn"] = pool.submit(train, "master", d, x, s, args.runs, subs)
            masters[s, "dqn"] = pool.submit(train, "master", d, x, s, args.runs, [*subs, "--algo", "dqn"], "masterdqn")
        for (s, algo), fut in masters.items():
            ship(fut.result(), "master", d, x, s, [] if algo == "ddqn" else ["--curve-only"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

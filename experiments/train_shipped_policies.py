"""Train the published policies of one setting and ship them into results/policies/ (the eighth session's runs).

For each seed: the global policy (the quick preset's recipe: RRT-forest expert -> random forest -> cloned
actor -> DDPG fine-tuning, 8k steps), the local approach and the local tightening (reproductions/recipes/),
then the DDQN master over those three (reproductions/recipes/master.toml). Runs go to RUNS/<policy>-<damper>-
<difficulty>-s<seed>; a finished run (summary.json) is skipped and an interrupted one resumed, so the
script can be re-run after a kill. Each finished run is shipped with `plmr policies ship`.

    python experiments/train_shipped_policies.py --damper FD-5 --difficulty low --seeds 0 1 2 --jobs 2
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

GLOBAL_STEPS = 8000
SUBS = ("global", "approach", "tighten")


def _run(cmd: list[str], log: Path) -> None:
    with log.open("a") as fh:
        subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=True)


def _global_config(runs: Path) -> Path:
    """The quick preset's global-policy run config (imitation-initialised), written once."""
    path = runs / "global_quick.toml"
    if not path.is_file():
        from agents.run_config import TrainConfig, config_to_toml
        from reproductions.hierarchy import train_config
        from reproductions.preset import load_preset

        cfg = train_config(load_preset("quick"), "global", "FD-5", "low", 0, GLOBAL_STEPS, init="imitation")
        path.write_text(config_to_toml(TrainConfig.model_validate(cfg)))
    return path


def train(policy: str, damper: str, difficulty: str, seed: int, runs: Path, extra: list[str]) -> Path:
    out = runs / f"{policy}-{damper}-{difficulty}-s{seed}"
    if (out / "summary.json").is_file():
        return out
    config = _global_config(runs) if policy == "global" else Path(f"reproductions/recipes/{policy}.toml")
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
        futures = {(p, s): pool.submit(train, p, d, x, s, args.runs, []) for s in args.seeds for p in SUBS}
        for (p, s), fut in futures.items():
            ship(fut.result(), p, d, x, s)
        masters = {}
        for s in args.seeds:
            subs = [f"--sub-policy={p}=results/policies/{p}/{d}-{x}-s{s}.pt" for p in SUBS]
            masters[s] = pool.submit(train, "master", d, x, s, args.runs, subs)
        for s, fut in masters.items():
            ship(fut.result(), "master", d, x, s)
    return 0


if __name__ == "__main__":
    sys.exit(main())

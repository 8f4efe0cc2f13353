"""The shipped global policies against the clones they were fine-tuned from (issue: "the fine-tuned policy
must end above its clone, with a 95 % CI over seeds").

For every shipped global policy of a setting (results/policies/index.csv), the cloned actor its training
run started from (eq. 5 + DAgger, Sect. 2.2.3) is read from the imitation expert's cache (the run records
its path as ``extra.imitation.bc_checkpoint``; ``$PLMR_CACHE_DIR``, git-ignored: a fresh machine must
rebuild it by re-running the training, e.g. ``plmr train --config RECIPE --seed S --steps 1``, which clones
and caches, and fine-tunes one step), put into a copy of the shipped checkpoint, and both are evaluated
on the same held-out episodes (seed 3,000,000). An ensemble (A35) is compared with the ensemble of its
members' clones (``actor = ensemble`` rows; the older ``single`` rows are the single actors shipped before
the ensembles, at the paths they had then). Writes OUT (CSV, one row per seed) and prints the mean
difference (fine-tuned - clone, percentage points) with its 95 % bootstrap CI over seeds.

    python experiments/global_clone_vs_finetuned.py --damper FD-5 --difficulty low --episodes 100
"""
from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path


def find_clone(payload: dict, damper: str, difficulty: str, seed: int) -> Path | None:
    """The cached cloned actor a global training run started from: the path the run recorded, or (a run that
    loaded it from the cache records none) the cache entry of the same setting, seed and imitation config."""
    import json

    from agents.expert.dataset import default_cache_dir

    extra = payload.get("extra") or {}
    recorded = (extra.get("imitation") or {}).get("bc_checkpoint")
    if recorded:
        return Path(recorded)
    wanted = (extra.get("train_config") or {}).get("imitation") or {}
    for meta_path in sorted((default_cache_dir() / "expert").glob("bc-*.json")):
        meta = json.loads(meta_path.read_text())
        same = all(meta["config"].get(k) == v for k, v in wanted.items() if k in meta["config"])
        if (meta.get("damper"), meta.get("difficulty"), meta.get("seeds")) == (damper, difficulty, [seed]) and same:
            return meta_path.with_suffix(".pt")
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--damper", default="FD-5", choices=["FD-5", "FDZ-5F"])
    parser.add_argument("--difficulty", default="low", choices=["low", "high"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--index", type=Path, default=Path("results/policies/index.csv"))
    parser.add_argument("--out", type=Path, default=Path("results/subpolicies/global_clone_vs_finetuned.csv"))
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: allowed >= 1")

    import numpy as np
    import torch

    from agents.checkpoint import _read_payload, write_payload
    from reproductions.stats import bootstrap_ci
    from reproductions.subpolicies import HELDOUT_SEED, evaluate_file, read_index, replace_rows

    rows = []
    entries = [r for r in read_index(args.index)
               if (r["policy"], r["damper"], r["difficulty"]) == ("global", args.damper, args.difficulty)]
    if not entries:
        print(f"no shipped global policy of {args.damper} {args.difficulty} in {args.index}", file=sys.stderr)
        return 2
    def clone_actor(bc_path: Path) -> dict:
        return torch.load(bc_path, map_location="cpu", weights_only=False)["actor"]

    with tempfile.TemporaryDirectory() as tmp:
        for entry in entries:
            payload = _read_payload(Path(entry["path"]))
            ensemble = payload["algo"] == "ensemble"
            members = ([({"extra": e}, int(s)) for e, s in zip(payload["extra"]["member_extra"],
                                                                payload["extra"]["member_seeds"])]
                       if ensemble else [(payload, int(entry["seed"]))])
            bc_paths = [find_clone(m, args.damper, args.difficulty, s) or Path("(none)") for m, s in members]
            missing = [f"{s}: {str(b)!r}" for (_, s), b in zip(members, bc_paths) if not b.is_file()]
            if missing:
                print(f"seed {entry['seed']}: clones not in the cache (re-run their training): {', '.join(missing)}",
                      file=sys.stderr)
                return 2
            clone = {k: copy.deepcopy(v) for k, v in payload.items()}
            if ensemble:
                clone["state"] = {"members": [{"actor": clone_actor(b), "n_updates": 0} for b in bc_paths]}
            else:
                clone["state"] = {"actor": clone_actor(bc_paths[0]), "n_updates": 0}
            clone_path = write_payload(Path(tmp) / f"clone-{entry['seed']}.pt", clone)
            result = {name: evaluate_file(path, args.episodes, HELDOUT_SEED)
                      for name, path in (("clone", clone_path), ("fine_tuned", Path(entry["path"])))}
            rows.append({"damper": args.damper, "difficulty": args.difficulty, "seed": entry["seed"],
                         "actor": "ensemble" if ensemble else "single",
                         "episodes": args.episodes, "clone_success": 100 * result["clone"]["success_rate"],
                         "fine_tuned_success": 100 * result["fine_tuned"]["success_rate"],
                         "clone_collision": 100 * result["clone"]["collision_rate"],
                         "fine_tuned_collision": 100 * result["fine_tuned"]["collision_rate"],
                         "path": entry["path"], "clone_from": ";".join(map(str, bc_paths)),
                         "_diff": 100 * (np.array([r["success"] for r in result["fine_tuned"]["rows"]], float)
                                         - np.array([r["success"] for r in result["clone"]["rows"]], float))})
    lo, hi = bootstrap_ci([r.pop("_diff") for r in rows])
    mean = float(np.mean([r["fine_tuned_success"] - r["clone_success"] for r in rows]))
    kinds = {r["actor"] for r in rows}  # the other settings' and kinds' rows of an earlier run stay
    setting = (args.damper, args.difficulty)
    replace_rows(args.out, rows, lambda r: (r["damper"], r["difficulty"]) == setting
                 and r.get("actor", "single") in kinds,
                 order=lambda r: (r["damper"], r["difficulty"] != "low", r.get("actor", "single"), int(r["seed"])))
    for r in rows:
        print(f"seed {r['seed']}: clone {r['clone_success']:.0f} %, fine-tuned {r['fine_tuned_success']:.0f} %")
    print(f"fine-tuned - clone: {mean:+.1f} points, 95 % CI over seeds [{lo:+.1f}, {hi:+.1f}] -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Wider planner margins for the global expert: does a clone track an expert path with more clearance
without colliding? (An A/B of the expert's D, cloned the same way, no DAgger, no DDPG.)

The shipped global policies fail by collision (FD-5 low: 13-23 % of held-out episodes, mostly with the
damper's clamp, conductor and bolt near the stand-off point), while the planner expert they clone completes
100 %. The planner keeps its paths only 1.5-2 cm clear (``node_margin`` 0.02, ``edge_margin`` 0.015 m),
about the clone's tracking error. Here the margins (node, edge, recheck) are scaled by ``--scale``; D is
collected as the recipe's (800 episodes, DART noise 0.2, proximity features), and cloned by eq. 5 plus 3
mode-seeking refits (``experiments/global_proximity/proximity.py``'s ``clone``) for each seed, evaluated on
100 validation episodes (seeds 1,000,000 + i; the held-out 3,000,000 are not used).

    python experiments/global_margins/margins.py --scale 1 2 --seeds 0 1 2 --out results/expert/margins/ab.csv
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "global_proximity"))


def scaled_planner(scale: float):
    from agents.imitation_config import PlannerConfig
    from reproductions.recipes import load_recipe

    # the recipe's planner, as its D, with the margins scaled outright (no wide_margins fall-back)
    return PlannerConfig(**load_recipe("global")["imitation"]["planner"]).margins_scaled(scale)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--damper", default="FD-5")
    p.add_argument("--difficulty", default="low")
    p.add_argument("--scale", type=float, nargs="+", default=[1.0, 2.0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--dataset-episodes", type=int, default=800)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=1_000_000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    import torch

    import sim2d
    from agents.expert.dataset import collect_dataset
    from proximity import clone, evaluate

    torch.set_num_threads(1)
    space = sim2d.make_env("global", damper=a.damper, difficulty=a.difficulty).action_space
    rows = []
    for scale in a.scale:
        t0 = time.time()
        ds = collect_dataset(a.damper, a.difficulty, a.dataset_episodes, 0, planner=scaled_planner(scale),
                             action_noise=0.2, proximity=True, workers=a.workers)
        assert ds.obs.shape[1] == 34, ds.obs.shape  # Table 1 (25) + A32 features (9), as proximity.py clones
        built = time.time() - t0
        train, _ = ds.split(0.2, 0)
        for seed in a.seeds:
            actor = clone(ds.obs[train], ds.actions[train], space.low, space.high, seed, reweight=3)
            s, c = evaluate(actor, a.damper, a.difficulty, "prox", a.episodes, a.eval_seed)
            rows.append({"damper": a.damper, "difficulty": a.difficulty, "scale": scale, "seed": seed,
                         "dataset_samples": len(ds), "dataset_expert_success": round(ds.success_rate, 4),
                         "dataset_wall_s": round(built, 1), "success": s, "collision": c})
            print(json.dumps(rows[-1]), flush=True)
            if a.out:
                import pandas as pd

                a.out.parent.mkdir(parents=True, exist_ok=True)
                pd.DataFrame(rows[-1:]).assign(episodes=a.episodes, eval_seed=a.eval_seed).to_csv(
                    a.out, mode="a", header=not a.out.is_file(), index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())

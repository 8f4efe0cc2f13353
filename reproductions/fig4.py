"""Fig. 4: training curves (episode return vs episode), mean and spread over training seeds.

Panels (Sect. 4.1), each on the Fig. 4 setting of the preset (``[fig4] damper, difficulty``):

====  ==========================================  =========================================
a     master policy: ``ddqn`` vs ``dqn``          ``plmr/Master-v0`` over the frozen sub-policies
b     global policy: ``imitation`` vs ``ddpg``    imitation-initialised actor vs plain DDPG
c     local policies: ``approach`` vs ``tighten``  ``plmr/LocalApproach-v0`` / ``plmr/LocalTighten-v0``
====  ==========================================  =========================================

Raw per-seed CSVs ``fig4/<panel>/<method>/seed<k>.csv`` with columns ``episode,env_steps,return,seed,
success``: one row per finished training episode, copied from the training run's ``episodes.csv``.
``env_steps`` counts 10 Hz control steps; for the master each decision counts as 10 (its 1 s period).
Panel b also gets the trainer's deterministic evaluations when the global runs have them
(``[train.global_policy] eval_every, eval_episodes``): ``fig4/b/<method>/eval_seed<k>.csv`` with columns
``env_steps,return_mean,success_rate,collision_rate,seed`` (step 0 = the initial, e.g. cloned, actor).
When the imitation arm cannot run (``agents.imitation`` missing or failing), ``fig4/b/imitation/``
holds ``UNAVAILABLE.txt`` with the reason instead of CSVs, and the figure says so — nothing is faked.
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from agents.io import atomic_write_text
from reproductions import cache
from reproductions.preset import MASTER_STEP_WEIGHT

FIELDS = ("episode", "env_steps", "return", "seed", "success")
EVAL_FIELDS = ("env_steps", "return_mean", "success_rate", "collision_rate", "seed")
#: panel -> (title, [(method, plan role)])
PANELS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "a": ("(a) master policy", [("ddqn", "master-ddqn"), ("dqn", "master-dqn")]),
    "b": ("(b) global obstacle avoidance", [("imitation", "global-imitation"), ("ddpg", "global-plain")]),
    "c": ("(c) local approach and tightening", [("approach", "approach"), ("tighten", "tighten")]),
}
UNAVAILABLE = "UNAVAILABLE.txt"


def convert_episodes(src: Path, dst: Path, seed: int, step_weight: int = 1) -> int:
    """Trainer ``episodes.csv`` -> the Fig. 4 format; returns the number of episodes."""
    rows = []
    with open(src, newline="") as fh:
        for r in csv.DictReader(fh):
            rows.append({"episode": int(r["episode"]), "env_steps": int(r["env_steps"]) * step_weight,
                         "return": float(r["return"]), "seed": seed, "success": int(r["success"])})
    cache.write_rows(dst, FIELDS, rows)
    return len(rows)


def convert_evals(src: Path, dst: Path, seed: int) -> int:
    """Trainer ``eval.csv`` -> ``eval_seed<k>.csv`` of panel b; returns the number of evaluations (0: none)."""
    if not src.is_file():
        return 0
    with open(src, newline="") as fh:
        rows = [{"env_steps": int(r["env_steps"]), "return_mean": float(r["return_mean"]),
                 "success_rate": float(r["success_rate"]), "collision_rate": float(r["collision_rate"]), "seed": seed}
                for r in csv.DictReader(fh)]
    if rows:
        cache.write_rows(dst, EVAL_FIELDS, rows)
    return len(rows)


def write_fig4(out_dir: Path, runs: dict[str, Any], seeds: range, setting: tuple[str, str],
               unavailable: dict[str, str]) -> dict[str, Any]:
    """Copy every arm's training episodes into ``out_dir``; ``runs`` maps plan run ids to PolicyRun.

    ``unavailable`` maps a method (``imitation``) to the reason it did not run.
    """
    damper, diff = setting
    written: dict[str, Any] = {}
    for panel, (_, methods) in PANELS.items():
        for method, role in methods:
            folder = out_dir / panel / method
            if folder.exists():
                for old in folder.glob("*"):
                    old.unlink()
            if method in unavailable:
                atomic_write_text(folder / UNAVAILABLE, f"{method} arm of Fig. 4{panel} not run: {unavailable[method]}\n")
                written[f"{panel}/{method}"] = "unavailable"
                continue
            n = []
            for seed in seeds:
                run = runs[f"{role}/{damper}/{diff}/s{seed}"]
                weight = MASTER_STEP_WEIGHT if run.policy == "master" else 1
                n.append(convert_episodes(run.folder / "episodes.csv", folder / f"seed{seed}.csv", seed, weight))
                if panel == "b":
                    convert_evals(run.folder / "eval.csv", folder / f"eval_seed{seed}.csv", seed)
            written[f"{panel}/{method}"] = n
    return written


def read_curves(fig4_dir: Path) -> dict[str, dict[str, Any]]:
    """``{panel: {method: [per-seed dict of lists] | "unavailable: reason"}}`` from the CSVs alone."""
    out: dict[str, dict[str, Any]] = {}
    for panel, (_, methods) in PANELS.items():
        out[panel] = {}
        for method, _ in methods:
            folder = fig4_dir / panel / method
            if (folder / UNAVAILABLE).is_file():
                out[panel][method] = "unavailable: " + (folder / UNAVAILABLE).read_text().strip()
                continue
            out[panel][method] = _read_seed_csvs(folder, "seed", FIELDS)
    return out


def _read_seed_csvs(folder: Path, prefix: str, fields: tuple[str, ...]) -> list[dict[str, list[float]]]:
    """``folder/<prefix><k>.csv`` in seed order, each as ``{field: [floats]}``."""
    seeds = []
    for f in sorted(folder.glob(f"{prefix}*.csv"), key=lambda p: int(p.stem[len(prefix):])):
        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        seeds.append({k: [float(r[k]) for r in rows] for k in fields})
    return seeds


def read_evals(fig4_dir: Path) -> dict[str, list[dict[str, list[float]]]]:
    """Panel b's evaluation curves ``{method: [per-seed dict of lists]}`` (methods without them are left out)."""
    out: dict[str, list[dict[str, list[float]]]] = {}
    for method, _ in PANELS["b"][1]:
        seeds = _read_seed_csvs(fig4_dir / "b" / method, "eval_seed", EVAL_FIELDS)
        if seeds:
            out[method] = seeds
    return out

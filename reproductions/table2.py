"""Table 2: hierarchical vs single-policy architecture, FD-5 / FDZ-5F x low / high (Sect. 4.3).

For every setting and training seed, the trained hierarchy (DDQN master over its three frozen
sub-policies, on ``plmr/Master-v0``) and the single-policy baseline (``plmr/FullTask-v0``) are
evaluated deterministically on the *same* seeded episodes (episode i reset with ``eval_seed + i``).
Metrics (as in the paper): success rate, collision rate, end-tool path length (m) and completion
time (s) — the last two over successful episodes only. Reported: mean ± std over training seeds of
the per-seed values, and a 95% two-level bootstrap CI (:func:`reproductions.stats.bootstrap_ci`).
An optional scripted reference row (``sim2d.scripted.ScriptedMaster``, not learned) shows what the
task allows.

Files (under ``<out>/table2/``): ``episodes.csv`` (every evaluated episode), ``per_seed.csv``,
``table2.csv`` (ours), ``table2.md`` (ours and the paper's side by side), ``table2.png``/``.svg``
(drawn from the two CSVs by :func:`reproductions.plots.plot_table2`), ``manifest.json``.
"""
from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from reproductions import cache, stats
from reproductions.hierarchy import SUB_POLICIES, max_steps_for

ARCHITECTURES = ("hierarchical", "oracle master", "single-policy", "scripted reference")
ARCH_KIND = {"hierarchical": "hierarchical", "oracle master": "oracle", "single-policy": "single",
             "scripted reference": "scripted"}
EPISODE_FIELDS = ("damper", "difficulty", "architecture", "training_seed", "episode", "seed", "return", "length",
                  "success", "collision", "physics_fault", "tool_path_length", "time_s", "terminated")
PER_SEED_FIELDS = ("damper", "difficulty", "architecture", "training_seed", "episodes", "success_pct",
                   "collision_pct", "path_length", "completion_time_s", "n_success")
METRICS = ("success_pct", "collision_pct", "path_length", "completion_time_s")
TABLE_FIELDS = ("damper", "difficulty", "architecture", "n_seeds", "episodes_per_seed",
                *[f"{m}_{s}" for m in METRICS for s in ("mean", "std", "ci_low", "ci_high")], "n_success_total")


# --------------------------------------------------------------------------------------------------
# Evaluation jobs (run in worker processes; results cached as per-episode CSVs)
# --------------------------------------------------------------------------------------------------
def eval_spec(kind: str, damper: str, difficulty: str, episodes: int, eval_seed: int, max_time_s: float,
              policy_keys: dict[str, str], interface: str = "paper") -> dict[str, Any]:
    spec = {"kind": kind, "damper": damper, "difficulty": difficulty, "episodes": episodes,
            "eval_seed": eval_seed, "max_time_s": max_time_s, "policies": dict(sorted(policy_keys.items()))}
    if kind == "scripted" and interface != "paper":
        spec["interface"] = interface
    return spec


def eval_job(kind: str, damper: str, difficulty: str, episodes: int, eval_seed: int, max_time_s: float,
             paths: dict[str, str], out_csv: str, interface: str = "paper") -> dict[str, Any]:
    """Evaluate one trained architecture (or the scripted reference) into ``out_csv`` unless it exists.

    A trained architecture runs in the env it was trained on (its checkpoint's env keyword arguments, so
    its interface, :mod:`sim2d.interface`); the scripted reference in ``interface``'s master env."""
    from agents.evaluate import EVAL_ROW_FIELDS, evaluate_policy, run_episode, summarize

    out = Path(out_csv)
    t0, c0 = time.perf_counter(), time.process_time()
    cached = out.is_file()
    if not cached:
        import torch

        torch.set_num_threads(1)
        max_steps = max_steps_for(kind, max_time_s)
        if kind == "scripted":
            import sim2d
            from sim2d.interface import interface_kwargs
            from sim2d.scripted import ScriptedMaster

            env = sim2d.make_env("master", damper=damper, difficulty=difficulty, **interface_kwargs("master", interface))
            policy = ScriptedMaster(env)
            rows = []
            try:
                for i in range(episodes):
                    rows.append({"episode": i, **run_episode(policy, env, eval_seed + i, max_steps=max_steps)})
            finally:
                env.close()
        else:
            from agents.checkpoint import load_policy
            from agents.trainer import EnvFactory

            if kind in ("hierarchical", "oracle"):
                subs = {n: paths[n] for n in SUB_POLICIES}
                policy = load_policy(paths["master"], expect_policy="master")
                factory = EnvFactory(policy="master", damper=damper, difficulty=difficulty,
                                     env_kwargs=policy.trained_env_kwargs, sub_policies=subs)
                if kind == "oracle":  # the same learned sub-policies, switched by their true sub-goals
                    from sim2d.scripted import ScriptedMaster

                    env = factory()
                    policy, rows = ScriptedMaster(env), []
                    try:
                        for i in range(episodes):
                            rows.append({"episode": i, **run_episode(policy, env, eval_seed + i, max_steps=max_steps)})
                    finally:
                        env.close()
            elif kind == "single":
                policy = load_policy(paths["single"], expect_policy="single")
                factory = EnvFactory(policy="single", damper=damper, difficulty=difficulty,
                                     env_kwargs=policy.trained_env_kwargs)
            else:
                raise ValueError(f"unknown evaluation kind {kind!r}: allowed hierarchical, oracle, single, scripted")
            if kind != "oracle":
                rows = evaluate_policy(policy, factory, episodes, eval_seed, max_steps=max_steps)["rows"]
        cache.write_rows(out, EVAL_ROW_FIELDS, rows)
    rows = read_episode_rows(out)
    summary = summarize(rows)
    return {"path": str(out), "cached": cached, "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0, "episodes": len(rows),
            "decisions_or_steps": int(sum(r["length"] for r in rows)),
            "success_rate": summary["success_rate"], "collision_rate": summary["collision_rate"]}


def _num(v: str) -> float:
    return math.nan if v in ("", "nan", "None") else float(v)


FLAG_FIELDS = ("success", "collision", "physics_fault", "terminated")  #: the per-episode booleans of EVAL_ROW_FIELDS


def read_episode_rows(path: str | Path) -> list[dict[str, Any]]:
    """Per-episode rows written by :func:`eval_job` (typed)."""
    with open(path, newline="") as fh:
        out = []
        for r in csv.DictReader(fh):
            out.append({"episode": int(r["episode"]), "seed": int(r["seed"]), "return": _num(r["return"]),
                        "length": int(r["length"]), **{k: _true(r[k]) for k in FLAG_FIELDS},
                        "tool_path_length": _num(r["tool_path_length"]), "time_s": _num(r["time_s"])})
        return out


# --------------------------------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------------------------------
def per_seed_rows(episodes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in episodes:
        groups.setdefault((r["damper"], r["difficulty"], r["architecture"], int(r["training_seed"])), []).append(r)
    out = []
    for (damper, diff, arch, seed), rows in sorted(groups.items(), key=lambda kv: _order(kv[0])):
        ok = [r for r in rows if _true(r["success"])]
        out.append({
            "damper": damper, "difficulty": diff, "architecture": arch, "training_seed": seed, "episodes": len(rows),
            "success_pct": 100.0 * len(ok) / len(rows),
            "collision_pct": 100.0 * sum(_true(r["collision"]) for r in rows) / len(rows),
            "path_length": float(np.mean([float(r["tool_path_length"]) for r in ok])) if ok else math.nan,
            "completion_time_s": float(np.mean([float(r["time_s"]) for r in ok])) if ok else math.nan,
            "n_success": len(ok),
        })
    return out


def _true(v: Any) -> bool:
    return v in (True, 1, "1", "True", "true")


def _order(key: tuple) -> tuple:
    """Sort key of (damper, difficulty, architecture, ...): low before high, table's architecture order."""
    damper, diff, arch, *rest = key
    order_d = {"low": 0, "high": 1}
    order_a = {a: i for i, a in enumerate(ARCHITECTURES)}
    return (damper, order_d.get(diff, 9), order_a.get(arch, 9), *rest)


def table_rows(episodes: list[dict[str, Any]], n_boot: int = 2000) -> list[dict[str, Any]]:
    """Table 2 rows: per (damper, difficulty, architecture) mean/std over seeds and bootstrap CIs."""
    seeds = per_seed_rows(episodes)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in episodes:
        groups.setdefault((r["damper"], r["difficulty"], r["architecture"]), []).append(r)
    out = []
    for (damper, diff, arch), rows in sorted(groups.items(), key=lambda kv: _order(kv[0])):
        mine = [s for s in seeds if (s["damper"], s["difficulty"], s["architecture"]) == (damper, diff, arch)]
        by_seed: dict[int, list[dict[str, Any]]] = {}
        for r in rows:
            by_seed.setdefault(int(r["training_seed"]), []).append(r)
        succ = [np.array([_true(r["success"]) for r in v], dtype=float) for _, v in sorted(by_seed.items())]
        coll = [np.array([_true(r["collision"]) for r in v], dtype=float) for _, v in sorted(by_seed.items())]
        path = [np.array([float(r["tool_path_length"]) for r in v]) for _, v in sorted(by_seed.items())]
        tim = [np.array([float(r["time_s"]) for r in v]) for _, v in sorted(by_seed.items())]
        masks = [s.astype(bool) for s in succ]
        row: dict[str, Any] = {"damper": damper, "difficulty": diff, "architecture": arch, "n_seeds": len(mine),
                               "episodes_per_seed": int(min(s["episodes"] for s in mine)),
                               "n_success_total": int(sum(s["n_success"] for s in mine))}
        boot_seed = 12345  # fixed: the CIs are reproducible
        for metric, vals, mask, scale in (("success_pct", succ, None, 100.0), ("collision_pct", coll, None, 100.0),
                                          ("path_length", path, masks, 1.0), ("completion_time_s", tim, masks, 1.0)):
            m, s = stats.mean_std([x[metric] for x in mine])
            lo, hi = stats.bootstrap_ci(vals, mask, n=n_boot, seed=boot_seed)
            row.update({f"{metric}_mean": m, f"{metric}_std": s, f"{metric}_ci_low": lo * scale,
                        f"{metric}_ci_high": hi * scale})
        out.append(row)
    return out


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_tables(out_dir: Path, episodes: list[dict[str, Any]], n_boot: int) -> dict[str, Path]:
    """episodes.csv, per_seed.csv, table2.csv and table2.md into ``out_dir``."""
    from reproductions import paper_values

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "episodes": cache.write_rows(out_dir / "episodes.csv", EPISODE_FIELDS, episodes),
        "per_seed": cache.write_rows(out_dir / "per_seed.csv", PER_SEED_FIELDS, per_seed_rows(episodes)),
    }
    rows = table_rows(episodes, n_boot)
    paths["table"] = cache.write_rows(out_dir / "table2.csv", TABLE_FIELDS, rows)
    from agents.io import atomic_write_text

    paths["md"] = atomic_write_text(out_dir / "table2.md", markdown(rows, paper_values.load_table2()))
    return paths


def _fmt(v: Any, pct: bool, digits: int = 1) -> str:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return "n/a"
    if math.isnan(x):
        return "n/a"
    return f"{x:.{digits}f}%" if pct else f"{x:.{digits if digits else 0}f}"


def _cell(row: dict[str, Any], metric: str, pct: bool, digits: int) -> str:
    m, s = row.get(f"{metric}_mean"), row.get(f"{metric}_std")
    lo, hi = row.get(f"{metric}_ci_low"), row.get(f"{metric}_ci_high")
    text = f"{_fmt(m, pct, digits)} ± {_fmt(s, pct, digits)}"
    if _fmt(lo, pct, digits) != "n/a":
        text += f" [{_fmt(lo, pct, digits)}, {_fmt(hi, pct, digits)}]"
    return text if _fmt(m, pct, digits) != "n/a" else "n/a"


def _paper_cell(row: dict[str, Any] | None, metric: str, pct: bool, digits: int) -> str:
    if row is None:
        return "—"
    return f"{_fmt(row[f'{metric}_mean'], pct, digits)} ± {_fmt(row[f'{metric}_std'], pct, digits)}"


def markdown(rows: list[dict[str, Any]], paper: list[dict[str, Any]]) -> str:
    """Ours and the paper's Table 2 side by side (the paper's labelled "paper (reference)")."""
    pmap = {(p["damper"], p["difficulty"], p["architecture"]): p for p in paper}
    paper_metric = {"success_pct": "success_pct", "collision_pct": "collision_pct",
                    "path_length": "path_length", "completion_time_s": "completion_time_s"}
    head = ("| Damper | Difficulty | Architecture | Seeds × episodes | Success rate (ours) | Success rate "
            "(paper (reference)) | Collision rate (ours) | Collision rate (paper (reference)) | Path length m "
            "(ours) | Path length (paper (reference)) | Completion time s (ours) | Completion time s "
            "(paper (reference)) |")
    lines = [
        "# Table 2 — hierarchical vs single-policy architecture",
        "",
        "Ours: mean ± std over training seeds of the per-seed value, [95% two-level bootstrap CI]; path length "
        "and completion time over successful episodes only (n/a: no success). Paper (reference): the values "
        "printed in Zheng & Wu (2021), Table 2 — a different (MATLAB, 3-D) model, shown for comparison only.",
        "",
        head,
        "|" + "---|" * 12,
    ]
    for r in rows:
        p = pmap.get((r["damper"], r["difficulty"], r["architecture"]))
        cells = [r["damper"], r["difficulty"], r["architecture"], f"{r['n_seeds']} × {r['episodes_per_seed']}"]
        for metric, pct, digits in (("success_pct", True, 1), ("collision_pct", True, 1), ("path_length", False, 2),
                                    ("completion_time_s", False, 1)):
            cells.append(_cell(r, metric, pct, digits))
            cells.append(_paper_cell(p, paper_metric[metric], pct, digits))
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    lines.append("")
    return "\n".join(lines)

"""``plmr policies recheck``: every shipped policy on fresh episodes, against the success it publishes.

A published success rate is one draw: ``index.csv``'s ``heldout_success`` of an operation policy (100 episodes
from seed 3,000,000, from where its lead really hands over when measured, :func:`headline_start`) and Table 2's
per-seed hierarchical success of a master (``results/table2/per_seed.csv``, episodes from seed 2,000,000). This
evaluates each again on episodes that no training, actor choice (1,000,000), Table 2 or held-out run uses
(default seed 5,000,000), from the same starts, and tests the two proportions for equality (pooled two-proportion
z-test). ``within_sampling_error`` is ``|z| <= 1.96``, so about one row in twenty falls outside by chance alone; a
policy that falls far outside (or many that do) was tuned on its published episodes or broken by a change of the
env. A master is rechecked on every Table 2 setting it serves (:func:`reproductions.shipped.rows_for`: FDZ-5F
high's masters also give the FDZ-5F low row).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

RECHECK_SEED = 5_000_000  #: episodes nobody tuned on (issues #15, #16)
#: seeds of the episodes that choose actors (1M), make Table 2 (2M) and the held-out numbers (3M)
USED_SEEDS = (1_000_000, 2_000_000, 3_000_000)
USED_SPAN = 100_000  #: episodes reserved after each used seed
#: the columns of Table 2's per_seed.csv that the recheck reads
TABLE2_COLUMNS = ("damper", "difficulty", "architecture", "training_seed", "episodes", "success_pct")
FIELDS = ("policy", "damper", "difficulty", "seed", "start", "published_in", "published_episodes",
          "published_success", "episode_seed", "episodes", "success", "difference", "z", "within_sampling_error",
          "path")


def overlaps_used(seed: int, episodes: int) -> int | None:
    """The used seed whose reserved episodes ``seed .. seed + episodes - 1`` overlap, or None."""
    for used in USED_SEEDS:
        if seed < used + USED_SPAN and used < seed + episodes:
            return used
    return None


def two_proportion_z(p1: float, n1: int, p2: float, n2: int) -> float:
    """z of the pooled two-proportion test of rates ``p1``, ``p2`` (per cent) over ``n1``, ``n2`` episodes (0 when
    both rates are 0 or 100 %, i.e. no variance)."""
    pooled = (p1 * n1 + p2 * n2) / (100.0 * (n1 + n2))
    var = pooled * (1.0 - pooled) * (1.0 / n1 + 1.0 / n2)
    return 0.0 if var <= 0.0 else (p2 - p1) / 100.0 / math.sqrt(var)


def headline_start(entry: dict[str, Any], shipped: Iterable[dict[str, Any]], repo_root: Path) -> tuple[str, dict]:
    """The start ``index.csv`` publishes a policy's success from (as
    :func:`reproductions.subpolicies.headline_rows` picks it): the lead's real hand-overs where there is a lead,
    else the hand-over region; the global's and the single policy's own free starts."""
    from reproductions.subpolicies import START_COLUMNS, start_kwargs

    starts = start_kwargs(entry, shipped, repo_root)
    name = max(starts, key=START_COLUMNS.index)
    return name, starts[name]


def recheck_rows(index: list[dict[str, str]], repo_root: Path, episodes: int, seed: int,
                 table2_per_seed: list[dict[str, str]], policies: Iterable[str] = (),
                 progress: Callable[[str], None] = lambda s: None) -> list[dict[str, Any]]:
    """One row per operation policy of ``index`` (rows of ``index.csv``) with a published held-out success, and one
    per Table 2 hierarchical row (``table2_per_seed``) that a master of ``index`` serves; only ``policies`` if
    given (the local policies' leads are still found in the whole ``index``)."""
    from reproductions.shipped import rows_for
    from reproductions.subpolicies import evaluate_file

    wanted = set(policies)
    rows = []

    def add(entry: dict[str, str], start: str, published_in: str, n0: int, p0: float, result: dict[str, Any],
            difficulty: str) -> None:
        p = 100.0 * result["success_rate"]
        z = two_proportion_z(p0, n0, p, episodes)
        rows.append({"policy": entry["policy"], "damper": entry["damper"], "difficulty": difficulty,
                     "seed": entry["seed"], "start": start, "published_in": published_in, "published_episodes": n0,
                     "published_success": p0, "episode_seed": seed, "episodes": episodes, "success": p,
                     "difference": p - p0, "z": z, "within_sampling_error": abs(z) <= 1.96, "path": entry["path"]})

    for entry in index:
        published = entry["policy"] != "master" and entry.get("heldout_success")
        if not published or (wanted and entry["policy"] not in wanted):
            continue
        start, extra = headline_start(entry, index, repo_root)
        progress(f"recheck {entry['path']} from {start} starts")
        result = evaluate_file(repo_root / entry["path"], episodes, seed, **extra)
        add(entry, start, "index.csv", int(entry["heldout_episodes"]), float(entry["heldout_success"]), result,
            entry["difficulty"])
    for t2 in table2_per_seed:
        if t2["architecture"] != "hierarchical" or (wanted and "master" not in wanted):
            continue
        served = [r for r in rows_for(index, "master", t2["damper"], t2["difficulty"])
                  if str(r["seed"]) == str(t2["training_seed"])]
        for entry in served:
            progress(f"recheck {entry['path']} on {t2['damper']} {t2['difficulty']}")
            result = evaluate_file(repo_root / entry["path"], episodes, seed, difficulty=t2["difficulty"])
            add(entry, "free", "table2/per_seed.csv", int(t2["episodes"]), float(t2["success_pct"]), result,
                t2["difficulty"])
    return rows


def summary_line(rows: list[dict[str, Any]]) -> str:
    """``N of M within sampling error`` and the rows outside it."""
    outside = [r for r in rows if not r["within_sampling_error"]]
    text = (f"{len(rows) - len(outside)} of {len(rows)} shipped policies reproduce their published success within "
            f"sampling error (|z| <= 1.96; about 1 in 20 falls outside by chance)")
    if outside:
        text += "; outside: " + ", ".join(
            f"{r['policy']} {r['damper']} {r['difficulty']} s{r['seed']} {r['published_success']:.0f} -> "
            f"{r['success']:.0f} % (z {r['z']:+.1f})" for r in outside)
    return text

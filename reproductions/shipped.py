"""``plmr reproduce table2|fig5 --policies DIR``: the evaluation jobs over shipped policies, no training.

``DIR/index.csv`` (:mod:`reproductions.subpolicies`) lists the shipped checkpoints; a master's checkpoint
names its three sub-policies by paths relative to the repository root. For a Table 2 setting (damper,
difficulty) the masters and single policies trained on that setting are used, else those trained on the
same damper's ``high`` difficulty (its targets and winds include the low ones). Cache keys are the files'
SHA-256, so a re-shipped policy is evaluated again.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from reproductions.subpolicies import read_index
from sim2d.tasks import SUBTASKS as SUB_POLICIES


class ShippedError(ValueError):
    """The shipped policies cannot serve the request (one line)."""


def load_index(folder: Path) -> list[dict[str, str]]:
    index = folder / "index.csv"
    if not index.is_file():
        raise ShippedError(f"--policies {str(folder)!r}: allowed a folder with index.csv (plmr policies ship)")
    return read_index(index)


def rows_for(index: list[dict[str, str]], policy: str, damper: str, difficulty: str) -> list[dict[str, str]]:
    """The shipped ``policy`` rows for a setting: trained on it, else on the damper's high difficulty."""
    exact = [r for r in index if (r["policy"], r["damper"], r["difficulty"]) == (policy, damper, difficulty)]
    if exact:
        return sorted(exact, key=lambda r: int(r["seed"]))
    return sorted([r for r in index if (r["policy"], r["damper"], r["difficulty"]) == (policy, damper, "high")],
                  key=lambda r: int(r["seed"]))


#: relative spread of the wall-clocks that a seed batch's seeds record (each its own finish, seconds apart)
BATCH_WALL_TOLERANCE = 0.005


def train_rates(index: list[dict[str, str]]) -> dict[str, float]:
    """Seconds per training unit (``"<policy> steps"``, ``"master decisions"``) of the shipped policies' own runs.

    Seeds trained in one batched process (``plmr train --seeds``) share its wall-clock: rows of one policy
    and setting with the same steps and a wall-clock within :data:`BATCH_WALL_TOLERANCE` of each other (a batch
    finishes its seeds one after another, seconds apart) count as one batch of that many seeds. The global's
    wall-clock is its fine-tuning alone (the expert's data set and the cloning come before it).
    """
    runs: dict[tuple[str, ...], list[float]] = {}
    for r in index:
        if r.get("train_wall_s") and r.get("train_env_steps"):
            runs.setdefault((r["policy"], r["damper"], r["difficulty"], r["train_env_steps"]), []).append(
                float(r["train_wall_s"]))
    totals: dict[str, list[float]] = {}
    for (policy, _, _, steps), walls in runs.items():
        acc = totals.setdefault(f"{policy} {'decisions' if policy == 'master' else 'steps'}", [0.0, 0.0])
        first = None
        for wall in sorted(walls):
            if first is None or wall - first > BATCH_WALL_TOLERANCE * first:
                first = wall  # a new batch (or a run of its own): its wall-clock trains all its seeds
                acc[0] += wall
            acc[1] += float(steps)
    return {kind: secs / units for kind, (secs, units) in totals.items() if units > 0}


def master_paths(repo_root: Path, row: dict[str, str]) -> dict[str, str]:
    """``{"master": path, "global": ..., "approach": ..., "tighten": ...}`` of a shipped master."""
    from agents.checkpoint import load_meta, trainer_env_factory

    path = repo_root / row["path"]
    factory = trainer_env_factory(load_meta(path)) or {}
    subs = factory.get("sub_policies") or {}
    missing = [n for n in SUB_POLICIES if n not in subs]
    if missing:
        raise ShippedError(f"shipped master {row['path']!r} names no sub-policy for {', '.join(missing)}")
    return {"master": str(path), **{n: str(repo_root / subs[n]) for n in SUB_POLICIES}}


def table2_jobs(req: Any, planned: Any, add_eval_job: Any) -> None:
    """Append Table 2's evaluation jobs over the shipped policies to ``planned`` (runner's Planned), each made
    by ``add_eval_job`` (``reproductions.runner.add_eval_job``) with the files' hashes as cache keys."""
    preset, t2 = req.preset, req.preset.table2
    index = load_index(req.policies)
    repo_root = Path(".")
    for damper in t2.dampers:
        for diff0 in t2.difficulties:
            masters = rows_for(index, "master", damper, diff0)
            singles = {int(r["seed"]): r for r in rows_for(index, "single", damper, diff0)}
            if not masters:
                planned.plan.notes.append(f"{damper}/{diff0}: no shipped master (nor one for its high difficulty); "
                                          "row not evaluated")
                continue
            for row in masters[: preset.seeds]:
                seed = int(row["seed"])
                hier = master_paths(repo_root, row)
                archs = [("hierarchical", hier), ("oracle master", hier)]
                if seed in singles:
                    archs.append(("single-policy", {"single": str(repo_root / singles[seed]["path"])}))
                for arch, paths in archs:
                    add_eval_job(req, planned, arch, damper, diff0, seed, paths, key_of_paths(paths))
    if not planned.eval_jobs:
        raise ShippedError(f"--policies {str(req.policies)!r} ships no master for any Table 2 setting")
    planned.plan.notes.append(f"evaluated the shipped policies of {req.policies}/index.csv (no training)")


def fig5_paths(req: Any) -> dict[str, str]:
    """The shipped hierarchy of Fig. 5's setting and training seed."""
    f5 = req.preset.fig5
    index = load_index(req.policies)
    rows = [r for r in rows_for(index, "master", f5.damper, f5.difficulty) if int(r["seed"]) == f5.training_seed]
    if not rows:
        raise ShippedError(f"--policies {str(req.policies)!r} ships no master of seed {f5.training_seed} for "
                           f"{f5.damper}/{f5.difficulty}")
    return master_paths(Path("."), rows[0])


def key_of_paths(paths: dict[str, str]) -> dict[str, str]:
    """Cache keys of shipped policy files: their SHA-256 (so a re-shipped policy is evaluated again)."""
    return {name: hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16] for name, p in paths.items()}



def copy_curves(folder: Path, fig4_dir: Path, damper: str, difficulty: str) -> dict[str, Any]:
    """Fig. 4's per-seed CSVs from ``folder/curves/<panel>/<method>/<damper>-<difficulty>-s<k>.csv``; an arm
    with no shipped curve gets the figure's ``UNAVAILABLE.txt`` (nothing is faked)."""
    import shutil

    from agents.io import atomic_write_text
    from reproductions.fig4 import PANELS, UNAVAILABLE

    written: dict[str, Any] = {}
    for panel, (_, methods) in PANELS.items():
        for method, _ in methods:
            dst = fig4_dir / panel / method
            if dst.exists():
                shutil.rmtree(dst)
            dst.mkdir(parents=True)
            src = folder / "curves" / panel / method
            files = []
            for diff in dict.fromkeys((difficulty, "high")):  # as rows_for: else the damper's high difficulty
                files = files or (sorted(src.glob(f"{damper}-{diff}-s*.csv")) if src.is_dir() else [])
            curves = [f for f in files if not f.name.endswith(".eval.csv")]
            if not curves:
                atomic_write_text(dst / UNAVAILABLE, f"{method} arm of Fig. 4{panel}: no training curve shipped in "
                                                     f"{src} for {damper} {difficulty}\n")
                written[f"{panel}/{method}"] = "unavailable"
                continue
            for f in curves:
                seed = int(f.stem.rsplit("-s", 1)[1])
                shutil.copyfile(f, dst / f"seed{seed}.csv")
                ev = f.with_name(f.stem + ".eval.csv")
                if ev.is_file():
                    shutil.copyfile(ev, dst / f"eval_seed{seed}.csv")
            written[f"{panel}/{method}"] = len(curves)
    return written

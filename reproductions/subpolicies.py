"""Shipped policies (``results/policies/``) and the sub-policy report (``results/subpolicies/``).

Issue-level protocol (DESIGN.md section 7, "every stage measured from what the stage before hands over"):

* **shipping** (:func:`ship_policy`): a trainer's ``agent.pt`` becomes a small policy checkpoint
  (:func:`agents.export.export_policy`). Which network ships is chosen on :data:`VALIDATION_SEED`
  episodes, never on the held-out ones: for DDPG the online or the Polyak-averaged target actor of the
  final agent (A25), for the master the final Q-network (``online``) or that of the run's best periodic
  evaluation (``best``, ``best.pt``);
* **held-out evaluation** (:func:`heldout_rows`): every shipped policy on ``episodes`` episodes from
  :data:`HELDOUT_SEED` (seeds no training, selection or Table 2 run uses), in the env it was trained on,
  from two start distributions: anywhere the lead policy may hand over (A27's region: the approach after
  the global, the tightening after the approach) and where the same setting's and seed's shipped lead policy
  really hands over (A29), which ``index.csv`` publishes;
* **wind sweep** (:func:`wind_sweep_rows`): the same at fixed mean wind speeds of Beaufort 0-5, each row
  labelled whether its speed lies within the policy's training winds (its difficulty's ``wind_speed_max``:
  Beaufort 2 for ``low``, 3 for ``high``).

Paths in ``index.csv`` are relative to the repository root, so that ``plmr evaluate PATH`` runs from it.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

VALIDATION_SEED = 1_000_000  #: episodes that choose the shipped actor
HELDOUT_SEED = 3_000_000  #: episodes of the published held-out numbers
INDEX_FIELDS = ("policy", "damper", "difficulty", "seed", "path", "heldout_episodes", "heldout_success",
                "heldout_collision", "actor", "validation_success", "train_env_steps", "train_wall_s")
HELDOUT_FIELDS = ("policy", "damper", "difficulty", "seed", "start", "episodes", "success", "collision",
                  "physics_fault", "ci_low", "ci_high", "path")
SWEEP_FIELDS = ("policy", "damper", "difficulty", "seed", "start", "beaufort", "wind_speed_ms", "in_training_range",
                "episodes", "success", "collision", "path")
#: a held-out row's ``start``: ``free`` (the global), ``region`` (anywhere the lead may hand over, A27) and
#: ``handover`` (where the same setting's and seed's shipped lead policy really hands over, A29)
START_COLUMNS = ("free", "region", "handover")
#: representative mean speeds (m/s, mid-band) of Beaufort 0-5; 4 and 5 lie beyond the training range (<= 5.4 m/s)
BEAUFORT_SWEEP = {0: 0.0, 1: 0.85, 2: 2.4, 3: 4.35, 4: 6.7, 5: 9.35}


def policy_file(root: Path, policy: str, damper: str, difficulty: str, seed: int) -> Path:
    """Where a shipped policy lives: ``<root>/<policy>/<damper>-<difficulty>-s<seed>.pt``."""
    return root / policy / f"{damper}-{difficulty}-s{seed}.pt"


def evaluate_file(path: str | Path, episodes: int, seed: int, difficulty: str | None = None,
                  **env_extra: Any) -> dict[str, Any]:
    """Evaluate the policy checkpoint ``path`` in the env it was trained on (the env factory its training run
    stored in it), on ``difficulty`` instead of its own if given, with ``env_extra`` keyword arguments on top."""
    from agents.checkpoint import CheckpointError, load_meta, load_policy, trainer_env_factory
    from agents.evaluate import evaluate_policy
    from agents.trainer import EnvFactory

    stored = trainer_env_factory(load_meta(path))
    if stored is None:
        raise CheckpointError(f"checkpoint {str(path)!r} stores no training run's env (not from plmr train)")
    factory = EnvFactory(**stored)
    if difficulty is not None:
        factory = factory.with_difficulty(difficulty)
    return evaluate_policy(load_policy(path), factory.with_kwargs(env_extra), episodes, seed)


def curve_method(run_dir: Path) -> tuple[str, str] | None:
    """The Fig. 4 panel and method a training run's curve belongs to (from its config), or None."""
    import json

    cfg = json.loads((run_dir / "config.json").read_text())
    policy = cfg["policy"]
    if policy == "master":
        return "a", cfg.get("algo") or "ddqn"
    if policy == "global":
        return "b", "imitation" if cfg.get("init") == "imitation" else "ddpg"
    if policy in ("approach", "tighten"):
        return "c", policy
    return None


def curve_file(root: Path, panel: str, method: str, damper: str, difficulty: str, seed: int) -> Path:
    """A shipped training curve: ``<root>/curves/<panel>/<method>/<damper>-<difficulty>-s<seed>.csv``."""
    return root / "curves" / panel / method / f"{damper}-{difficulty}-s{seed}.csv"


def ship_curve(run_dir: str | Path, root: str | Path, damper: str, difficulty: str, seed: int) -> Path | None:
    """Copy a run's training curve (Fig. 4's columns, and panel b's evaluations) next to the policies."""
    from reproductions.fig4 import convert_episodes, convert_evals
    from reproductions.preset import MASTER_STEP_WEIGHT

    run_dir, root = Path(run_dir), Path(root)
    where = curve_method(run_dir)
    if where is None:
        return None
    panel, method = where
    dst = curve_file(root, panel, method, damper, difficulty, seed)
    convert_episodes(run_dir / "episodes.csv", dst, seed, MASTER_STEP_WEIGHT if panel == "a" else 1)
    if panel == "b":
        convert_evals(run_dir / "eval.csv", dst.with_name(dst.stem + ".eval.csv"), seed)
    return dst


def ship_policy(run_dir: str | Path, root: str | Path, *, policy: str, damper: str, difficulty: str, seed: int,
                validation_episodes: int = 50, sub_policies: dict[str, str] | None = None,
                actor: str | None = None) -> dict[str, Any]:
    """Export ``run_dir/agent.pt`` into ``root``: the candidate of :func:`ship_candidates` that validates
    best (the target actor, then the final network, on a tie), or ``actor`` when given. An ensemble run's
    (``ensemble > 1``, A35) members are shipped as :func:`ship_ensemble` ships them."""
    import json

    from agents.export import export_policy

    run_dir, root = Path(run_dir), Path(root)
    config = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").is_file() else {}
    if int(config.get("ensemble", 1)) > 1:
        from agents.ensemble_run import MEMBERS_DIR

        members = [run_dir / MEMBERS_DIR / f"s{s}" for s in
                   json.loads((run_dir / "summary.json").read_text())["member_seeds"]]
        return ship_ensemble(members, root, policy=policy, damper=damper, difficulty=difficulty, seed=seed,
                             validation_episodes=validation_episodes, actor=actor)
    dst = policy_file(root, policy, damper, difficulty, seed)
    dst.parent.mkdir(parents=True, exist_ok=True)
    candidates = ship_candidates(run_dir, policy, actor)
    scores = {}
    for name, (src, net) in candidates.items():
        export_policy(src, dst, actor=net, sub_policies=sub_policies)
        scores[name] = evaluate_file(dst, validation_episodes, VALIDATION_SEED)["success_rate"] \
            if len(candidates) > 1 else math.nan
    names = list(candidates)
    best = max(names, key=lambda c: (scores[c] if not math.isnan(scores[c]) else -1, c == "target",
                                     c != "best"))
    if best != names[-1]:
        src, net = candidates[best]
        export_policy(src, dst, actor=net, sub_policies=sub_policies)
    ship_curve(run_dir, root, damper, difficulty, seed)
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
    return {"policy": policy, "damper": damper, "difficulty": difficulty, "seed": seed, "path": dst,
            "actor": best, "validation_success": scores[best],
            "train_env_steps": summary.get("env_steps", ""), "train_wall_s": summary.get("wall_time_s", "")}


def ship_ensemble(members: list[Path], root: str | Path, *, policy: str, damper: str, difficulty: str, seed: int,
                  validation_episodes: int = 50, actor: str | None = None, shipped: Iterable[dict[str, Any]] = (),
                  progress: Callable[[str], None] = lambda text: None) -> dict[str, Any]:
    """Ship the mean-action ensemble of ``members`` (A35) into ``root`` as seed ``seed``'s policy, validated on
    :data:`VALIDATION_SEED` episodes. A member is a training run's folder, whose actor is chosen as
    :func:`ship_policy` chooses it (or ``actor``), or a policy checkpoint file (an ensemble's brings all its
    members), taken as it is with its budget from its row in ``shipped`` (an index). Returns the index entry (``actor`` = ``ensemble``, budgets summed)."""
    import json
    import tempfile

    from agents.checkpoint import CheckpointError, load_meta
    from agents.ensemble import export_ensemble
    from agents.io import atomic_write_bytes

    root, shipped = Path(root), list(shipped)
    entries = []
    with tempfile.TemporaryDirectory() as tmp:
        for member in members:
            if member.is_file():
                meta = load_meta(member)
                if meta["policy"] != policy:
                    raise CheckpointError(f"member {str(member)!r} holds policy {meta['policy']!r}, allowed {policy!r}")
                row = next((r for r in shipped if Path(r["path"]).resolve() == member.resolve()), {})
                entries.append({"path": member, "seed": int(meta["seed"]),
                                "actor": "ensemble" if meta["algo"] == "ensemble"
                                else (meta.get("extra") or {}).get("exported_actor", "online"),
                                "validation_success": float(row.get("validation_success") or math.nan),
                                "train_env_steps": row.get("train_env_steps", ""),
                                "train_wall_s": row.get("train_wall_s", "")})
                continue
            member_seed = int(json.loads((member / "config.json").read_text())["seed"])
            progress(f"member {member} (seed {member_seed}): choosing its actor on validation episodes")
            entries.append(ship_policy(member, Path(tmp) / str(len(entries)), policy=policy, damper=damper,
                                       difficulty=difficulty, seed=member_seed,
                                       validation_episodes=validation_episodes, actor=actor))
        dst = policy_file(root, policy, damper, difficulty, seed)
        dst.parent.mkdir(parents=True, exist_ok=True)
        staged = Path(tmp) / "ensemble.pt"  # dst may be a member: read them all before it is replaced
        export_ensemble([e["path"] for e in entries], staged, seed=seed)
        atomic_write_bytes(dst, staged.read_bytes())
    progress(f"validating the ensemble {dst}")
    validation = evaluate_file(dst, validation_episodes, VALIDATION_SEED)["success_rate"]

    def total(key: str) -> float | int | str:  # the members' budgets summed ("" if one is unknown)
        values = [e[key] for e in entries]
        if any(v == "" for v in values):
            return ""
        summed = sum(float(v) for v in values)
        return int(summed) if summed.is_integer() else round(summed, 1)

    return {"policy": policy, "damper": damper, "difficulty": difficulty, "seed": seed, "path": dst,
            "actor": "ensemble", "validation_success": validation, "members": entries,
            "train_env_steps": total("train_env_steps"), "train_wall_s": total("train_wall_s")}


def ship_candidates(run_dir: Path, policy: str, actor: str | None = None) -> dict[str, tuple[Path, str]]:
    """What shipping may pick, by its ``index.csv`` name: (trainer checkpoint, exported network). A DDPG
    run's final agent offers its ``online`` and ``target`` actors (A25); a master's offers its final
    Q-network (``online``) and, when the run wrote one, that of its best periodic evaluation (``best``)."""
    from agents.trainer import BEST_FILE

    final = run_dir / "agent.pt"
    if actor:
        return {actor: (final, actor)}
    if policy != "master":
        return {"online": (final, "online"), "target": (final, "target")}
    out = {"online": (final, "online")}
    if (run_dir / BEST_FILE).is_file():
        out["best"] = (run_dir / BEST_FILE, "online")
    return out


def start_kwargs(entry: dict[str, Any], shipped: Iterable[dict[str, Any]], repo_root: Path) -> dict[str, dict]:
    """The starts a shipped policy is measured from, as env keyword arguments by :data:`START_COLUMNS` name:
    the global from ``free``; a local policy from its lead's hand-over ``region`` (A27) and, when ``shipped``
    holds its lead (the same setting and seed), from where that lead really hands over (``handover``, A29)."""
    from sim2d.subpolicy import LEADS

    if entry["policy"] not in LEADS:
        return {"free": {}}
    lead, _, region = LEADS[entry["policy"]]
    out: dict[str, dict] = {"region": {"start": region}}
    key = (entry["damper"], entry["difficulty"], str(entry["seed"]))
    for other in shipped:
        if other["policy"] == lead and (other["damper"], other["difficulty"], str(other["seed"])) == key:
            # handing over at the step the lead's sub-goal holds, as the hierarchy's master does (A30)
            out["handover"] = {"start": "rollout", "lead_policy": str(repo_root / other["path"]), "period": "subgoal"}
    return out


def heldout_rows(index: Iterable[dict[str, Any]], repo_root: Path, episodes: int,
                 progress: Callable[[str], None] = lambda s: None,
                 shipped: Iterable[dict[str, Any]] = ()) -> list[dict[str, Any]]:
    """Held-out evaluation of every policy of ``index`` (rows of ``index.csv``), one row per start of
    :func:`start_kwargs` (``shipped``: the whole index, where the local policies' leads are found)."""
    import numpy as np

    from reproductions.stats import bootstrap_ci

    shipped = list(shipped)
    rows = []
    for entry in index:
        for start, extra in start_kwargs(entry, shipped, repo_root).items():
            progress(f"held-out {entry['path']} from {start} starts")
            result = evaluate_file(repo_root / entry["path"], episodes, HELDOUT_SEED, **extra)
            lo, hi = bootstrap_ci([100.0 * np.array([r["success"] for r in result["rows"]], dtype=float)])
            rows.append({"policy": entry["policy"], "damper": entry["damper"], "difficulty": entry["difficulty"],
                         "seed": entry["seed"], "start": start, "episodes": episodes,
                         "success": 100 * result["success_rate"], "collision": 100 * result["collision_rate"],
                         "physics_fault": 100 * result.get("physics_fault_rate", 0.0), "ci_low": lo, "ci_high": hi,
                         "path": entry["path"]})
    return rows


def headline_rows(rows: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per policy path, the held-out row that ``index.csv`` publishes: from the real hand-overs where measured
    (what the hierarchy sees), else from the policy's own start region."""
    best: dict[str, dict[str, Any]] = {}
    for r in rows:
        rank = START_COLUMNS.index(r["start"]) if r.get("start") in START_COLUMNS else -1
        old = best.get(r["path"])
        if old is None or rank > (START_COLUMNS.index(old["start"]) if old.get("start") in START_COLUMNS else -1):
            best[r["path"]] = r
    return best


def wind_sweep_rows(index: Iterable[dict[str, Any]], repo_root: Path, episodes: int,
                    levels: Iterable[int] = tuple(BEAUFORT_SWEEP),
                    progress: Callable[[str], None] = lambda s: None,
                    shipped: Iterable[dict[str, Any]] = ()) -> list[dict[str, Any]]:
    """Every policy of ``index`` at each Beaufort level's mean wind speed (direction and gusts random), from
    the real hand-overs of its lead where ``shipped`` holds one (the lead under the same wind), else as
    :func:`heldout_rows`' other start."""
    from sim2d.params import get_difficulty

    shipped = list(shipped)
    rows = []
    for entry in index:
        trained_up_to = get_difficulty(entry["difficulty"]).wind_speed_max
        starts = start_kwargs(entry, shipped, repo_root)
        start = next(s for s in reversed(START_COLUMNS) if s in starts)
        for level in levels:
            progress(f"wind sweep {entry['path']} Beaufort {level}")
            speed = BEAUFORT_SWEEP[level]
            result = evaluate_file(repo_root / entry["path"], episodes, HELDOUT_SEED, wind=speed, **starts[start])
            rows.append({"policy": entry["policy"], "damper": entry["damper"], "difficulty": entry["difficulty"],
                         "seed": entry["seed"], "start": start, "beaufort": level, "wind_speed_ms": speed,
                         "in_training_range": speed <= trained_up_to, "episodes": episodes,
                         "success": 100 * result["success_rate"], "collision": 100 * result["collision_rate"]})
    return rows


def cell(value: Any) -> Any:
    """How a value is written to the published CSVs and tables: a float to 4 significant digits (``81.0`` and
    ``81.00000000000001`` as ``81``), ``None`` blank (as the csv module writes it), anything else as it is."""
    if value is None:
        return ""
    return f"{value:.4g}" if isinstance(value, float) else value


def csv_text(fields: tuple[str, ...], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: cell(v) for k, v in row.items()})
    return buf.getvalue()


def replace_rows(path: Path, rows: list[dict[str, Any]], rerun: Callable[[dict[str, str]], bool],
                 order: Callable[[dict[str, Any]], Any] | None = None) -> Path:
    """Write ``rows`` to the CSV ``path`` (atomically) in place of its earlier rows for which ``rerun(row)`` holds,
    e.g. the setting a study was just run again on; its other rows stay, in ``order`` if given. The columns are
    ``rows[0]``'s."""
    from agents.io import atomic_write_text

    kept = []
    if path.is_file():
        with path.open(newline="") as fh:
            kept = [r for r in csv.DictReader(fh) if not rerun(r)]
    merged = kept + list(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(sorted(merged, key=order) if order is not None else merged)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, buf.getvalue())


def read_index(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def readme_text(index: list[dict[str, Any]], commit: str, checkpoint_bytes: int | None = None,
                written_by: str = "plmr policies evaluate") -> str:
    """``results/policies/README.md``: what is shipped, how it was made and checked, and the table of ``index``;
    ``checkpoint_bytes``, when given, is the checkpoints' total size; ``written_by`` the command that wrote it."""
    size = (f"The {len(index)} checkpoint{'s' if len(index) != 1 else ''} take{'' if len(index) != 1 else 's'} "
            f"{checkpoint_bytes / 1e6:.1f} MB in all (the training curves under "
            "`curves/` come beside them)." if checkpoint_bytes is not None else "")
    lines = [
        "# Shipped policies",
        "",
        "Small policy checkpoints (the acting network alone, zlib-compressed, `agents/export.py`) of the published runs,",
        "each evaluable as `plmr evaluate PATH --episodes N --seed S --json` from the repository root; a master",
        "names its three sub-policies by paths relative to the root, so `plmr reproduce table2|fig5 --policies",
        "results/policies` re-evaluates the hierarchy without training. Which network ships was chosen on",
        f"validation episodes (seeds from {VALIDATION_SEED:,}): a DDPG policy's online or Polyak-averaged target",
        "actor (A25), a master's final (`online`) or best periodically evaluated (`best`) Q-network;",
        f"the held-out columns come from `plmr policies evaluate` on episodes from seed {HELDOUT_SEED:,}, which no",
        "training, selection or Table 2 run uses. A local policy's held-out columns start where the same setting's",
        "and seed's shipped lead policy really hands over (the global's for the approach, the approach's for the",
        "tightening, A29); `results/subpolicies/heldout.csv` adds its success from the whole hand-over region (A27).",
        "`recheck.csv` (`plmr policies recheck`, `reproductions/recheck.py`) evaluates every policy again on fresh",
        "episodes (from seed 5,000,000) against these numbers and each master against its Table 2 row, by a",
        "two-proportion z-test: a policy that reproduces its number within sampling error has |z| <= 1.96.",
        f"Table written by `{written_by}` at commit {commit}"
        + (" (a policy shipped since the last `plmr policies evaluate` has blank held-out columns)."
           if written_by != "plmr policies evaluate" else "."),
        *([size] if size else []),
        "",
        "| policy | damper | difficulty | seed | actor | held-out episodes | success % | collision % | train env steps | train wall-clock (min) | path |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in index:
        wall = r.get("train_wall_s")
        wall_min = f"{float(wall) / 60:.1f}" if wall not in (None, "") else ""
        lines.append(f"| {r['policy']} | {r['damper']} | {r['difficulty']} | {r['seed']} | {r.get('actor', '')} | "
                     f"{cell(r.get('heldout_episodes', ''))} | {cell(r.get('heldout_success', ''))} | "
                     f"{cell(r.get('heldout_collision', ''))} | "
                     f"{r.get('train_env_steps', '')} | {wall_min} | `{r['path']}` |")
    return "\n".join(lines) + "\n"


def plot_wind_sweep(rows: list[dict[str, Any]], out_png: Path) -> None:
    """Success against Beaufort level, one line per policy and setting (mean over seeds, seeds as dots)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    import pandas as pd

    from agents.io import atomic_save_figure

    df = pd.DataFrame(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for (policy, damper, difficulty), g in df.groupby(["policy", "damper", "difficulty"]):
        mean = g.groupby("beaufort")["success"].mean()
        ax.plot(mean.index, mean.values, marker="o", label=f"{policy} {damper} {difficulty}")
        ax.scatter(g["beaufort"], g["success"], s=8, alpha=0.4)
    beyond = sorted(int(b) for b, t in zip(df["beaufort"], df["in_training_range"]) if str(t) in ("False", "0"))
    if beyond:
        ax.axvspan(beyond[0] - 0.5, 5.5, color="0.9", zorder=0)
        ax.text(0.5 * (beyond[0] + 5), 5, "beyond the training winds", ha="center", fontsize=8)
    ax.set_xlabel("Beaufort level (mean wind speed at mid-band)")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 102)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Sub-policies and the hierarchy (master) under wind: held-out episodes")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    atomic_save_figure(fig, out_png, dpi=120)
    atomic_save_figure(fig, out_png.with_suffix(".svg"))
    plt.close(fig)

"""``plmr policies ship|ensemble|evaluate|recheck``: the shipped trained policies (results/policies/), their
report and its recheck on fresh episodes."""
from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from plmr_cli.common import DamperName as Damper
from plmr_cli.common import DifficultyName as Difficulty
from plmr_cli.common import PolicyName
from plmr_cli.errors import UserError
from plmr_cli.main import app
from reproductions.recheck import RECHECK_SEED

policies_app = typer.Typer(help="Ship trained policies as small checkpoints and evaluate the shipped ones.",
                           no_args_is_help=True)
app.add_typer(policies_app, name="policies")


def _say(text: str) -> None:
    typer.echo(f"{time.strftime('%H:%M:%S')} {text}", err=True)


@policies_app.command("ship")
def ship(
    run: Path = typer.Argument(..., help="A finished training run's folder (with agent.pt)."),
    policy: PolicyName = typer.Option(..., "--policy", help="The run's policy."),
    damper: Damper = typer.Option(..., "--damper", help="The run's damper model."),
    difficulty: Difficulty = typer.Option(..., "--difficulty", help="The run's difficulty."),
    seed: int = typer.Option(..., "--seed", min=0, help="The run's training seed."),
    to: Path = typer.Option(Path("results/policies"), "--to", help="The shipped policies' folder (with index.csv)."),
    sub_policy: list[str] = typer.Option([], "--sub-policy", metavar="NAME=PATH",
                                         help="Master only: the shipped sub-policy each NAME now points to."),
    actor: str = typer.Option("", "--actor", help="DDPG: ship this actor (online or target) instead of the one "
                                                  "that validates best."),
    curve_only: bool = typer.Option(False, "--curve-only",
                                    help="Ship only the run's training curve (Fig. 4, e.g. the DQN master's arm)."),
) -> None:
    """Export RUN/agent.pt as a small policy checkpoint (the actor that validates best) and index it,
    with the run's training curve under TO/curves/ (Fig. 4 with --policies)."""
    from agents.checkpoint import CheckpointError
    from reproductions.subpolicies import ship_curve, ship_policy

    if not (run / "agent.pt").is_file() or not (run / "config.json").is_file():
        raise UserError(f"invalid run {str(run)!r}: allowed a training run folder with agent.pt and config.json")
    if curve_only:
        dst = ship_curve(run, to, damper.value, difficulty.value, seed)
        if dst is None:
            raise UserError(f"invalid --curve-only for policy {policy.value!r}: Fig. 4 has no curve of it")
        typer.echo(f"shipped {dst}")
        return
    subs = None
    if sub_policy:
        if policy is not PolicyName.master:
            raise UserError(f"invalid --sub-policy for policy {policy.value!r}: allowed only with --policy master")
        try:
            subs = dict(item.split("=", 1) for item in sub_policy)
        except ValueError:
            raise UserError(f"invalid --sub-policy {sub_policy!r}: allowed NAME=PATH") from None
    try:
        if policy is PolicyName.master and subs is None:  # the run's own sub-policies, relative to here
            subs = _relative_sub_policies(run / "agent.pt")
        if actor not in ("", "online", "target"):
            raise UserError(f"invalid --actor {actor!r}: allowed online, target")
        entry = ship_policy(run, to, policy=policy.value, damper=damper.value, difficulty=difficulty.value,
                            seed=seed, sub_policies=subs, actor=actor or None)
        entry.pop("members", None)  # an ensemble run's (A35): each member's own choice is in the checkpoint
    except CheckpointError as exc:
        raise UserError(str(exc)) from None
    _index_entry(to, entry, "plmr policies ship")
    typer.echo(f"shipped {entry['path']} ({entry['actor']} actor, validation success {entry['validation_success']})")


@policies_app.command("ensemble")
def ensemble(
    members: list[Path] = typer.Argument(..., help="The members, at distinct seeds of one recipe: finished training "
                                                   "runs' folders (with agent.pt), or shipped policy checkpoints."),
    policy: PolicyName = typer.Option(..., "--policy", help="The members' policy (a DDPG operation policy)."),
    damper: Damper = typer.Option(..., "--damper", help="The members' damper model."),
    difficulty: Difficulty = typer.Option(..., "--difficulty", help="The members' difficulty."),
    seed: int = typer.Option(..., "--seed", min=0, help="The seed this ensemble ships as (its index row)."),
    to: Path = typer.Option(Path("results/policies"), "--to", help="The shipped policies' folder (with index.csv)."),
) -> None:
    """Ship the mean-action ensemble of the members' actors (A35) as TO/POLICY/DAMPER-DIFFICULTY-sSEED.pt: a run's
    actor is chosen on validation episodes as `ship` chooses it, a shipped checkpoint's is its own; then the
    ensemble is validated."""
    from agents.checkpoint import CheckpointError
    from reproductions.subpolicies import read_index, ship_ensemble

    if policy in (PolicyName.master, PolicyName.single) or len(members) < 2:
        raise UserError(f"invalid ensemble of {len(members)} {policy.value} run(s): allowed 2 or more runs of "
                        "global, approach or tighten")
    for run in members:
        if not run.is_file() and not ((run / "agent.pt").is_file() and (run / "config.json").is_file()):
            raise UserError(f"invalid member {str(run)!r}: allowed a training run folder with agent.pt and "
                            "config.json, or a policy checkpoint file")
    shipped = read_index(to / "index.csv") if (to / "index.csv").is_file() else []
    shipped += _stored_member_rows(members)
    try:
        entry = ship_ensemble(list(members), to, policy=policy.value, damper=damper.value,
                              difficulty=difficulty.value, seed=seed, shipped=shipped, progress=_say)
    except CheckpointError as exc:
        raise UserError(f"invalid ensemble: {exc}") from None
    members_text = ", ".join(f"seed {e['seed']} {e['actor']} {e['validation_success']:.2f}" for e in entry.pop("members"))
    _index_entry(to, entry, "plmr policies ensemble")
    typer.echo(f"shipped {entry['path']} (ensemble of {members_text}; validation success "
               f"{entry['validation_success']:.2f})")


def _stored_member_rows(members: list[Path]) -> list[dict]:
    """The rows of the ``members.json`` files kept beside (or one folder above) member checkpoints that no index
    lists (members trained apart and kept outside results/policies/), so that their budgets and validation reach
    the ensemble's row."""
    import json

    listings = {folder / "members.json" for m in members if m.is_file() for folder in (m.parent, m.parent.parent)}
    rows = []
    for listing in sorted(p for p in listings if p.is_file()):
        try:
            rows += [r for r in json.loads(listing.read_text()) if isinstance(r, dict) and "path" in r]
        except (OSError, ValueError) as exc:
            raise UserError(f"invalid member listing {str(listing)!r}: {exc}") from None
    return rows


def _index_entry(to: Path, entry: dict, written_by: str) -> None:
    """Put ``entry`` in TO/index.csv (replacing the row of its policy, setting and seed; held-out columns blank
    until ``plmr policies evaluate``) and rewrite TO/README.md."""
    from agents.io import atomic_write_text
    from reproductions.subpolicies import INDEX_FIELDS, csv_text, read_index

    index_path = to / "index.csv"
    rows = read_index(index_path) if index_path.is_file() else []
    key = (entry["policy"], entry["damper"], entry["difficulty"], str(entry["seed"]))
    rows = [r for r in rows if (r["policy"], r["damper"], r["difficulty"], r["seed"]) != key]
    rows.append({**entry, "path": str(entry["path"]), "heldout_episodes": "", "heldout_success": "",
                 "heldout_collision": ""})
    rows.sort(key=lambda r: (r["policy"], r["damper"], r["difficulty"], int(r["seed"])))
    atomic_write_text(index_path, csv_text(INDEX_FIELDS, rows))
    _write_readme(to, rows, written_by)


def _write_readme(folder: Path, index: list[dict[str, str]], written_by: str) -> None:
    """Rewrite ``folder/README.md`` from ``index`` (paths relative to the current folder, the repository root)."""
    from agents.io import atomic_write_text, git_commit
    from reproductions.subpolicies import readme_text

    size = sum(Path(r["path"]).stat().st_size for r in index if Path(r["path"]).is_file())
    atomic_write_text(folder / "README.md", readme_text(index, git_commit() or "unknown", size, written_by))


def _relative_sub_policies(checkpoint: Path) -> dict[str, str]:
    """A master run's sub-policy paths relative to the current folder (the repository root), so that the
    shipped master runs from any clone; a sub-policy outside it must be shipped first (``--sub-policy``)."""
    import os

    from agents.checkpoint import load_meta, trainer_env_factory

    subs = (trainer_env_factory(load_meta(checkpoint)) or {}).get("sub_policies") or {}
    here = Path.cwd().resolve()
    out = {}
    for name, path in subs.items():
        full = Path(path).resolve()
        if here not in full.parents:
            raise UserError(f"invalid sub-policy {name}={path!r} of {str(checkpoint)!r}: allowed a file under "
                            f"{here} (ship it first and pass --sub-policy {name}=PATH)")
        out[name] = os.path.relpath(full, here)
    return out


@policies_app.command("evaluate")
def evaluate(
    folder: Path = typer.Option(Path("results/policies"), "--dir", help="The shipped policies' folder (index.csv)."),
    out: Path = typer.Option(Path("results/subpolicies"), "--out", help="Where heldout.csv and wind_sweep.* go."),
    episodes: int = typer.Option(100, "--episodes", min=1, max=100_000, help="Held-out episodes per policy."),
    sweep_episodes: int = typer.Option(50, "--sweep-episodes", min=0, max=100_000,
                                       help="Episodes per policy and Beaufort level of the wind sweep (0: none)."),
    policy: list[PolicyName] = typer.Option([], "--policy", help="Only these policies (default: all indexed)."),
    damper: list[Damper] = typer.Option([], "--damper", help="Only these dampers' policies (default: all)."),
    difficulty: list[Difficulty] = typer.Option([], "--difficulty", help="Only these difficulties' (default: all)."),
) -> None:
    """Held-out success and collision of every shipped policy, and its wind sweep (Beaufort 0-5; the masters,
    i.e. the whole hierarchy, in the sweep only: their held-out success is Table 2's)."""
    from agents.checkpoint import CheckpointError
    from agents.io import atomic_write_json, atomic_write_text, manifest
    from reproductions.subpolicies import (HELDOUT_FIELDS, HELDOUT_SEED, INDEX_FIELDS, SWEEP_FIELDS, csv_text,
                                           headline_rows, heldout_rows, plot_wind_sweep, read_index,
                                           wind_sweep_rows)

    index_path = folder / "index.csv"
    if not index_path.is_file():
        raise UserError(f"invalid --dir {str(folder)!r}: allowed a folder with index.csv (plmr policies ship)")
    index = read_index(index_path)
    wanted = {p.value for p in policy}
    dampers, difficulties = {d.value for d in damper}, {x.value for x in difficulty}
    chosen = [r for r in index if (not wanted or r["policy"] in wanted) and (not dampers or r["damper"] in dampers)
              and (not difficulties or r["difficulty"] in difficulties)]
    _refuse_missing(folder, chosen)
    masters = [r for r in chosen if r["policy"] == "master"]  # the hierarchy: in the wind sweep only
    chosen = [r for r in chosen if r["policy"] != "master"]  # (its held-out success is Table 2's)
    repo_root = Path(".")
    t0 = time.perf_counter()
    try:
        held = heldout_rows(chosen, repo_root, episodes, progress=_say, shipped=index)
    except CheckpointError as exc:
        raise UserError(str(exc)) from None
    by_path = headline_rows(held)
    for r in index:
        if r["path"] in by_path:
            h = by_path[r["path"]]
            r.update(heldout_episodes=h["episodes"], heldout_success=h["success"], heldout_collision=h["collision"])
    atomic_write_text(index_path, csv_text(INDEX_FIELDS, index))
    _write_readme(folder, index, "plmr policies evaluate")
    out.mkdir(parents=True, exist_ok=True)
    evaluated = {r["path"] for r in chosen}

    def merged(name: str, new: list[dict]) -> list[dict]:  # rows of policies not evaluated now are kept
        old = read_index(out / name) if (out / name).is_file() else []
        return [r for r in old if r["path"] not in evaluated and any(r["path"] == i["path"] for i in index)] + new

    held_all = merged("heldout.csv", held)
    atomic_write_text(out / "heldout.csv", csv_text(HELDOUT_FIELDS, held_all))
    swept = chosen + masters
    try:
        sweep = (wind_sweep_rows(swept, repo_root, sweep_episodes, progress=_say, shipped=index)
                 if sweep_episodes else [])
    except CheckpointError as exc:  # e.g. a master's sub-policy file
        raise UserError(f"{exc} (held-out rows written; the wind sweep was not)") from None
    evaluated |= {r["path"] for r in masters} if sweep else set()
    if sweep:
        for r in sweep:
            r["path"] = next(c["path"] for c in swept if (c["policy"], c["damper"], c["difficulty"], str(c["seed"])) ==
                             (r["policy"], r["damper"], r["difficulty"], str(r["seed"])))
        sweep_all = merged("wind_sweep.csv", sweep)
        atomic_write_text(out / "wind_sweep.csv", csv_text(SWEEP_FIELDS, sweep_all))
        plot_wind_sweep([{**r, "beaufort": int(r["beaufort"]), "success": float(r["success"])} for r in sweep_all],
                        out / "wind_sweep.png")
    atomic_write_json(out / "manifest.json", manifest(
        {"dir": str(folder), "episodes": episodes, "sweep_episodes": sweep_episodes, "policies": sorted(wanted),
         "dampers": sorted(dampers), "difficulties": sorted(difficulties)},
        seeds=[HELDOUT_SEED], wall_clock_s=time.perf_counter() - t0))
    typer.echo(json.dumps({"heldout": len(held), "sweep_rows": len(sweep), "out": str(out)}))


@policies_app.command("recheck")
def recheck(
    folder: Path = typer.Option(Path("results/policies"), "--dir", help="The shipped policies' folder (index.csv)."),
    table2: Path = typer.Option(Path("results/table2/per_seed.csv"), "--table2",
                                help="Table 2's per-seed rows: the masters' published success."),
    out: Path = typer.Option(Path("results/policies/recheck.csv"), "--out", help="The CSV to write (and its "
                                                                                  ".json manifest beside it)."),
    seed: int = typer.Option(RECHECK_SEED, "--seed", min=0,
                             help="Seed of the first fresh episode (episode i: seed + i)."),
    episodes: int = typer.Option(100, "--episodes", min=1, max=100_000, help="Fresh episodes per policy."),
    policy: list[PolicyName] = typer.Option([], "--policy", help="Only these policies (default: all indexed)."),
) -> None:
    """Every shipped policy on fresh episodes against the success it publishes (index.csv, Table 2), with a
    two-proportion z-test: does it reproduce within sampling error? (reproductions/recheck.py)"""
    from agents.checkpoint import CheckpointError
    from agents.io import atomic_write_json, atomic_write_text, manifest
    from reproductions.recheck import FIELDS, TABLE2_COLUMNS, USED_SPAN, overlaps_used, recheck_rows, summary_line
    from reproductions.subpolicies import INDEX_FIELDS, csv_text

    used = overlaps_used(seed, episodes)
    if used is not None:
        raise UserError(f"invalid --seed {seed}: its {episodes} episodes overlap those from {used:,} (actor choice, "
                        f"Table 2 or held-out); allowed a seed outside {used:,}..{used + USED_SPAN - 1:,}, "
                        f"e.g. {RECHECK_SEED}")
    index_path = folder / "index.csv"
    if not index_path.is_file():
        raise UserError(f"invalid --dir {str(folder)!r}: allowed a folder with index.csv (plmr policies ship)")
    wanted = {p.value for p in policy}
    index = _read_table(index_path, INDEX_FIELDS, "--dir", "index.csv of plmr policies ship")
    _refuse_missing(folder, [r for r in index if not wanted or r["policy"] in wanted])
    per_seed = []
    if not wanted or "master" in wanted:
        if not table2.is_file():
            raise UserError(f"invalid --table2 {str(table2)!r}: allowed Table 2's per_seed.csv (plmr reproduce table2)")
        per_seed = _read_table(table2, TABLE2_COLUMNS, "--table2", "Table 2's per_seed.csv")
    t0 = time.perf_counter()
    try:
        rows = recheck_rows(index, Path("."), episodes, seed, per_seed, wanted, progress=_say)
    except CheckpointError as exc:
        raise UserError(str(exc)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, csv_text(FIELDS, rows))
    atomic_write_json(out.with_suffix(".json"), manifest(
        {"dir": str(folder), "table2": str(table2), "episodes": episodes, "policies": sorted(wanted)},
        seeds=[seed], wall_clock_s=time.perf_counter() - t0))
    typer.echo(summary_line(rows))
    typer.echo(f"wrote {out}")


def _read_table(path: Path, columns: tuple[str, ...], flag: str, allowed: str) -> list[dict[str, str]]:
    """The rows of the CSV ``path``, refused in one line unless it has ``columns``."""
    import csv

    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            header, rows = reader.fieldnames or [], list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"invalid {flag} {str(path)!r}: {exc}; allowed {allowed}") from None
    lacking = [c for c in columns if c not in header]
    if lacking:
        raise UserError(f"invalid {flag} {str(path)!r}: no column {', '.join(lacking)}; allowed {allowed}")
    return rows


def _refuse_missing(folder: Path, rows: list[dict[str, str]]) -> None:
    """One line, before any evaluation, when ``folder``'s index.csv names checkpoints that are not there."""
    missing = [r["path"] for r in rows if not Path(r["path"]).is_file()]
    if missing:
        raise UserError(f"invalid --dir {str(folder)!r}: index.csv names {len(missing)} missing checkpoint(s), e.g. "
                        f"{missing[0]!r} (run from the repository root); allowed only existing files")

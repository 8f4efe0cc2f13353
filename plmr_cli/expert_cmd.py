"""``plmr expert collect|fit|evaluate``: the imitation expert of the global policy (Sect. 2.2.3).

* ``collect``  — roll the planner expert (RRT forest) out in ``plmr/GlobalAvoid-v0`` into D = {<S, u*>}
  (cached by config hash; ``--out`` names the .npz);
* ``fit``      — fit the random-forest learnable expert on D (collects D first if needed);
* ``evaluate`` — success / collision of the planner expert, the forest or the behaviour-cloned actor as
  a policy, on separately seeded episodes (several at once on the same episodes).
"""
from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path

import typer

from agents.progress import LineProgress
from plmr_cli.errors import UserError
from plmr_cli.main import app
from plmr_cli.common import DamperName, DifficultyName, check_cache_env, check_creatable, strict_json

expert_app = typer.Typer(help="Imitation expert of the global policy: planner dataset, random forest, evaluation.",
                         no_args_is_help=True)
app.add_typer(expert_app, name="expert")

EVAL_SEED_OFFSET = 1_000_000  #: evaluation episode i is reset with seed + EVAL_SEED_OFFSET + i (not D's seeds)


class ExpertKind(str, Enum):
    planner = "planner"
    forest = "forest"
    bc = "bc"


def _out_file(out: Path | None, suffix: str) -> Path | None:
    if out is None:
        return None
    if out.suffix != suffix:
        raise UserError(f"invalid --out {str(out)!r}: allowed a file name ending in {suffix}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create folder {str(out.parent)!r}: {exc.strerror or exc}") from None
    return out


def _check_cache(cache: Path | None) -> None:
    """--cache, or else $PLMR_CACHE_DIR, must name a usable folder (checked before any work starts)."""
    if cache is None:
        check_cache_env()
    else:
        check_creatable(cache, "--cache")


def _fmt(x: float, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{100 * x:.1f}%" if pct else f"{x:.4g}"


DAMPER = typer.Option(DamperName.fd5, "--damper", help="Damper model.")
DIFFICULTY = typer.Option(DifficultyName.low, "--difficulty", help="Task difficulty.")
#: the defaults of D in agents.imitation.ImitationConfig (episodes, data_seed, action_noise), written out so
#: that the CLI starts without importing torch; tests/test_expert.py keeps them equal
DATASET_EPISODES, DATASET_SEED, DATASET_NOISE = 800, 0, 0.2
EPISODES = typer.Option(DATASET_EPISODES, "--episodes", min=1, max=1_000_000,
                        help="Planner-expert episodes in the dataset (default: D of 'plmr train --init imitation').")
SEED = typer.Option(DATASET_SEED, "--seed", min=0, help="Dataset episode i is reset with seed + i.")
NOISE = typer.Option(DATASET_NOISE, "--action-noise", min=0.0, max=2.0,
                     help="DART noise on the executed expert action, in units of the action half-range (labels stay the expert's).")
CACHE = typer.Option(None, "--cache", help="Cache folder (default $PLMR_CACHE_DIR or ./cache).")
JSON = typer.Option(False, "--json", help="Print one JSON object.")
WORKERS = typer.Option(None, "--workers", min=1, max=256,
                       help="Processes for the planner's roll-outs (default: $PLMR_EXPERT_WORKERS, else the cores); "
                            "the dataset is the same whatever their number.")


@expert_app.command("collect")
def collect(
    damper: DamperName = DAMPER, difficulty: DifficultyName = DIFFICULTY, episodes: int = EPISODES, seed: int = SEED,
    action_noise: float = NOISE,
    out: Path | None = typer.Option(None, "--out", help="Dataset file (.npz; a .json manifest goes beside it)."),
    cache: Path | None = CACHE, workers: int | None = WORKERS, as_json: bool = JSON,
) -> None:
    """Roll out the planner expert and save D = {<S, u*>} (reused when the same config exists).

    The defaults build the D of ``plmr train --policy global --init imitation``, so one reuses the other.
    """
    _check_cache(cache)
    workers = _workers(workers)
    out = _out_file(out, ".npz")
    ds = _dataset(damper, difficulty, episodes, seed, action_noise, cache, out, workers)
    info = {"path": str(ds.path), "samples": len(ds), "episodes": int(len(ds.episodes["success"])),
            "expert_success_rate": ds.success_rate,
            "expert_collision_rate": float(sum(ds.episodes["collision"]) / max(len(ds.episodes["collision"]), 1)),
            "wall_time_s": ds.info.get("wall_time_s"), "workers": ds.info.get("workers"),
            "planner": ds.info.get("planner")}
    if as_json:
        typer.echo(json.dumps(strict_json(info)))
        return
    typer.echo(f"dataset {info['path']}: {info['samples']} samples from {info['episodes']} episodes "
               f"({damper.value}, {difficulty.value}); planner-expert success {_fmt(info['expert_success_rate'], True)}, "
               f"collision {_fmt(info['expert_collision_rate'], True)}")


@expert_app.command("fit")
def fit(
    damper: DamperName = DAMPER, difficulty: DifficultyName = DIFFICULTY, episodes: int = EPISODES, seed: int = SEED,
    action_noise: float = NOISE,
    data: Path | None = typer.Option(None, "--data", help="Dataset file from 'plmr expert collect --out' (default: the cached one for these options)."),
    out: Path | None = typer.Option(None, "--out", help="Forest file (.joblib; a .json manifest goes beside it)."),
    trees: int = typer.Option(100, "--trees", min=1, max=10_000, help="Trees in the random forest."),
    cache: Path | None = CACHE, workers: int | None = WORKERS, as_json: bool = JSON,
) -> None:
    """Fit the random-forest learnable expert on D and report its held-out R^2 and MSE."""
    _check_cache(cache)
    workers = _workers(workers)
    import sim2d
    from agents.expert.dataset import Dataset, default_cache_dir
    from agents.expert.forest import ForestConfig, fit_or_load_forest

    out = _out_file(out, ".joblib")
    if data is not None:
        if not data.is_file() or not data.with_suffix(".json").is_file():
            raise UserError(f"--data {str(data)!r}: no dataset there (need the .npz and its .json)")
        try:
            ds = Dataset.load(data)
        except (OSError, ValueError, KeyError) as exc:
            raise UserError(f"--data {str(data)!r}: unreadable dataset ({type(exc).__name__})") from None
    else:
        ds = _dataset(damper, difficulty, episodes, seed, action_noise, cache, None, workers)
    env = sim2d.make_env("global", damper=damper.value, difficulty=difficulty.value)
    low, high = env.action_space.low, env.action_space.high
    env.close()
    forest = fit_or_load_forest(ds, low, high, ForestConfig(n_estimators=trees), cache_dir=cache or default_cache_dir(),
                                out=out)
    m = forest.metrics
    info = {"samples": len(ds), "dataset": str(ds.path), "heldout": m.get("heldout"), "train": m.get("train")}
    if as_json:
        typer.echo(json.dumps(strict_json(info)))
        return
    h = m.get("heldout") or {}
    typer.echo(f"random forest ({trees} trees) on {len(ds)} samples: held-out R^2 {_fmt(h.get('r2'))}, "
               f"MSE {_fmt(h.get('mse_nm2'))} N·m^2 ({_fmt(h.get('mse_normalised'))} normalised), "
               f"per joint R^2 {[round(v, 3) for v in h.get('r2_per_joint', [])]}")


@expert_app.command("evaluate")
def evaluate(
    damper: DamperName = DAMPER, difficulty: DifficultyName = DIFFICULTY,
    episodes: int = typer.Option(20, "--episodes", min=1, max=100_000, help="Evaluation episodes."),
    seed: int = typer.Option(0, "--seed", min=0, help=f"Episode i is reset with seed + {EVAL_SEED_OFFSET} + i."),
    policies: list[ExpertKind] = typer.Option([ExpertKind.planner], "--policy",
                                              help="planner (the RRT-forest expert), forest (the fitted random forest) "
                                                   "or bc (the behaviour-cloned global actor, before any DDPG step); "
                                                   "repeat to compare them on the same episodes."),
    forest_file: Path | None = typer.Option(None, "--forest", help="Forest file from 'plmr expert fit --out' (--policy forest)."),
    bc_seed: int = typer.Option(0, "--bc-seed", min=0, help="Seed of the cloned actor's initial weights (as 'plmr train --seed')."),
    cache: Path | None = CACHE, workers: int | None = WORKERS,
    out: Path | None = typer.Option(None, "--out", help="Write the result (aggregates and rows) to this .json file."),
    as_json: bool = JSON,
) -> None:
    """Success, collision, path length and time of the planner expert, the random forest or the cloned actor.

    With several --policy values every policy runs the same seeded episodes, and the result gives each
    one's success rate relative to the planner's (issue target: the cloned actor >= 70% of the planner).
    """
    _check_cache(cache)
    workers = _workers(workers)
    import sim2d
    from agents.evaluate import evaluate_policy

    out = _out_file(out, ".json")
    kinds = list(dict.fromkeys(policies))  # repeated values count once, order kept
    if ExpertKind.forest in kinds:
        _check_forest_file(forest_file)
    env = sim2d.make_env("global", damper=damper.value, difficulty=difficulty.value)
    results: dict[str, dict] = {}
    for kind in kinds:
        if kind is ExpertKind.planner:  # its roll-outs spread over the processes, the same rows as in one
            from agents.expert.dataset import evaluate_planner

            res = evaluate_planner(damper.value, difficulty.value, episodes, seed + EVAL_SEED_OFFSET, seed=seed,
                                   workers=workers, progress=LineProgress("planner expert evaluation", "episodes"))
            results[kind.value] = {"policy": kind.value, **res}
            continue
        pol, extra = _expert_policy(kind, env, damper, difficulty, seed, forest_file, bc_seed, cache, workers)
        res = evaluate_policy(pol, lambda: env, episodes, seed + EVAL_SEED_OFFSET)
        results[kind.value] = {"policy": kind.value, **extra(), **res}
    if "planner" in results and len(results) > 1:
        planner_rate = results["planner"]["success_rate"]
        for name, res in results.items():
            res["success_vs_planner"] = res["success_rate"] / planner_rate if planner_rate > 0 else float("nan")
    result = ({"damper": damper.value, "difficulty": difficulty.value, **results[kinds[0].value]} if len(kinds) == 1
              else {"damper": damper.value, "difficulty": difficulty.value, "episodes": episodes, "policies": results})
    if out is not None:
        from agents.io import atomic_write_json

        atomic_write_json(out, strict_json(result))
    if as_json:
        typer.echo(json.dumps(strict_json(result)))
        return
    for name, res in results.items():
        rel = f", {_fmt(res['success_vs_planner'], True)} of the planner's" if "success_vs_planner" in res and name != "planner" else ""
        typer.echo(f"{name} on plmr/GlobalAvoid-v0 ({damper.value}, {difficulty.value}), "
                   f"{episodes} episodes: success {_fmt(res['success_rate'], True)}{rel}, collision "
                   f"{_fmt(res['collision_rate'], True)}, path {_fmt(res['path_length_mean'])} m, "
                   f"time {_fmt(res['completion_time_mean'])} s, {res['wall_time_s']:.1f} s wall")


def _dataset(damper: DamperName, difficulty: DifficultyName, episodes: int, seed: int, action_noise: float,
             cache: Path | None, out: Path | None, workers: int | None):
    """D with the imitation's planner settings (the imitable variant, docs/departures_expert.md E13)."""
    from agents.expert.dataset import collect_dataset
    from agents.imitation import ImitationConfig

    return collect_dataset(damper.value, difficulty.value, episodes, seed, planner=ImitationConfig().planner,
                           action_noise=action_noise, cache_dir=cache, out=out, workers=workers,
                           progress=LineProgress("expert dataset (planner roll-outs)", "episodes"))


def _workers(workers: int | None) -> int | None:
    """--workers, or None (the library's default); a bad $PLMR_EXPERT_WORKERS is a user error."""
    if workers is None:
        from agents.expert.dataset import default_workers

        try:
            default_workers()
        except ValueError as exc:
            raise UserError(str(exc)) from None
    return workers


def _check_forest_file(forest_file: Path | None) -> None:
    if forest_file is None:
        raise UserError("--policy forest needs --forest FILE (from 'plmr expert fit --out FILE')")
    if not forest_file.is_file():
        raise UserError(f"--forest {str(forest_file)!r}: no such file")


def _expert_policy(kind: ExpertKind, env, damper: DamperName, difficulty: DifficultyName, seed: int,
                   forest_file: Path | None, bc_seed: int, cache: Path | None, workers: int | None):
    """(policy with ``predict``, a callable giving extra result fields after the evaluation)."""
    if kind is ExpertKind.forest:
        from agents.expert.forest import ForestExpert

        try:
            return ForestExpert.load(forest_file), dict
        except Exception as exc:  # noqa: BLE001 - any unpickling problem is the same user error
            raise UserError(f"--forest {str(forest_file)!r}: not a forest file ({type(exc).__name__})") from None
    from agents.imitation import cloned_global_actor

    pol, info = cloned_global_actor(damper.value, difficulty.value, seed=bc_seed, cache_dir=cache,
                                    workers=workers, progress=LineProgress("expert dataset (planner roll-outs)", "episodes"))
    return pol, lambda: {"bc_seed": bc_seed, "imitation": info}

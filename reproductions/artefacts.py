"""The artefacts of ``plmr reproduce``: the writers of ``fig4/``, ``fig5/``, ``table2/``, their manifests,
and ``timings.csv`` / ``timings.md`` (measured costs and the estimated wall-clock of the presets)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from agents.io import atomic_write_json, atomic_write_text, manifest
from reproductions import cache
from reproductions.hierarchy import budget_table, plan_policies, train_difficulty
from reproductions.jobs import Job
from reproductions.planning import (
    ARTEFACTS,
    COST_PER_EPISODE,
    Planned,
    Request,
    needed_run_ids,
    table2_settings,
)
from reproductions.preset import Preset


def _stage_times(jobs: list[Job], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    out = {}
    for j in jobs:
        r = results.get(j.key, {})
        out[j.label] = {"wall_s": round(float(r.get("wall_s", 0.0)), 3), "cached": bool(j.ready or r.get("cached")),
                        "train_wall_s": r.get("train_wall_s"), "failed": r.get("failed")}
    return out


def _fresh(folder: Path, plan_hash: str, resume: bool) -> bool:
    """True when the artefact in ``folder`` must be (re)written."""
    m = folder / "manifest.json"
    if not resume or not m.is_file():
        return True
    try:
        return json.loads(m.read_text()).get("plan_hash") != plan_hash
    except (OSError, ValueError):
        return True


def _manifest(req: Request, planned: Planned, kind: str, jobs: list[Job], results: dict[str, Any], t0: float,
              plan_hash: str, **extra: Any) -> dict[str, Any]:
    p = req.preset
    return manifest(p.model_dump(by_alias=True), seeds=list(p.seed_range), kind=kind, plan_hash=plan_hash,
                    preset=p.name, budgets=budget_table(p), apce_workers_per_run=p.train.apce_workers,
                    parallel_jobs=p.workers, imitation={"available": planned.plan.imitation_available,
                                                        "reason": planned.plan.imitation_reason,
                                                        "hierarchy_global_init": planned.plan.hierarchy_global_init},
                    code_fingerprint=cache.code_fingerprint(), notes=planned.plan.notes,
                    stages=_stage_times(jobs, results), wall_clock_s={
                        "jobs_total": round(sum(float(results.get(j.key, {}).get("wall_s", 0.0)) for j in jobs), 3),
                        "write": round(time.perf_counter() - t0, 3)}, **extra)


def write_fig4(req: Request, planned: Planned, results: dict[str, Any], plan_hash: str) -> None:
    from reproductions import fig4, plots

    t0 = time.perf_counter()
    if req.policies is not None:
        return _write_fig4_shipped(req, planned, results, plan_hash)
    p = req.preset
    folder = req.out / "fig4"
    d, diff = p.fig4.damper, train_difficulty(p, p.fig4.difficulty)
    unavailable = {}
    imit_id = f"global-imitation/{d}/{diff}/s{p.first_seed}"
    if imit_id not in planned.plan.runs:
        unavailable["imitation"] = (planned.plan.imitation_reason if not planned.plan.imitation_available else
                                    f"disabled by preset {p.name!r} (fig4.imitation_arm = false)")
    else:
        errs = [results.get(f"train:{planned.plan.runs[f'global-imitation/{d}/{diff}/s{s}'].key}", {}).get("failed")
                for s in p.seed_range]
        if any(errs):
            unavailable["imitation"] = f"imitation training failed: {next(e for e in errs if e)}"
    written = fig4.write_fig4(folder, planned.plan.runs, p.seed_range, (d, diff), unavailable)
    plots.save(plots.plot_fig4(folder, p.fig4.smooth,
                               f"Fig. 4 (ours, preset {p.name}, trained on {d} {diff}): training curves, mean over "
                               f"{p.seeds} seed(s), band = min–max"), folder / "fig4")
    evals = plots.plot_fig4b_eval(folder, f"Fig. 4b (ours, preset {p.name}, {d} {diff}): noise-free evaluations of "
                                          f"the global policy, mean over {p.seeds} seed(s), band = min–max")
    if evals is not None:
        plots.save(evals, folder / "fig4b_eval")
    fig4_roles = {role for _, methods in fig4.PANELS.values() for _, role in methods} | {"global"}
    keys = {f"train:{r.key}" for r in planned.needed_runs.values()
            if r.damper == d and r.difficulty == diff and r.role in fig4_roles}
    jobs = [j for j in planned.jobs if j.key in keys]
    atomic_write_json(folder / "manifest.json", _manifest(req, planned, "fig4", jobs, results, t0, plan_hash,
                                                          setting={"damper": d, "trained_difficulty": diff},
                                                          episodes_per_arm=written, unavailable=unavailable))


def _write_fig4_shipped(req: Request, planned: Planned, results: dict[str, Any], plan_hash: str) -> None:
    """Fig. 4 from the training curves shipped beside the policies (``DIR/curves/``), no training."""
    from reproductions import fig4, plots
    from reproductions.shipped import copy_curves

    t0 = time.perf_counter()
    p = req.preset
    folder = req.out / "fig4"
    written = copy_curves(req.policies, folder, p.fig4.damper, p.fig4.difficulty)
    plots.save(plots.plot_fig4(folder, p.fig4.smooth,
                               f"Fig. 4 (ours, the training runs of the shipped policies, {p.fig4.damper} "
                               f"{p.fig4.difficulty}): mean over seeds, band = min–max"), folder / "fig4")
    evals = plots.plot_fig4b_eval(folder, "Fig. 4b (ours, shipped global policies): noise-free evaluations")
    if evals is not None:
        plots.save(evals, folder / "fig4b_eval")
    atomic_write_json(folder / "manifest.json", _manifest(req, planned, "fig4", [], results, t0, plan_hash,
                                                          curves=written, source=f"{req.policies}/curves"))


def p_name(req: Request) -> str:
    return req.preset.name + (f", shipped policies of {req.policies}" if req.policies is not None else "")


def write_fig5(req: Request, planned: Planned, results: dict[str, Any], plan_hash: str) -> None:
    from reproductions import fig5, plots

    t0 = time.perf_counter()
    folder = req.out / "fig5"
    paths = [Path(j.kwargs["out_csv"]) for j in planned.trace_jobs if "failed" not in results.get(j.key, {})]
    fig5.write_fig5(folder, paths)
    tasks = fig5.write_tasks(folder, [Path(j.kwargs["out_csv"]) for j in planned.task_jobs
                                      if "failed" not in results.get(j.key, {})])
    if tasks is not None:
        plots.save(plots.plot_fig5_tasks(folder / "tasks.csv", f"Fig. 5, many tasks (ours, preset {p_name(req)}): learned hierarchy, "
                                                f"{req.preset.fig5.tasks} random tasks per wind"), folder / "fig5_tasks")
    p = req.preset
    plots.save(plots.plot_fig5(folder / "trace.csv", f"Fig. 5 (ours, preset {p.name}): {p.fig5.damper} "
                               f"{p.fig5.difficulty}, task seed {planned.fig5_seed}, training seed "
                               f"{p.fig5.training_seed}"), folder / "fig5")
    atomic_write_json(folder / "manifest.json", _manifest(
        req, planned, "fig5", planned.trace_jobs + planned.task_jobs, results, t0, plan_hash,
        episode_seed=planned.fig5_seed,
        wind_speeds_ms={str(b): fig5.wind_speed(b) for b in p.fig5.beaufort}))


def write_table2(req: Request, planned: Planned, results: dict[str, Any], plan_hash: str) -> None:
    from reproductions import paper_values, plots, table2

    t0 = time.perf_counter()
    folder = req.out / "table2"
    episodes = []
    for damper, diff, arch, seed, job in planned.eval_jobs:
        if "failed" in results.get(job.key, {}):
            continue
        for r in table2.read_episode_rows(job.kwargs["out_csv"]):
            episodes.append({"damper": damper, "difficulty": diff, "architecture": arch, "training_seed": seed, **r})
    table2.write_tables(folder, episodes, req.preset.table2.bootstrap)
    paper_copy = folder / "table2_paper_reference.csv"
    from reproductions.paper_values import _text

    atomic_write_text(paper_copy, _text())
    plots.save(plots.plot_table2(folder / "table2.csv", paper_copy,
                                 f"Table 2 (ours, preset {req.preset.name}: mean ± std over {req.preset.seeds} seed(s) × "
                                 f"{req.preset.table2.episodes} episodes) vs paper (reference, hatched)"), folder / "table2")
    atomic_write_json(folder / "manifest.json", _manifest(
        req, planned, "table2", [j for *_, j in planned.eval_jobs], results, t0, plan_hash,
        paper_values_source=paper_values.source(), episodes_per_seed=req.preset.table2.episodes,
        eval_seed=req.preset.table2.eval_seed, max_time_s=req.preset.table2.max_time_s,
        train_difficulty=req.preset.train.train_difficulty))


# --------------------------------------------------------------------------------------------------
# Timings and the paper-preset estimate
# --------------------------------------------------------------------------------------------------
def _unit_rates(jobs: list[Job], results: dict[str, Any]) -> dict[str, float]:
    """Measured seconds per unit (train step / master decision / eval episode) by unit kind."""
    tot: dict[str, list[float]] = {}
    for j in jobs:
        r = results.get(j.key, {})
        secs = r.get("train_wall_s") if j.stage == "train" else (None if (j.ready or r.get("cached")) else r.get("wall_s"))
        if secs is None or not j.units:
            continue
        if j.stage == "train" and j.kwargs.get("config", {}).get("init") == "imitation" and not (j.ready or r.get("cached")):
            init = tot.setdefault("imitation init (per run)", [0.0, 0.0])  # expert data + cloning, before training
            init[0] += max(0.0, float(r.get("wall_s", 0.0)) - float(secs))
            init[1] += 1
        acc = tot.setdefault(j.unit_kind, [0.0, 0.0])
        acc[0] += float(secs)
        acc[1] += j.units
    return {k: v[0] / v[1] for k, v in tot.items() if v[1] > 0}


def estimate(preset: Preset, rates: dict[str, float], cache_dir: Path) -> dict[str, Any]:
    """Estimated wall-clock of ``reproduce all`` with ``preset`` from measured per-unit costs."""
    req = Request(ARTEFACTS, preset, Path("/nonexistent"), cache_dir / "__estimate__")
    settings = sorted(set(table2_settings(preset)) | {(preset.fig5.damper, preset.fig5.difficulty)})
    plan = plan_policies(preset, req.cache_dir, settings, fig4=True)
    needed = needed_run_ids(preset, ARTEFACTS, plan)
    keys, secs, missing = set(), 0.0, set()
    for rid in needed:
        run = plan.runs[rid]
        if run.key in keys:
            continue
        keys.add(run.key)
        kind = f"{run.policy} {'decisions' if run.policy == 'master' else 'steps'}"
        if kind in rates:
            secs += rates[kind] * run.unit_count
        else:
            missing.add(kind)
        if run.config.get("init") == "imitation":
            if "imitation init (per run)" in rates:
                secs += rates["imitation init (per run)"]
            else:
                missing.add("imitation init (per run)")
    t2 = preset.table2
    n_settings = len(table2_settings(preset))
    for kind in ("hierarchical", "single"):
        k = f"eval {kind} episodes"
        if k in rates:
            secs += rates[k] * t2.episodes * preset.seeds * n_settings
        else:
            missing.add(k)
    if t2.scripted_episodes:
        k = "eval scripted episodes"
        secs += rates.get(k, COST_PER_EPISODE["scripted"]) * t2.scripted_episodes * n_settings
    return {"preset": preset.name, "cpu_s": secs, "workers": preset.workers,
            "wall_s": secs / max(1, min(preset.workers, os.cpu_count() or 1)), "missing_rates": sorted(missing),
            "training_runs": len(keys)}


def write_timings(req: Request, planned: Planned, results: dict[str, Any], total_wall: float,
                  stage_wall: dict[str, float]) -> dict[str, Any]:
    from reproductions.cache import write_rows
    from reproductions.preset import load_preset

    rows = []
    for j in planned.jobs:
        r = results.get(j.key, {})
        rows.append({"job": j.label, "stage": j.stage, "units": j.units, "unit_kind": j.unit_kind,
                     "cached": int(bool(j.ready or r.get("cached"))), "wall_s": round(float(r.get("wall_s", 0.0)), 3),
                     "cpu_s": round(float(r.get("cpu_s", 0.0)), 3), "train_wall_s": r.get("train_wall_s", ""),
                     "failed": r.get("failed", "")})
    write_rows(req.out / "timings.csv", ("job", "stage", "units", "unit_kind", "cached", "wall_s", "cpu_s",
                                         "train_wall_s", "failed"), rows)
    rates = _unit_rates(planned.jobs, results)
    shipped_rates: dict[str, float] = {}
    if req.policies is not None:  # nothing was trained: the shipped policies' own runs give the training rates
        from reproductions.shipped import load_index, train_rates

        shipped_rates = {k: v for k, v in train_rates(load_index(req.policies)).items() if k not in rates}
    est = {name: estimate(load_preset(name), {**rates, **shipped_rates}, req.cache_dir) for name in ("quick", "paper")}
    lines = [f"# Timings of `plmr reproduce {'/'.join(req.artefacts)} --preset {req.preset.name}`", "",
             f"Machine: {os.cpu_count()} CPUs. Parallel jobs: {req.preset.workers}; APCE workers per training run: "
             f"{req.preset.train.apce_workers}. Total wall-clock: {total_wall:.1f} s.", "",
             "| Stage | Wall-clock (s) |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in stage_wall.items()]
    lines += ["", "Measured cost per unit (seconds of one single-threaded job; training runs: their own wall-clock):",
              "", "| Unit | s per unit |", "|---|---|"]
    lines += [f"| {k} | {v:.4f} |" for k, v in sorted(rates.items())]
    if shipped_rates:
        lines += ["", f"Training rates of the shipped policies' own runs (`{req.policies}/index.csv`: train wall-clock "
                  "over env steps or decisions; seeds batched in one process share its wall-clock; those runs went "
                  "side by side with other jobs, so these costs are on the high side):", "",
                  "| Unit | s per unit |", "|---|---|"]
        lines += [f"| {k} | {v:.4f} |" for k, v in sorted(shipped_rates.items())]
    lines += ["", "Estimated wall-clock of `reproduce all` from these rates (training cost per step is "
              "learner-bound and scales linearly; evaluation cost per episode depends on how long the learned "
              "policies' episodes last, so it is the least certain part):", ""]
    for name, e in est.items():
        miss = f" (no measured rate for {', '.join(e['missing_rates'])}: left out)" if e["missing_rates"] else ""
        lines.append(f"- preset `{name}`: {e['training_runs']} training runs, about {e['cpu_s'] / 3600:.2f} CPU-hours -> "
                     f"{e['wall_s'] / 3600:.2f} h wall-clock with {e['workers']} parallel jobs on this machine{miss}")
    lines.append("")
    atomic_write_text(req.out / "timings.md", "\n".join(lines))
    return {"rates": rates, "estimates": est}

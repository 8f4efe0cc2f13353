"""Run the reproductions: plan the jobs, run them in parallel with progress and an ETA, write artefacts.

:func:`reproduce` is what ``plmr reproduce`` calls. It

1. plans every training run the requested artefacts need (:func:`reproductions.hierarchy.plan_policies`),
   each with a cache key; a run already in the cache is not trained again;
2. plans the evaluations (Table 2) and the Fig. 5 traces, cached the same way;
3. runs the jobs — training, evaluation, tracing — on ``workers`` processes (1: in this process)
   or, with ``backend="ray"``, as Ray tasks (:mod:`reproductions.ray_backend`),
   each job as soon as the runs it depends on are finished, printing one line per finished job with
   the elapsed time and an estimate of the time left (the initial per-unit costs of the plan, rescaled by
   the jobs measured so far);
4. writes each artefact (``fig4/``, ``fig5/``, ``table2/``), its ``manifest.json`` (preset, seeds,
   versions, commit, wall-clock per stage) and, at the end, ``claims.md``, ``timings.csv`` and
   ``timings.md`` (measured costs and the estimated wall-clock of the paper preset).

**Resume.** Finished training runs and evaluations are always reused from the cache. With
``resume=True`` an interrupted training run continues from its ``resume.pt`` (else it restarts), and
an artefact whose ``manifest.json`` records the same plan hash is not rewritten.

The parts live in their own modules, the data flowing one way (runner -> artefacts -> planning -> jobs):
:mod:`reproductions.planning` (steps 1-2), :mod:`reproductions.jobs` (step 3: scheduler, progress, ETA),
:mod:`reproductions.artefacts` (step 4: writers, manifests, timings). Their names stay importable from here.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.io import config_hash, output_lock
from reproductions import cache
from reproductions.artefacts import _fresh, estimate, p_name, write_fig4, write_fig5, write_table2, write_timings
from reproductions.jobs import BACKENDS, Job, Progress, ReproduceError, _hms, execute
from reproductions.planning import (
    ARTEFACTS,
    COST_PER_EPISODE,
    COST_PER_STEP,
    COST_TRACE,
    IMITATION_EXTRA_S,
    PLANNER_EPISODE_CPU_S,
    Planned,
    Request,
    add_eval_job,
    make_plan,
    needed_run_ids,
    table2_settings,
)
from reproductions.preset import Preset


def _artefacts(artefact: str) -> tuple[str, ...]:
    """The artefacts ``artefact`` names (``all``: every one), or a one-line ReproduceError."""
    artefacts = ARTEFACTS if artefact == "all" else (artefact,)
    if any(a not in ARTEFACTS for a in artefacts):
        raise ReproduceError(f"unknown artefact {artefact!r}: allowed fig4, fig5, table2, all")
    return artefacts


def reproduce(artefact: str, preset: Preset, out: str | Path, *, cache_dir: str | Path | None = None,
              resume: bool = False, quiet: bool = False, policies: str | Path | None = None,
              backend: str = "local", address: str | None = None) -> dict[str, Any]:
    """``plmr reproduce <artefact>``: run what is needed and write the artefacts under ``out``.

    ``policies``: evaluate the shipped policies of that folder (its ``index.csv``) instead of training;
    Fig. 4 then draws the training curves shipped beside them (``curves/``).
    ``backend``: ``local`` (processes of this machine) or ``ray`` (Ray tasks on the cluster at ``address``,
    None: a local Ray; :mod:`reproductions.ray_backend`). Both write the same artefacts and cache."""
    artefacts = _artefacts(artefact)
    if backend not in BACKENDS:
        raise ReproduceError(f"unknown backend {backend!r}: allowed {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ReproduceError(f"--address {address!r} needs --backend ray (allowed only with the Ray backend)")
    if backend == "ray":
        from reproductions.ray_backend import require_ray

        require_ray()  # before any planning: one line saying how to install it
    out = Path(out)
    cache_dir = Path(cache_dir) if cache_dir is not None else out / "cache"
    req = Request(artefacts, preset, out, cache_dir, resume, quiet, Path(policies) if policies is not None else None,
                  seed_batch=backend != "ray")  # a Ray task's run folders reach the driver only as its result
    backend_opts = {"backend": backend, "address": address}
    t_start = time.perf_counter()
    # the imitation expert (agents.expert) caches its datasets under $PLMR_CACHE_DIR: keep them with ours
    # (set before any worker process starts, so the workers inherit it)
    expert_env = os.environ.get("PLMR_CACHE_DIR")
    os.environ["PLMR_CACHE_DIR"] = expert_env or str(cache_dir)  # agents.expert adds its own expert/ folder
    try:
        return _reproduce(req, artefacts, t_start, **backend_opts)
    finally:
        if expert_env is None:
            os.environ.pop("PLMR_CACHE_DIR", None)


def describe_plan(artefact: str, preset: Preset, out: str | Path, *, cache_dir: str | Path | None = None,
                  policies: str | Path | None = None) -> list[str]:
    """``plmr reproduce --dry-run``: what ``reproduce`` would run, and its first estimate; nothing is written.

    One line per kind of job (count, units, cached ones) and the estimated CPU and wall-clock time from the
    plan's per-unit costs (:data:`reproductions.planning.COST_PER_STEP`, measured on this 2-core machine)."""
    artefacts = _artefacts(artefact)
    out = Path(out)
    req = Request(artefacts, preset, out, Path(cache_dir) if cache_dir is not None else out / "cache",
                  policies=Path(policies) if policies is not None else None, dry_run=True)
    try:
        planned = make_plan(req)
    except ValueError as exc:
        raise ReproduceError(str(exc)) from None
    kinds: dict[str, list[float]] = {}
    batches = [j for j in planned.jobs if j.is_batch]
    for job in planned.jobs:
        kind = {"train": f"train {job.unit_kind}", "eval": job.unit_kind}.get(job.stage, "Fig. 5 traces")
        acc = kinds.setdefault(kind, [0, 0, 0, 0.0])
        acc[0] += not job.is_batch  # a seed batch's cost is counted once, its seeds as the runs they are
        acc[1] += job.units
        acc[2] += job.ready
        acc[3] += 0.0 if job.ready else job.cost
    cpu = sum(v[3] for v in kinds.values())
    workers = min(preset.workers, os.cpu_count() or 1)
    lines = [f"{'/'.join(artefacts)} with preset {preset.name!r}: {len(planned.jobs)} jobs, {preset.seeds} seed(s), "
             f"{preset.workers} parallel job(s)"]
    lines += [f"  {k}: {int(n)} job(s)" + (f", {int(u):,} in all" if u else "") + f", {int(c)} cached, ~{_hms(sec)} CPU"
              + (f", {n_b} seed batch(es)" if (n_b := sum(f"train {b.unit_kind}" == k for b in batches)) else "")
              for k, (n, u, c, sec) in sorted(kinds.items())]
    lines.append(f"first estimate: ~{cpu / 3600:.1f} CPU-hours, ~{_hms(cpu / max(1, workers))} wall-clock with "
                 f"{workers} job(s) at a time (per-unit costs measured on a 2-core machine; nothing was run)")
    imitating = [j.kwargs["config"] for j in planned.jobs
                 if j.stage == "train" and j.kwargs.get("config", {}).get("init") == "imitation" and not j.ready]
    if imitating:
        episodes = max(int(c["imitation"]["episodes"]) for c in imitating)  # a TrainConfig dump has them all
        lo, hi = (episodes * s / 60 for s in PLANNER_EPISODE_CPU_S)
        lines.append(f"  not in it: the imitation expert's data set and forest, built once per setting unless cached "
                     f"({episodes} planner episodes: ~{lo:.0f}-{hi:.0f} CPU-minutes); its cloning and DAgger are "
                     f"({IMITATION_EXTRA_S:.0f} s per run)")
    return lines


def _reproduce(req: Request, artefacts: tuple[str, ...], t_start: float, backend: str = "local",
               address: str | None = None) -> dict[str, Any]:
    preset, out, cache_dir, resume, quiet = req.preset, req.out, req.cache_dir, req.resume, req.quiet
    with output_lock(out):
        cache.ensure_cache_dir(cache_dir)
        t = time.perf_counter()
        try:
            planned = make_plan(req)
        except ValueError as exc:  # reproductions.shipped.ShippedError: the shipped policies do not serve the request
            raise ReproduceError(str(exc)) from None
        stage_wall = {"plan": time.perf_counter() - t}
        stage_of = {"fig5": ("trace",), "table2": ("eval",)}

        def plan_hash(a: str) -> str:  # what artefact ``a`` is built from (its jobs' cache keys)
            if a == "fig4" and req.policies is not None:  # the shipped curves themselves
                keys = sorted(f"{f.relative_to(req.policies)}:{f.stat().st_size}" for f in req.policies.glob("curves/**/*.csv"))
            elif a == "fig4":
                keys = sorted({f"train:{planned.plan.runs[r].key}" for r in needed_run_ids(preset, ("fig4",), planned.plan)})
            else:
                keys = sorted(j.key for j in planned.jobs if j.stage in stage_of[a])
            return config_hash({"preset": preset.model_dump(by_alias=True), "artefact": a, "jobs": keys,
                                "fig5_seed": planned.fig5_seed if a == "fig5" else None})
        progress = Progress(planned.jobs, preset.workers, quiet)
        n_train = sum(j.stage == "train" and not j.is_batch for j in planned.jobs)
        n_cached = sum(j.ready for j in planned.jobs)
        progress.say(f"{'/'.join(artefacts)} with preset {preset.name!r}: {len(planned.jobs)} jobs ({n_train} training "
                     f"runs, {n_cached} already cached), {preset.seeds} seed(s), "
                     f"{'Ray tasks' if backend == 'ray' else f'{preset.workers} parallel job(s)'}; "
                     f"first estimate {_hms(progress.eta([j.key for j in planned.jobs]))}; cache {cache_dir}")
        for note in planned.plan.notes:
            progress.say(f"note: {note}")
        t = time.perf_counter()
        results = execute(planned.jobs, preset.workers, progress, backend=backend, address=address, resume=resume)
        for stage in ("train", "eval", "trace"):
            stage_wall[f"jobs: {stage} (sum of job wall-clocks)"] = sum(
                float(results.get(j.key, {}).get("wall_s", 0.0)) for j in planned.jobs if j.stage == stage)
        stage_wall["jobs (elapsed)"] = time.perf_counter() - t
        writers: dict[str, Callable[..., None]] = {"fig4": write_fig4, "fig5": write_fig5, "table2": write_table2}
        for a in artefacts:
            t = time.perf_counter()
            if _fresh(out / a, plan_hash(a), resume):
                writers[a](req, planned, results, plan_hash(a))
                progress.say(f"wrote {out / a}/ in {time.perf_counter() - t:.1f} s")
            else:
                progress.say(f"{out / a}/ is up to date (resume): not rewritten")
            stage_wall[f"write {a}"] = time.perf_counter() - t
        from reproductions.claims import write_claims

        t = time.perf_counter()
        claims = write_claims(out, preset.name, planned.plan.notes)
        stage_wall["claims"] = time.perf_counter() - t
        total = time.perf_counter() - t_start
        timing = write_timings(req, planned, results, total, stage_wall)
        progress.say(f"done in {_hms(total)}: " + ", ".join(f"{c.cid} {c.verdict}" for c in claims))
    return {"wall_s": total, "stage_wall_s": stage_wall, "claims": {c.cid: c.verdict for c in claims},
            "timing": timing, "out": str(out)}


__all__ = [  # this module's own, and those of the modules it is made of (importable from here as before)
    "reproduce", "describe_plan",
    "ARTEFACTS", "COST_PER_EPISODE", "COST_PER_STEP", "COST_TRACE", "IMITATION_EXTRA_S", "Planned", "Request",
    "add_eval_job", "make_plan", "needed_run_ids", "table2_settings",  # reproductions.planning
    "Job", "Progress", "ReproduceError", "execute",  # reproductions.jobs
    "estimate", "p_name", "write_fig4", "write_fig5", "write_table2", "write_timings",  # reproductions.artefacts
]

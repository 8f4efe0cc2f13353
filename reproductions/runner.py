"""Run the reproductions: plan the jobs, run them in parallel with progress and an ETA, write artefacts.

:func:`reproduce` is what ``plmr reproduce`` calls. It

1. plans every training run the requested artefacts need (:func:`reproductions.hierarchy.plan_policies`),
   each with a cache key; a run already in the cache is not trained again;
2. plans the evaluations (Table 2) and the Fig. 5 traces, cached the same way;
3. runs the jobs — training, evaluation, tracing — on ``workers`` processes (1: in this process),
   each job as soon as the runs it depends on are finished, printing one line per finished job with
   the elapsed time and an estimate of the time left (the initial per-step costs below, rescaled by
   the jobs measured so far);
4. writes each artefact (``fig4/``, ``fig5/``, ``table2/``), its ``manifest.json`` (preset, seeds,
   versions, commit, wall-clock per stage) and, at the end, ``claims.md``, ``timings.csv`` and
   ``timings.md`` (measured costs and the estimated wall-clock of the paper preset).

**Resume.** Finished training runs and evaluations are always reused from the cache. With
``resume=True`` an interrupted training run continues from its ``resume.pt`` (else it restarts), and
an artefact whose ``manifest.json`` records the same plan hash is not rewritten.
"""
from __future__ import annotations

import importlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.io import atomic_write_json, atomic_write_text, config_hash, manifest, output_lock
from reproductions import cache
from reproductions.hierarchy import SUB_POLICIES, Plan, PolicyRun, budget_table, plan_policies, train_difficulty
from reproductions.preset import Preset

ARTEFACTS = ("fig4", "fig5", "table2")
#: initial cost guesses (CPU seconds per unit) for the ETA, replaced by measurements as jobs finish
COST_PER_STEP = {"global": 0.009, "approach": 0.009, "tighten": 0.009, "single": 0.009, "master": 0.03}
COST_PER_EPISODE = {"hierarchical": 0.6, "oracle": 0.6, "single": 0.6, "scripted": 4.0}
COST_TRACE = {"hierarchical": 1.5, "scripted reference": 6.0}
IMITATION_EXTRA_S = 240.0  # expert dataset (once per damper), cloning and DAgger (per seed)


class ReproduceError(RuntimeError):
    """A job failed or the request is impossible; one line naming the job."""


@dataclass
class Job:
    key: str
    label: str
    stage: str  #: train, eval, trace
    fn: str  #: "module:function", resolved in the worker
    kwargs: dict[str, Any]
    deps: tuple[str, ...] = ()
    cost: float = 1.0  #: estimated CPU seconds (for the ETA)
    ready: bool = False  #: its result is already cached (runs in-process, instantly)
    optional: bool = False  #: a failure is recorded, not raised (dependants are skipped)
    units: int = 0
    unit_kind: str = ""


def _call(fn: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    mod, name = fn.split(":")
    return getattr(importlib.import_module(mod), name)(**kwargs)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


# --------------------------------------------------------------------------------------------------
# Progress and execution
# --------------------------------------------------------------------------------------------------
class Progress:
    """One line per finished job: count, label, duration, elapsed, ETA (stderr)."""

    def __init__(self, jobs: list[Job], workers: int, quiet: bool) -> None:
        self.total = len(jobs)
        self.est = {j.key: (0.0 if j.ready else j.cost) for j in jobs}
        self.done_est = self.done_actual = 0.0
        self.n_done = 0
        self.workers = max(1, workers)
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def eta(self, remaining_keys: list[str]) -> float:
        remaining = sum(self.est[k] for k in remaining_keys)
        factor = self.done_actual / self.done_est if self.done_est > 1.0 else 1.0
        return remaining * factor / min(self.workers, max(1, len(remaining_keys)))

    def finished(self, job: Job, result: dict[str, Any] | None, remaining: list[str], failed: str = "") -> None:
        self.n_done += 1
        wall = float((result or {}).get("wall_s", 0.0))
        if not job.ready and not (result or {}).get("cached"):
            self.done_est += job.cost
            self.done_actual += wall  # wall-clock: what the user waits for (CPU time hides contention)
        if self.quiet:
            return
        state = f"FAILED ({failed})" if failed else ("cached" if job.ready or (result or {}).get("cached") else f"{wall:6.1f} s")
        el = time.perf_counter() - self.t0
        print(f"plmr reproduce: [{self.n_done:>3}/{self.total}] {job.label:<46} {state:<10} "
              f"elapsed {_hms(el)}  ETA {_hms(self.eta(remaining))}", file=sys.stderr, flush=True)

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"plmr reproduce: {text}", file=sys.stderr, flush=True)


def _hms(s: float) -> str:
    s = int(round(max(0.0, s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def execute(jobs: list[Job], workers: int, progress: Progress) -> dict[str, dict[str, Any]]:
    """Run ``jobs`` respecting their deps; cached ones in-process, the rest on ``workers`` processes."""
    by_key = {j.key: j for j in jobs}
    results: dict[str, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    pending = list(by_key)
    running: dict[Future, Job] = {}
    pool = None
    if workers > 1 and any(not j.ready for j in jobs):
        import multiprocessing as mp

        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"),
                                   initializer=_init_worker)
    else:
        _init_worker()

    def finish(job: Job, result: dict[str, Any] | None, error: str = "") -> None:
        if error:
            failed[job.key] = error
        else:
            results[job.key] = result or {}
        remaining = [k for k in pending] + [j.key for j in running.values()]
        progress.finished(job, result, remaining, error)

    def settle(job: Job, outcome: Callable[[], dict[str, Any]]) -> None:
        """Finish ``job`` with what ``outcome()`` returns; an optional job's exception is its error."""
        try:
            result = outcome()
        except Exception as exc:  # noqa: BLE001
            if not job.optional:
                raise ReproduceError(f"{job.label} failed: {type(exc).__name__}: {exc}") from exc
            finish(job, None, f"{type(exc).__name__}: {exc}")
        else:
            finish(job, result)

    try:
        while pending or running:
            progressed = False
            for key in list(pending):
                job = by_key[key]
                if any(d in failed for d in job.deps):
                    pending.remove(key)
                    finish(job, None, f"needs {next(d for d in job.deps if d in failed)}")
                    progressed = True
                    continue
                if not all(d in results for d in job.deps):
                    continue
                if job.ready or pool is None:
                    pending.remove(key)
                    settle(job, lambda job=job: _call(job.fn, job.kwargs))
                    progressed = True
                elif len(running) < workers:
                    pending.remove(key)
                    running[pool.submit(_call, job.fn, job.kwargs)] = job
                    progressed = True
            if running and not progressed:
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in done:
                    settle(running.pop(fut), fut.result)
            elif not running and not progressed and pending:
                raise ReproduceError(f"jobs with unmet dependencies: {', '.join(pending[:3])}")
    finally:
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
    for key, err in failed.items():
        results[key] = {"failed": err}
    return results


# --------------------------------------------------------------------------------------------------
# Planning
# --------------------------------------------------------------------------------------------------
@dataclass
class Request:
    artefacts: tuple[str, ...]
    preset: Preset
    out: Path
    cache_dir: Path
    resume: bool = False
    quiet: bool = False
    policies: Path | None = None  #: evaluate these shipped policies (reproductions.shipped) instead of training


@dataclass
class Planned:
    plan: Plan
    jobs: list[Job]
    needed_runs: dict[str, PolicyRun]
    eval_jobs: list[tuple[str, str, str, int, Job]] = field(default_factory=list)  # damper, diff, arch, seed, job
    trace_jobs: list[Job] = field(default_factory=list)
    task_jobs: list[Job] = field(default_factory=list)  #: Fig. 5's many-task panel
    fig5_seed: int = 0


def table2_settings(preset: Preset) -> list[tuple[str, str]]:
    return [(d, diff) for d in preset.table2.dampers for diff in preset.table2.difficulties]


def needed_run_ids(preset: Preset, artefacts: tuple[str, ...], plan: Plan) -> list[str]:
    ids: list[str] = []
    seeds = range(preset.seeds)
    if "fig4" in artefacts:
        d, diff = preset.fig4.damper, train_difficulty(preset, preset.fig4.difficulty)
        for s in seeds:
            ids += [f"{role}/{d}/{diff}/s{s}" for role in ("master-ddqn", "master-dqn", "approach", "tighten")]
            ids += [f"{role}/{d}/{diff}/s{s}" for role in ("global-plain", "global-imitation")
                    if f"{role}/{d}/{diff}/s{s}" in plan.runs]
    if "fig5" in artefacts:
        d, diff = preset.fig5.damper, train_difficulty(preset, preset.fig5.difficulty)
        ids.append(f"master-ddqn/{d}/{diff}/s{preset.fig5.training_seed}")
    if "table2" in artefacts:
        for d, diff0 in table2_settings(preset):
            diff = train_difficulty(preset, diff0)
            for s in seeds:
                ids += [f"master-ddqn/{d}/{diff}/s{s}", f"single/{d}/{diff}/s{s}"]
    out: list[str] = []

    def add(rid: str) -> None:
        if rid in out:
            return
        for dep in plan.runs[rid].deps:
            add(dep)
        out.append(rid)

    for rid in ids:
        add(rid)
    return out


def _hier_paths(plan: Plan, damper: str, diff: str, seed: int) -> tuple[dict[str, str], dict[str, str]]:
    master = plan.runs[f"master-ddqn/{damper}/{diff}/s{seed}"]
    paths = {"master": str(master.agent_path)}
    keys = {"master": master.key}
    for name in SUB_POLICIES:
        r = plan.runs[f"{name}/{damper}/{diff}/s{seed}"]
        paths[name], keys[name] = str(r.agent_path), r.key
    return paths, keys


def _plan_shipped(req: Request) -> Planned:
    """Table 2 / Fig. 5 jobs over the shipped policies of ``req.policies``: evaluation only."""
    from reproductions import shipped

    planned = Planned(Plan(), [], {})
    if "table2" in req.artefacts:
        shipped.table2_jobs(req, planned, add_eval_job)
        _plan_scripted_reference(req, planned)
    if "fig5" in req.artefacts:
        paths = shipped.fig5_paths(req)
        _plan_fig5(req, planned, paths, shipped.key_of_paths(paths), ())
    return planned


def add_eval_job(req: Request, planned: Planned, arch: str, damper: str, difficulty: str, seed: int,
                 paths: dict[str, str], keys: dict[str, str], deps: tuple[str, ...] = ()) -> Job:
    """One Table 2 evaluation job of architecture ``arch`` (cached by ``keys``, the policies' cache keys)."""
    from reproductions.table2 import ARCH_KIND, eval_spec

    t2 = req.preset.table2
    kind = ARCH_KIND[arch]
    spec = eval_spec(kind, damper, difficulty, t2.episodes, t2.eval_seed, t2.max_time_s, keys)
    path = cache.eval_path(req.cache_dir, kind, cache.eval_key(spec))
    job = Job(f"eval:{path.name}", f"eval {arch} {damper}/{difficulty} seed {seed}", "eval",
              "reproductions.table2:eval_job",
              {"kind": kind, "damper": damper, "difficulty": difficulty, "episodes": t2.episodes,
               "eval_seed": t2.eval_seed, "max_time_s": t2.max_time_s, "paths": paths, "out_csv": str(path)},
              deps, t2.episodes * COST_PER_EPISODE[kind] * min(1.0, t2.max_time_s / 100.0),
              path.is_file(), units=t2.episodes, unit_kind=f"eval {kind} episodes")
    planned.jobs.append(job)
    planned.eval_jobs.append((damper, difficulty, arch, seed, job))
    return job


def _plan_scripted_reference(req: Request, planned: Planned) -> None:
    from reproductions.table2 import eval_spec

    preset, t2 = req.preset, req.preset.table2
    if t2.scripted_episodes <= 0:
        return
    for damper, diff0 in table2_settings(preset):
        spec = eval_spec("scripted", damper, diff0, t2.scripted_episodes, t2.eval_seed, t2.max_time_s, {},
                         preset.train.interface)
        path = cache.eval_path(req.cache_dir, "scripted", cache.eval_key(spec))
        job = Job(f"eval:{path.name}", f"eval scripted reference {damper}/{diff0}", "eval",
                  "reproductions.table2:eval_job",
                  {"kind": "scripted", "damper": damper, "difficulty": diff0, "episodes": t2.scripted_episodes,
                   "eval_seed": t2.eval_seed, "max_time_s": t2.max_time_s, "paths": {}, "out_csv": str(path),
                   "interface": preset.train.interface},
                  (), t2.scripted_episodes * COST_PER_EPISODE["scripted"], path.is_file(),
                  units=t2.scripted_episodes, unit_kind="eval scripted episodes")
        planned.jobs.append(job)
        planned.eval_jobs.append((damper, diff0, "scripted reference", 0, job))


def make_plan(req: Request) -> Planned:
    if req.policies is not None:
        return _plan_shipped(req)
    preset = req.preset
    settings = sorted(set(table2_settings(preset)) | {(preset.fig5.damper, preset.fig5.difficulty)})
    plan = plan_policies(preset, req.cache_dir, settings, fig4=True)
    needed = needed_run_ids(preset, req.artefacts, plan)
    jobs: list[Job] = []
    key_of: dict[str, str] = {}
    seen: dict[str, Job] = {}
    needed_keys = {plan.runs[r].key for r in needed}
    for rid in needed:
        run = plan.runs[rid]
        jkey = f"train:{run.key}"
        key_of[rid] = jkey
        if jkey in seen:
            continue
        deps = tuple(f"train:{plan.runs[d].key}" for d in run.deps)
        if run.config.get("init") == "imitation" and run.seed > 0:
            # the expert's dataset and forest are shared by every seed of a setting: let seed 0 build them
            # first instead of two processes planning the same 100 expert episodes side by side
            first = next((r for r in plan.runs.values() if r.config.get("init") == "imitation" and r.seed == 0
                          and (r.damper, r.difficulty) == (run.damper, run.difficulty)), None)
            if first is not None and first.key != run.key and first.key in needed_keys:
                deps += (f"train:{first.key}",)
        unit_cost = COST_PER_STEP[run.policy]
        cost = run.unit_count * unit_cost + (IMITATION_EXTRA_S if run.config.get("init") == "imitation" else 0.0)
        job = Job(jkey, f"train {run.role} {run.damper}/{run.difficulty} seed {run.seed}", "train",
                  "reproductions.cache:train_cached",
                  {"config": run.config, "folder": str(run.folder), "resume": req.resume},
                  deps, cost, cache.is_finished(run.folder),
                  optional=(run.role == "global-imitation" and plan.hierarchy_global_init != "imitation"),
                  units=run.unit_count, unit_kind=f"{run.policy} {'decisions' if run.policy == 'master' else 'steps'}")
        seen[jkey] = job
        jobs.append(job)
    planned = Planned(plan, jobs, {rid: plan.runs[rid] for rid in needed})
    if "table2" in req.artefacts:
        for damper, diff0 in table2_settings(preset):
            diff = train_difficulty(preset, diff0)
            for seed in range(preset.seeds):
                paths, keys = _hier_paths(plan, damper, diff, seed)
                single = plan.runs[f"single/{damper}/{diff}/s{seed}"]
                hier_deps = tuple(key_of[f"{r}/{damper}/{diff}/s{seed}"] for r in ("master-ddqn", *SUB_POLICIES))
                for arch, p, k, deps in (
                        ("hierarchical", paths, keys, hier_deps),
                        ("oracle master", paths, keys, hier_deps),
                        ("single-policy", {"single": str(single.agent_path)}, {"single": single.key},
                         (key_of[f"single/{damper}/{diff}/s{seed}"],))):
                    add_eval_job(req, planned, arch, damper, diff0, seed, p, k, deps)
        _plan_scripted_reference(req, planned)
    if "fig5" in req.artefacts:
        f5 = preset.fig5
        diff = train_difficulty(preset, f5.difficulty)
        paths, keys = _hier_paths(plan, f5.damper, diff, f5.training_seed)
        deps = tuple(key_of[f"{r}/{f5.damper}/{diff}/s{f5.training_seed}"] for r in ("master-ddqn", *SUB_POLICIES))
        _plan_fig5(req, planned, paths, keys, deps)
    return planned


def _plan_fig5(req: Request, planned: Planned, paths: dict[str, str], keys: dict[str, str],
               deps_hier: tuple[str, ...]) -> None:
    """Fig. 5's trace jobs for the hierarchy at ``paths`` (cache ``keys``, after jobs ``deps_hier``)."""
    from reproductions.fig5 import common_task_seed

    f5 = req.preset.fig5
    angle = math.radians(f5.wind_angle_deg)
    spec = {"damper": f5.damper, "difficulty": f5.difficulty, "levels": f5.beaufort, "angle": angle,
            "seed0": f5.episode_seed}
    seed_file = req.cache_dir / "fig5" / f"task-{cache.eval_key(spec)}.json"
    if seed_file.is_file():
        task_seed = int(json.loads(seed_file.read_text())["episode_seed"])
    else:
        task_seed = common_task_seed(f5.damper, f5.difficulty, list(f5.beaufort), angle, f5.episode_seed)
        atomic_write_json(seed_file, {"episode_seed": task_seed, **spec})
    planned.fig5_seed = task_seed
    agents = ["hierarchical"] + (["scripted reference"] if f5.scripted_reference else [])
    for agent in agents:
        for level in f5.beaufort:
            tspec = {"agent": agent, "damper": f5.damper, "difficulty": f5.difficulty, "level": level, "angle": angle,
                     "seed": task_seed, "policies": keys if agent == "hierarchical" else {}}
            path = req.cache_dir / "fig5" / f"{agent.split()[0]}-{cache.eval_key(tspec)}.csv"
            deps = deps_hier if agent == "hierarchical" else ()
            job = Job(f"trace:{path.name}", f"fig5 {agent} Beaufort {level}", "trace", "reproductions.fig5:trace_job",
                      {"agent": agent, "damper": f5.damper, "difficulty": f5.difficulty, "beaufort": level,
                       "wind_angle": angle, "episode_seed": task_seed,
                       "paths": paths if agent == "hierarchical" else {}, "out_csv": str(path)},
                      deps, COST_TRACE[agent], path.is_file())
            planned.jobs.append(job)
            planned.trace_jobs.append(job)
    if f5.tasks > 0:  # the many-task panel (random start, random target) of the learned hierarchy
        for level in f5.beaufort:
            tspec = {"tasks": f5.tasks, "damper": f5.damper, "difficulty": f5.difficulty, "level": level,
                     "seed0": f5.episode_seed, "policies": keys}
            path = req.cache_dir / "fig5" / f"tasks-{cache.eval_key(tspec)}.csv"
            job = Job(f"tasks:{path.name}", f"fig5 {f5.tasks} tasks Beaufort {level}", "trace",
                      "reproductions.fig5:tasks_job",
                      {"damper": f5.damper, "difficulty": f5.difficulty, "beaufort": level, "wind_angle": angle,
                       "seed0": f5.episode_seed, "tasks": f5.tasks, "paths": paths, "out_csv": str(path)},
                      deps_hier, f5.tasks * COST_TRACE["hierarchical"], path.is_file())
            planned.jobs.append(job)
            planned.task_jobs.append(job)


# --------------------------------------------------------------------------------------------------
# Artefact writers
# --------------------------------------------------------------------------------------------------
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
    return manifest(p.model_dump(by_alias=True), seeds=list(range(p.seeds)), kind=kind, plan_hash=plan_hash,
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
    imit_id = f"global-imitation/{d}/{diff}/s0"
    if imit_id not in planned.plan.runs:
        unavailable["imitation"] = (planned.plan.imitation_reason if not planned.plan.imitation_available else
                                    f"disabled by preset {p.name!r} (fig4.imitation_arm = false)")
    else:
        errs = [results.get(f"train:{planned.plan.runs[f'global-imitation/{d}/{diff}/s{s}'].key}", {}).get("failed")
                for s in range(p.seeds)]
        if any(errs):
            unavailable["imitation"] = f"imitation training failed: {next(e for e in errs if e)}"
    written = fig4.write_fig4(folder, planned.plan.runs, p.seeds, (d, diff), unavailable)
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
        if j.stage == "train" and j.kwargs["config"].get("init") == "imitation" and not (j.ready or r.get("cached")):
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
    est = {name: estimate(load_preset(name), rates, req.cache_dir) for name in ("quick", "paper")}
    lines = [f"# Timings of `plmr reproduce {'/'.join(req.artefacts)} --preset {req.preset.name}`", "",
             f"Machine: {os.cpu_count()} CPUs. Parallel jobs: {req.preset.workers}; APCE workers per training run: "
             f"{req.preset.train.apce_workers}. Total wall-clock: {total_wall:.1f} s.", "",
             "| Stage | Wall-clock (s) |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in stage_wall.items()]
    lines += ["", "Measured cost per unit (seconds of one single-threaded job; training runs: their own wall-clock):",
              "", "| Unit | s per unit |", "|---|---|"]
    lines += [f"| {k} | {v:.4f} |" for k, v in sorted(rates.items())]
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


# --------------------------------------------------------------------------------------------------
def reproduce(artefact: str, preset: Preset, out: str | Path, *, cache_dir: str | Path | None = None,
              resume: bool = False, quiet: bool = False, policies: str | Path | None = None) -> dict[str, Any]:
    """``plmr reproduce <artefact>``: run what is needed and write the artefacts under ``out``.

    ``policies``: evaluate the shipped policies of that folder (its ``index.csv``) instead of training;
    Fig. 4 then draws the training curves shipped beside them (``curves/``)."""
    artefacts = ARTEFACTS if artefact == "all" else (artefact,)
    if any(a not in ARTEFACTS for a in artefacts):
        raise ReproduceError(f"unknown artefact {artefact!r}: allowed fig4, fig5, table2, all")
    out = Path(out)
    cache_dir = Path(cache_dir) if cache_dir is not None else out / "cache"
    req = Request(artefacts, preset, out, cache_dir, resume, quiet, Path(policies) if policies is not None else None)
    t_start = time.perf_counter()
    # the imitation expert (agents.expert) caches its datasets under $PLMR_CACHE_DIR: keep them with ours
    # (set before any worker process starts, so the workers inherit it)
    expert_env = os.environ.get("PLMR_CACHE_DIR")
    os.environ["PLMR_CACHE_DIR"] = expert_env or str(cache_dir)  # agents.expert adds its own expert/ folder
    try:
        return _reproduce(req, artefacts, t_start)
    finally:
        if expert_env is None:
            os.environ.pop("PLMR_CACHE_DIR", None)


def _reproduce(req: Request, artefacts: tuple[str, ...], t_start: float) -> dict[str, Any]:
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
        n_train = sum(j.stage == "train" for j in planned.jobs)
        n_cached = sum(j.ready for j in planned.jobs)
        progress.say(f"{'/'.join(artefacts)} with preset {preset.name!r}: {len(planned.jobs)} jobs ({n_train} training "
                     f"runs, {n_cached} already cached), {preset.seeds} seed(s), {preset.workers} parallel job(s); "
                     f"first estimate {_hms(progress.eta([j.key for j in planned.jobs]))}; cache {cache_dir}")
        for note in planned.plan.notes:
            progress.say(f"note: {note}")
        t = time.perf_counter()
        results = execute(planned.jobs, preset.workers, progress)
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


__all__ = ["ARTEFACTS", "ReproduceError", "estimate", "make_plan", "reproduce"]

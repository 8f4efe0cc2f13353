"""The plan of ``plmr reproduce``: which training runs, evaluations and traces the requested artefacts need.

:func:`make_plan` turns a :class:`Request` into a :class:`Planned`: every training run the artefacts need
(:func:`reproductions.hierarchy.plan_policies`), the Table 2 evaluations and the Fig. 5 traces, each a
:class:`~reproductions.jobs.Job` with its cache key (a job whose result is cached is marked ``ready``),
its dependencies and an estimated cost for the ETA (the guesses below).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from agents.io import atomic_write_json, config_hash
from reproductions import cache
from reproductions.hierarchy import SUB_POLICIES, Plan, PolicyRun, plan_policies, train_difficulty
from reproductions.jobs import BATCH_PREFIX, Job
from reproductions.preset import Preset

ARTEFACTS = ("fig4", "fig5", "table2")
#: initial cost guesses (CPU seconds per unit) for the ETA, replaced by measurements as jobs finish: the paper
#: preset's runs on FD-5 low (twenty-fifth session, seeds 10 and 11 one by one, 3-4 jobs on this 2-core machine, so
#: on the high side: approach 4.0, tightening 3.7-5.2, single 4.2 ms per step, master 10-12 ms per decision; the
#: global's ensemble of three 754-927 s with its members' cloning, which IMITATION_EXTRA_S holds)
COST_PER_STEP = {"global": 0.011, "approach": 0.004, "tighten": 0.0045, "single": 0.0045, "master": 0.012}
#: evaluation episodes of the shipped policies (make reproduce, cold, idle machine, seventeenth session; a freshly
#: trained policy's episodes may last longer or shorter); the scripted reference's: 100 in 11.8 s in the paper
#: preset's FD-5 low run of the twenty-fifth session
COST_PER_EPISODE = {"hierarchical": 0.11, "oracle": 0.14, "single": 0.38, "scripted": 0.15}
COST_TRACE = {"hierarchical": 1.5, "scripted reference": 6.0}
#: seed-env-steps/s of a seed batch against its seeds one by one (docs/seed_batch.md: 1.4-1.6 for 3 seeds)
SEED_BATCH_SPEEDUP = 1.4
IMITATION_EXTRA_S = 180.0  # cloning and DAgger per run or ensemble member (that run: 251-309 s per member in all)
#: CPU seconds per planner episode of the imitation expert's data set D (800 episodes: ~20-60 CPU-minutes)
PLANNER_EPISODE_CPU_S = (1.5, 4.5)


@dataclass
class Request:
    artefacts: tuple[str, ...]
    preset: Preset
    out: Path
    cache_dir: Path
    resume: bool = False
    quiet: bool = False
    policies: Path | None = None  #: evaluate these shipped policies (reproductions.shipped) instead of training
    dry_run: bool = False  #: plan only: write nothing (not even Fig. 5's cached task seed)
    seed_batch: bool = True  #: train a policy's seeds in one process where they can be (not with the Ray backend)


@dataclass
class Planned:
    plan: Plan
    jobs: list[Job]
    needed_runs: dict[str, PolicyRun]
    eval_jobs: list[tuple[str, str, str, int, Job]] = field(default_factory=list)  # damper, diff, arch, seed, job
    trace_jobs: list[Job] = field(default_factory=list)
    task_jobs: list[Job] = field(default_factory=list)  #: Fig. 5's many-task panel
    fig5_seed: int = 0


def _batch_group(job: Job, run: PolicyRun) -> str | None:
    """The group of training jobs ``job`` can share a seed batch with (``agents.seed_batch_run``), or None: same
    role, setting and config but for the seed's own fields; an ensemble, expert data (imitation, TD3+BC) and
    several APCE workers train seed by seed."""
    from agents.run_config import ConfigError, TrainConfig
    from agents.seed_batch_run import PER_SEED_FIELDS, check_batchable

    cfg = run.config
    if job.ready or int(cfg.get("ensemble", 1)) != 1 or cfg.get("init", "none") != "none":
        return None
    try:
        check_batchable(TrainConfig.model_validate(cfg), [run.seed])
    except ConfigError:
        return None
    rest = {k: v for k, v in cfg.items() if k not in PER_SEED_FIELDS}
    return config_hash({"role": run.role, "damper": run.damper, "difficulty": run.difficulty, "config": rest})


def batch_seeds(jobs: list[Job], run_of: dict[str, PolicyRun]) -> list[Job]:
    """``jobs`` with the training runs that differ only in their seed (:func:`_batch_group`) trained as one seed
    batch each (``reproductions.cache:train_batch_cached``, issue 17): the batch job takes the runs' deps; each run
    keeps its job, now reading its folder after the batch (``batch_member``), so nothing that uses a run's result
    changes. A group of one stays a job of its own."""
    groups: dict[str, list[Job]] = {}
    for job in jobs:
        run = run_of.get(job.key) if job.stage == "train" else None
        group = _batch_group(job, run) if run is not None else None
        if group is not None:
            groups.setdefault(group, []).append(job)
    out: list[Job] = []
    batched = {j.key: members for members in groups.values() if len(members) > 1 for j in members}
    emitted: set[str] = set()
    for job in jobs:
        members = batched.get(job.key)
        if members is None:
            out.append(job)
            continue
        keys = [m.key for m in members]
        bkey = BATCH_PREFIX + config_hash(keys)
        if bkey not in emitted:  # the batch goes where its first seed's job was
            emitted.add(bkey)
            runs = [run_of[k] for k in keys]
            deps = tuple(dict.fromkeys(d for m in members for d in m.deps if d not in keys))
            seeds = ", ".join(str(r.seed) for r in runs)
            out.append(Job(bkey, f"{members[0].label.rsplit(' seed ', 1)[0]} seeds {seeds}", "train",
                           "reproductions.cache:train_batch_cached",
                           {"configs": [r.config for r in runs], "folders": [str(r.folder) for r in runs],
                            "resume": members[0].kwargs["resume"]},
                           deps, sum(m.cost for m in members) / SEED_BATCH_SPEEDUP, unit_kind=members[0].unit_kind))
        out.append(replace(job, fn="reproductions.cache:batch_member", deps=(bkey,), cost=0.0, batch=bkey,
                           kwargs={"folder": job.kwargs["folder"], "share": len(members)}))
    return out


def table2_settings(preset: Preset) -> list[tuple[str, str]]:
    return [(d, diff) for d in preset.table2.dampers for diff in preset.table2.difficulties]


def needed_run_ids(preset: Preset, artefacts: tuple[str, ...], plan: Plan) -> list[str]:
    ids: list[str] = []
    seeds = preset.seed_range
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
        if run.config.get("init") == "imitation" and run.seed > preset.first_seed:
            # the expert's dataset and forest are shared by every seed of a setting: let seed 0 build them
            # first instead of two processes planning the same 100 expert episodes side by side
            first = next((r for r in plan.runs.values() if r.config.get("init") == "imitation"
                          and r.seed == preset.first_seed
                          and (r.damper, r.difficulty) == (run.damper, run.difficulty)), None)
            if first is not None and first.key != run.key and first.key in needed_keys:
                deps += (f"train:{first.key}",)
        unit_cost = COST_PER_STEP[run.policy]
        imitation_s = IMITATION_EXTRA_S * int(run.config.get("ensemble", 1))  # each member clones its own actor
        cost = run.unit_count * unit_cost + (imitation_s if run.config.get("init") == "imitation" else 0.0)
        job = Job(jkey, f"train {run.role} {run.damper}/{run.difficulty} seed {run.seed}", "train",
                  "reproductions.cache:train_cached",
                  {"config": run.config, "folder": str(run.folder), "resume": req.resume},
                  deps, cost, cache.is_finished(run.folder),
                  optional=(run.role == "global-imitation" and plan.hierarchy_global_init != "imitation"),
                  units=run.unit_count, unit_kind=f"{run.policy} {'decisions' if run.policy == 'master' else 'steps'}")
        seen[jkey] = job
        jobs.append(job)
    if req.seed_batch and preset.train.seed_batch:
        jobs = batch_seeds(jobs, {f"train:{r.key}": r for r in plan.runs.values()})
    planned = Planned(plan, jobs, {rid: plan.runs[rid] for rid in needed})
    if "table2" in req.artefacts:
        for damper, diff0 in table2_settings(preset):
            diff = train_difficulty(preset, diff0)
            for seed in preset.seed_range:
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
        if not req.dry_run:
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

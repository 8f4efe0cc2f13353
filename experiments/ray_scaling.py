"""How the Ray backend packs a reproduction plan on a *simulated* larger cluster (issue #18, scheduling only).

``ray.init(num_cpus=N)`` with N larger than the machine's cores lets Ray schedule N one-CPU tasks at once.
CPU-bound jobs cannot show that on a 2-core machine (N of them just share 2 cores), so each job of a real
plan is replaced by a **sleep of its estimated cost** (the plan's ``Job.cost``, rescaled so the plan's serial
sum is ``--serial-s`` seconds), with the real plan's dependencies, CPU needs and order. The jobs then run
through the real scheduler, :func:`reproductions.ray_backend.execute` (the driver loop, ``num_cpus`` per
task, bytes in and out, the code fingerprint check), and, for reference, the local backend's
:func:`reproductions.jobs.execute` with N processes.

Per (plan, backend, N) it writes one row: the serial sum, the critical path (longest dependency chain),
the lower bound ``max(critical path, serial / N)``, the makespan of an ideal zero-overhead greedy list
scheduler with N slots (``ideal_s``), the measured makespan (from the call of ``execute`` to its return),
``startup_s`` (from that call to the first job's start: the local backend starts its N worker processes,
each importing torch, inside it), ``packing_s`` (from the first job's start to the last one's end), the most
jobs seen sleeping at once, ``speedup = serial / packing``, ``efficiency = lower bound / packing`` and the
per-job overhead ``(packing - ideal) / jobs`` (the ideal list schedule is not a bound: Ray may start ready
jobs in another order and beat it slightly). Ray is started and its N
workers warmed up (N sleeps at once, so each worker has imported torch) before the measured call; that
cost is ``ray_init_s`` (on this loaded machine one fresh Python importing torch takes ~10 s).

    python experiments/ray_scaling.py --out results/ray/scaling.csv      # ~10 min, little CPU

The plans are those of ``plmr reproduce all`` from an empty cache (nothing is trained or evaluated).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
MODULE = Path(__file__).stem  #: this file, importable by the workers once HERE is on their PYTHONPATH

FIELDS = ["plan", "backend", "slots", "jobs", "serial_s", "critical_path_s", "lower_bound_s", "ideal_s",
          "makespan_s", "startup_s", "packing_s", "speedup", "efficiency", "max_concurrent", "overhead_per_job_s",
          "ray_init_s"]


def sleep_job(seconds: float, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """A job of the synthetic plan: sleep, report when (wall-clock, so the driver can count overlaps)."""
    t0 = time.time()
    time.sleep(seconds)
    return {"wall_s": seconds, "start": t0, "end": time.time()}


def real_plan(preset_name: str) -> list[Any]:
    """The jobs of ``plmr reproduce all --preset NAME`` from an empty cache."""
    from reproductions.planning import ARTEFACTS, Request, make_plan
    from reproductions.preset import load_preset

    tmp = Path(tempfile.mkdtemp(prefix="plmr-scaling-"))
    return make_plan(Request(ARTEFACTS, load_preset(preset_name), tmp / "out", tmp / "cache", quiet=True)).jobs


def synthetic(jobs: list[Any], serial_s: float) -> list[Any]:
    """The plan's jobs as sleeps of their estimated cost (serial sum ``serial_s``), same keys, deps, CPU needs."""
    from reproductions.jobs import Job
    from reproductions.ray_backend import cpu_need

    scale = serial_s / sum(j.cost for j in jobs)
    return [Job(j.key, j.label, j.stage, f"{MODULE}:sleep_job",
                {"seconds": round(j.cost * scale, 4), "config": {"workers": cpu_need(j)}},
                deps=j.deps, cost=j.cost * scale) for j in jobs]


def critical_path(jobs: list[Any]) -> float:
    by_key = {j.key: j for j in jobs}
    memo: dict[str, float] = {}

    def finish(key: str) -> float:
        if key not in memo:
            j = by_key[key]
            memo[key] = max((finish(d) for d in j.deps), default=0.0) + j.kwargs["seconds"]
        return memo[key]

    return max(finish(j.key) for j in jobs)


def ideal_greedy(jobs: list[Any], slots: int) -> float:
    """Makespan of a zero-overhead list scheduler: in plan order, start every job whose deps are done on a
    free slot (a job needing c CPUs takes c slots), as both backends' driver loops do."""
    done_at: dict[str, float] = {}
    running: list[tuple[float, str, int]] = []  # (end, key, cpus)
    pending = list(jobs)
    now, free = 0.0, slots
    while pending or running:
        for j in list(pending):
            need = min(slots, j.kwargs["config"]["workers"])
            if all(d in done_at for d in j.deps) and need <= free:
                pending.remove(j)
                running.append((now + j.kwargs["seconds"], j.key, need))
                free -= need
        running.sort()
        end, key, need = running.pop(0)
        now, free = end, free + need
        done_at[key] = end
    return now


def max_overlap(results: dict[str, dict[str, Any]]) -> int:
    events = sorted([(r["start"], 1) for r in results.values()] + [(r["end"], -1) for r in results.values()],
                    key=lambda e: (e[0], e[1]))
    n = best = 0
    for _, d in events:
        n += d
        best = max(best, n)
    return best


def measure(plan: str, jobs: list[Any], backend: str, slots: int) -> dict[str, Any]:
    from reproductions import jobs as local_jobs
    from reproductions import ray_backend
    from reproductions.jobs import Progress

    from reproductions.jobs import Job

    progress = Progress(jobs, slots, quiet=True)
    ray_init = 0.0
    if backend == "ray":
        import ray

        t = time.perf_counter()
        ray.init(num_cpus=slots, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        warm = [Job(f"warm{i}", f"warm {i}", "eval", f"{MODULE}:sleep_job", {"seconds": 3.0}) for i in range(slots)]
        ray_backend.execute(warm, Progress(warm, slots, quiet=True))
        ray_init = time.perf_counter() - t
        try:
            t, t_wall = time.perf_counter(), time.time()
            results = ray_backend.execute(jobs, progress)
            makespan = time.perf_counter() - t
        finally:
            ray.shutdown()
    else:
        t, t_wall = time.perf_counter(), time.time()
        results = local_jobs.execute(jobs, slots, progress)
        makespan = time.perf_counter() - t
    first = min(r["start"] for r in results.values())
    packing = max(r["end"] for r in results.values()) - first
    serial = sum(j.kwargs["seconds"] for j in jobs)
    cp = critical_path(jobs)
    ideal = ideal_greedy(jobs, slots)
    lower = max(cp, serial / slots)
    return {"plan": plan, "backend": backend, "slots": slots, "jobs": len(jobs), "serial_s": round(serial, 2),
            "critical_path_s": round(cp, 2), "lower_bound_s": round(lower, 2), "ideal_s": round(ideal, 2),
            "makespan_s": round(makespan, 2), "startup_s": round(first - t_wall, 2), "packing_s": round(packing, 2),
            "speedup": round(serial / packing, 2), "efficiency": round(lower / packing, 3),
            "max_concurrent": max_overlap(results), "overhead_per_job_s": round((packing - ideal) / len(jobs), 3),
            "ray_init_s": round(ray_init, 2)}


def versions() -> dict[str, str]:
    import ray
    import torch

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    return {"commit": git("rev-parse", "HEAD"), "dirty_files": git("status", "--porcelain", "--", "reproductions",
                                                                     "experiments/ray_scaling.py"),
            "python": platform.python_version(), "ray": ray.__version__, "torch": torch.__version__,
            "platform": platform.platform(), "cores": str(os.cpu_count())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="experiments/ray_scaling.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--plans", nargs="+", default=["smoke:60", "quick:240"],
                   help="PRESET:SERIAL_S, the plan of that preset scaled to that serial sum (default smoke:60 quick:240)")
    p.add_argument("--slots", nargs="+", type=int, default=[2, 4, 8], help="num_cpus of the simulated cluster")
    p.add_argument("--backends", nargs="+", default=["ray", "local"], choices=["ray", "local"])
    p.add_argument("--out", default="results/ray/scaling.csv")
    args = p.parse_args(argv)
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    os.environ.setdefault("PLMR_CACHE_DIR", tempfile.mkdtemp(prefix="plmr-scaling-cache-"))
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    load_before = os.getloadavg()
    t0 = time.time()
    for spec in args.plans:
        name, _, serial = spec.partition(":")
        jobs = synthetic(real_plan(name), float(serial or 60))
        for slots in args.slots:
            for backend in args.backends:
                row = measure(name, jobs, backend, slots)
                rows.append(row)
                print(json.dumps(row), flush=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    manifest = {"command": "python " + " ".join([os.path.relpath(__file__, ROOT), *(argv if argv is not None else sys.argv[1:])]),
                "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"), "wall_s": round(time.time() - t0, 1),
                "load_average_before": [round(x, 2) for x in load_before],
                "load_average_after": [round(x, 2) for x in os.getloadavg()],
                "simulated": "ray.init(num_cpus=N) with N up to 4x the machine's cores; every job sleeps for its "
                             "estimated cost (scheduling only, no CPU work)",
                **versions()}
    out.with_name("scaling_manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    print(f"wrote {out} and {out.with_name('scaling_manifest.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The job scheduler of ``plmr reproduce``: jobs, their execution on worker processes, progress and ETA.

A :class:`Job` names its work as ``"module:function"`` plus keyword arguments (plain data), so that it can
be sent to a worker process and its module imported only where the job runs.
:func:`execute` runs the jobs as soon as the jobs they depend on are finished: already cached ones in this
process, the others on ``workers`` processes (1: all in this process), or with ``backend="ray"`` as Ray tasks
(:mod:`reproductions.ray_backend`). :class:`Progress` prints one line
per finished job with the elapsed time and an ETA: the jobs' estimated costs, rescaled by the ratio of
measured to estimated cost of the jobs finished so far.
"""
from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from agents.pools import stop_pool


class ReproduceError(RuntimeError):
    """A job failed or the request is impossible; one line naming the job."""


BATCH_PREFIX = "train-batch:"  #: the key of a job that trains several seeds' runs in one process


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
    batch: str = ""  #: a seed of this seed batch's job: its result is read in-process once the batch is done

    @property
    def is_batch(self) -> bool:
        """Whether this job trains several seeds' runs in one process (its seeds' jobs name it in ``batch``)."""
        return self.key.startswith(BATCH_PREFIX)


def _call(fn: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    mod, name = fn.split(":")
    return getattr(importlib.import_module(mod), name)(**kwargs)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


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
        state = f"FAILED ({failed})" if failed else ("cached" if job.ready or (result or {}).get("cached") else
                                                    "in batch" if job.batch else f"{wall:6.1f} s")
        el = time.perf_counter() - self.t0
        print(f"plmr reproduce: [{self.n_done:>3}/{self.total}] {job.label:<46} {state:<10} "
              f"elapsed {_hms(el)}  ETA {_hms(self.eta(remaining))}", file=sys.stderr, flush=True)

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"plmr reproduce: {text}", file=sys.stderr, flush=True)


def _hms(s: float) -> str:
    s = int(round(max(0.0, s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


BACKENDS = ("local", "ray")


def critical_path_order(jobs: list[Job]) -> list[str]:
    """Job keys, longest critical path first: a job's path is its own estimated cost (0 when cached) plus the
    longest path among the jobs that need it, so a long independent job (e.g. the single policies' training)
    starts beside the hierarchy's chain instead of after it. Ties keep the plan order. The order changes when
    jobs run, never what they compute (each job's result depends on its own config and seeds alone)."""
    by_key = {j.key: j for j in jobs}
    needed_by: dict[str, list[str]] = {j.key: [] for j in jobs}
    for job in jobs:
        for dep in job.deps:
            if dep in needed_by:
                needed_by[dep].append(job.key)
    path: dict[str, float] = {}

    def length(key: str) -> float:
        if key not in path:  # plans are shallow (a few stages), so the recursion stays short
            job = by_key[key]
            path[key] = (0.0 if job.ready else job.cost) + max((length(k) for k in needed_by[key]), default=0.0)
        return path[key]

    rank = {j.key: i for i, j in enumerate(jobs)}
    return sorted(by_key, key=lambda k: (-length(k), rank[k]))


def release(pending: list[str], by_key: dict[str, Job], results: dict[str, Any], failed: dict[str, str],
            finish: Callable[[Job, dict[str, Any] | None, str], None], start: Callable[[Job], None],
            can_start: Callable[[Job], bool] = lambda job: True) -> bool:
    """One pass of a scheduler over ``pending`` (job keys, in plan order), shared by both backends.

    A job one of whose deps failed leaves ``pending`` and is finished with the error ``needs <dep>``; a job
    whose deps are all in ``results`` leaves ``pending`` and goes to ``start`` if ``can_start(job)`` (else it
    waits for the next pass); the rest wait. True if any job left ``pending``."""
    progressed = False
    for key in list(pending):
        job = by_key[key]
        if any(d in failed for d in job.deps):
            pending.remove(key)
            finish(job, None, f"needs {next(d for d in job.deps if d in failed)}")
            progressed = True
            continue
        if not all(d in results for d in job.deps) or not can_start(job):
            continue
        pending.remove(key)
        start(job)
        progressed = True
    return progressed


def execute(jobs: list[Job], workers: int, progress: Progress, *, backend: str = "local", address: str | None = None,
            resume: bool = False) -> dict[str, dict[str, Any]]:
    """Run ``jobs`` respecting their deps; cached ones in-process, the rest on ``workers`` processes.

    ``backend="ray"``: the rest as Ray tasks on the cluster at ``address`` (:mod:`reproductions.ray_backend`;
    ``workers`` is then unused: Ray runs as many jobs at once as the cluster has CPUs for)."""
    if backend == "ray":
        from reproductions import ray_backend

        return ray_backend.execute(jobs, progress, address=address, resume=resume)
    if backend != "local":
        raise ReproduceError(f"unknown backend {backend!r}: allowed {', '.join(BACKENDS)}")
    by_key = {j.key: j for j in jobs}
    results: dict[str, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    pending = critical_path_order(jobs)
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

    def can_start(job: Job) -> bool:  # cached jobs, a batch's seeds and the in-process mode always; the pool
        return job.ready or bool(job.batch) or pool is None or len(running) < workers  # when a worker is free

    def start(job: Job) -> None:
        if job.ready or job.batch or pool is None:
            settle(job, lambda: _call(job.fn, job.kwargs))
        else:
            running[pool.submit(_call, job.fn, job.kwargs)] = job

    try:
        while pending or running:
            progressed = release(pending, by_key, results, failed, finish, start, can_start)
            if running and not progressed:
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in done:
                    settle(running.pop(fut), fut.result)
            elif not running and not progressed and pending:
                raise ReproduceError(f"jobs with unmet dependencies: {', '.join(pending[:3])}")
    finally:
        if pool is not None:
            stop_pool(pool)
    for key, err in failed.items():
        results[key] = {"failed": err}
    return results


__all__ = ["BACKENDS", "BATCH_PREFIX", "Job", "Progress", "ReproduceError", "critical_path_order", "execute",
           "release"]

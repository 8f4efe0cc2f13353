"""The Ray backend of ``plmr reproduce --backend ray``: every job of the plan as one Ray task.

:func:`execute` has the contract of :func:`reproductions.jobs.execute` (same jobs, same results, same
progress lines); only where the jobs run differs:

* a job whose result is already cached runs in the driver, instantly, as with the local backend;
* every other job is submitted as soon as the jobs it depends on are finished, as one Ray task that
  asks for its real CPU need: ``num_cpus`` = the run's APCE worker count for a training run with
  ``workers > 1`` (its :class:`~agents.parallel.ProcessSource` workers run inside the task), else 1.
  Ray, not ``--workers``, decides how many run at once (as many as the cluster has CPUs for);
* **no shared filesystem is assumed.** The driver sends each task the files the job reads (every
  string in its arguments that names an existing file, e.g. the sub-policies' ``agent.pt`` of a
  master; with ``--resume`` also an interrupted run's folder) as bytes; the task returns the files
  the job wrote (a training run's whole folder, an evaluation's or a trace's CSV) as bytes, and the
  driver writes them into the same places of the same cache the local backend uses (a training
  folder's ``agent.pt`` and ``summary.json`` last, so a half-written folder never counts as
  finished). A task on another node recreates the driver's paths there (absolute paths as they are,
  relative ones under a scratch folder), runs the job and deletes what it wrote once packed; a task on
  the driver's node runs the job in place.
* each task reports its :func:`~reproductions.cache.code_fingerprint`; another node with other simulator
  or learning code than the driver's is refused (its policies would not match their cache keys). Tasks
  on the driver's node run the driver's own source files, exactly as the local backend's processes do.

**Resume.** The driver writes every finished job into the cache as it arrives; a killed driver (its
Ray tasks end with it) is resumed with ``--resume`` exactly as with the local backend: finished jobs
are cached, an interrupted training run on the driver's node continues from its ``resume.pt``.
"""
from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.ray_source import INSTALL_HINT
from reproductions.jobs import Job, Progress, ReproduceError, _call, critical_path_order, release

#: file names written last into a training folder (their presence marks the run finished)
_LAST = ("agent.pt", "summary.json")
#: PLMR_RAY_FORCE_REMOTE=1: treat every task as if it ran on another node (tests the byte transport on one machine)
FORCE_REMOTE_ENV = "PLMR_RAY_FORCE_REMOTE"


def require_ray() -> Any:
    """``import ray``, or one :class:`ReproduceError` line saying how to install it."""
    from agents.ray_source import RayUnavailable
    from agents.ray_source import require_ray as _require

    try:
        return _require()
    except RayUnavailable as exc:
        raise ReproduceError(str(exc)) from None


def connect(address: str | None) -> bool:
    """Join the Ray cluster at ``address`` (None: start a local one); True if this call started Ray."""
    from agents.ray_source import RayUnavailable
    from agents.ray_source import connect as _connect

    try:
        return _connect(address)
    except RayUnavailable as exc:
        raise ReproduceError(str(exc)) from None


# --------------------------------------------------------------------------------------------------
# Files of a job: what it reads, what it writes, packed as bytes
# --------------------------------------------------------------------------------------------------
_OUTPUT_DIR_KEYS = ("folder",)  #: reproductions.cache.train_cached
_OUTPUT_FILE_KEYS = ("out_csv",)  #: reproductions.table2.eval_job, reproductions.fig5.trace_job / tasks_job


def job_outputs(job: Job) -> list[tuple[str, str]]:
    """``(kind, path)`` of what ``job`` writes: ``("dir", folder)`` or ``("file", csv)``."""
    out = [("dir", str(job.kwargs[k])) for k in _OUTPUT_DIR_KEYS if k in job.kwargs]
    return out + [("file", str(job.kwargs[k])) for k in _OUTPUT_FILE_KEYS if k in job.kwargs]


def _strings(obj: Any) -> list[str]:
    if isinstance(obj, str):
        return [obj]
    if isinstance(obj, dict):
        return [s for v in obj.values() for s in _strings(v)]
    if isinstance(obj, (list, tuple)):
        return [s for v in obj for s in _strings(v)]
    return []


def job_inputs(job: Job, resume: bool) -> dict[str, bytes]:
    """The files ``job`` reads, as bytes: every argument string naming an existing file (outside its outputs),
    and with ``resume`` the files of an interrupted training folder (its ``resume.pt`` and logs)."""
    outputs = {p for _, p in job_outputs(job)}
    files: dict[str, bytes] = {}
    for key, value in job.kwargs.items():
        if key in _OUTPUT_DIR_KEYS or key in _OUTPUT_FILE_KEYS:
            continue
        for s in _strings(value):
            if s not in outputs and len(s) < 4096 and os.path.isfile(s):
                files[s] = Path(s).read_bytes()
    if resume:
        for kind, path in job_outputs(job):
            if kind == "dir" and Path(path).is_dir():
                files.update(pack_dir(path))
    return files


def pack_dir(folder: str) -> dict[str, bytes]:
    root = Path(folder)
    return {os.path.join(folder, f.relative_to(root).as_posix()): f.read_bytes()
            for f in sorted(root.rglob("*")) if f.is_file()}


def pack_outputs(outputs: list[tuple[str, str]]) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    for kind, path in outputs:
        if kind == "dir" and Path(path).is_dir():
            files.update(pack_dir(path))
        elif kind == "file" and Path(path).is_file():
            files[path] = Path(path).read_bytes()
    return files


def _differs(path: str, data: bytes) -> bool:
    try:
        return Path(path).stat().st_size != len(data) or Path(path).read_bytes() != data
    except OSError:
        return True


def write_outputs(outputs: list[tuple[str, str]], files: dict[str, bytes]) -> int:
    """Write a task's returned ``files`` where the local backend would have (driver side); returns bytes written.

    A training folder's ``agent.pt`` and ``summary.json`` go last, and files of an older attempt that the
    job did not write are removed, so the folder ends exactly as the task left it."""
    from agents.io import atomic_write_bytes

    order = sorted(files, key=lambda p: (os.path.basename(p) in _LAST, os.path.basename(p) == "summary.json", p))
    n = 0
    for path in order:
        if _differs(path, files[path]):
            atomic_write_bytes(path, files[path])
            n += len(files[path])
    for kind, folder in outputs:
        if kind == "dir" and Path(folder).is_dir():
            for f in Path(folder).rglob("*"):
                if f.is_file() and os.path.join(folder, f.relative_to(folder).as_posix()) not in files:
                    f.unlink()
    return n


def _remove_outputs(outputs: list[tuple[str, str]]) -> None:
    import shutil

    for kind, path in outputs:
        if kind == "dir":
            shutil.rmtree(path, ignore_errors=True)
        else:
            Path(path).unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------------------------------
def run_task(fn: str, kwargs: dict[str, Any], inputs: dict[str, bytes], outputs: list[tuple[str, str]],
             env: dict[str, str], driver_node: str, driver_cwd: str, force_remote: bool) -> dict[str, Any]:
    """One job inside a Ray worker: place its input files, run it, return its result and written files."""
    import ray
    import torch

    from agents.io import atomic_write_bytes
    from reproductions.cache import code_fingerprint

    node = ray.get_runtime_context().get_node_id()
    remote = force_remote or node != driver_node
    cwd, saved_env = os.getcwd(), {k: os.environ.get(k) for k in env}
    t0 = time.perf_counter()
    try:
        if remote and not os.path.isdir(driver_cwd):  # relative paths of the driver land in a scratch folder
            driver_cwd = os.path.join(tempfile.gettempdir(), "plmr-ray", driver_cwd.strip(os.sep).replace(os.sep, "_"))
            os.makedirs(driver_cwd, exist_ok=True)
        os.chdir(driver_cwd)
        os.environ.update(env)
        torch.set_num_threads(1)
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        for path, data in inputs.items():  # on the driver's node they are the driver's own files
            if remote and _differs(path, data):
                atomic_write_bytes(path, data)
        result = _call(fn, kwargs)
        files = pack_outputs(outputs)
        if remote:
            _remove_outputs(outputs)
        return {"result": result, "files": files, "node": node, "remote": remote, "code": code_fingerprint(),
                "task_s": time.perf_counter() - t0}
    finally:
        os.chdir(cwd)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _wait(ray: Any, refs: list[Any]) -> list[Any]:
    """``ray.wait`` for one of ``refs``; a signal's exception (plmr's Stopped, KeyboardInterrupt) raised while
    Ray's C++ code waits comes out wrapped in a SystemError: re-raise it as itself (one line, not a traceback)."""
    try:
        done, _ = ray.wait(refs, num_returns=1)
    except SystemError as exc:
        inner = exc.__cause__ or exc.__context__
        if isinstance(inner, BaseException) and not isinstance(inner, Exception):
            raise inner from None
        raise
    return done


def cpu_need(job: Job) -> int:
    """CPUs a job occupies: a training run's APCE worker count (when > 1), else 1."""
    cfg = job.kwargs.get("config")
    workers = int(cfg.get("workers", 1)) if isinstance(cfg, dict) else 1
    return max(1, workers)


# --------------------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------------------
def execute(jobs: list[Job], progress: Progress, address: str | None = None, resume: bool = False) -> dict[str, dict[str, Any]]:
    """Run ``jobs`` respecting their deps: cached ones in the driver, the rest as Ray tasks (see the module doc)."""
    ray = require_ray()
    if all(j.ready for j in jobs) and not ray.is_initialized():  # everything cached: no cluster needed
        from reproductions.jobs import execute as local

        return local(jobs, 1, progress)
    started = connect(address)
    try:
        return _execute(ray, jobs, progress, resume)
    finally:
        if started:
            ray.shutdown()


def _execute(ray: Any, jobs: list[Job], progress: Progress, resume: bool) -> dict[str, dict[str, Any]]:
    from reproductions.cache import code_fingerprint

    remote_fn = ray.remote(max_retries=1)(run_task)
    total_cpus = int(ray.cluster_resources().get("CPU", 1))
    progress.workers = max(1, total_cpus)
    driver_node = ray.get_runtime_context().get_node_id()
    force_remote = os.environ.get(FORCE_REMOTE_ENV, "") not in ("", "0")
    env = {k: os.environ[k] for k in ("PLMR_CACHE_DIR",) if k in os.environ}
    code = code_fingerprint()
    by_key = {j.key: j for j in jobs}
    results: dict[str, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    pending = critical_path_order(jobs)
    running: dict[Any, Job] = {}
    clamped: set[int] = set()
    progress.say(f"Ray backend: {total_cpus} CPU(s) in the cluster, {len(ray.nodes())} node(s)")

    def finish(job: Job, result: dict[str, Any] | None, error: str = "") -> None:
        if error:
            failed[job.key] = error
        else:
            results[job.key] = result or {}
        progress.finished(job, result, list(pending) + [j.key for j in running.values()], error)

    def settle(job: Job, outcome: Callable[[], dict[str, Any]]) -> None:
        try:
            result = outcome()
        except Exception as exc:  # noqa: BLE001
            exc = getattr(exc, "cause", None) or exc  # a RayTaskError carries the job's own exception
            if isinstance(exc, ReproduceError) or not job.optional:
                msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise ReproduceError(f"{job.label} failed: {type(exc).__name__}: {msg}") from None
            finish(job, None, f"{type(exc).__name__}: {exc}")
        else:
            finish(job, result)

    def collect(ref: Any, job: Job) -> dict[str, Any]:
        out = ray.get(ref)
        if out["node"] != driver_node and out["code"] != code:  # the driver's node runs the driver's files, as local
            raise ReproduceError(f"node {out['node'][:12]} runs other simulator/learning code (fingerprint "
                                 f"{out['code']}, driver {code}): allowed the driver's commit on every node")
        write_outputs(job_outputs(job), out["files"])
        return out["result"]

    def start(job: Job) -> None:
        """A cached job in the driver; any other as one Ray task asking for its CPU need (Ray queues it)."""
        if job.ready:
            settle(job, lambda: _call(job.fn, job.kwargs))
            return
        need = cpu_need(job)
        if need > total_cpus:
            if need not in clamped:
                progress.say(f"note: jobs with {need} APCE workers ask for {total_cpus} CPU(s), all the cluster has")
                clamped.add(need)
            need = total_cpus
        ref = remote_fn.options(num_cpus=need, name=job.label[:60]).remote(
            job.fn, job.kwargs, job_inputs(job, resume), job_outputs(job), env, driver_node, os.getcwd(), force_remote)
        running[ref] = job

    try:
        while pending or running:
            progressed = release(pending, by_key, results, failed, finish, start)
            if running and not progressed:
                done = _wait(ray, list(running))
                for ref in done:
                    job = running.pop(ref)
                    settle(job, lambda ref=ref, job=job: collect(ref, job))
            elif not running and not progressed and pending:
                raise ReproduceError(f"jobs with unmet dependencies: {', '.join(pending[:3])}")
    finally:
        for ref in running:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001
                pass
    for key, err in failed.items():
        results[key] = {"failed": err}
    return results


__all__ = ["FORCE_REMOTE_ENV", "INSTALL_HINT", "connect", "cpu_need", "execute", "job_inputs", "job_outputs",
           "require_ray", "run_task", "write_outputs"]

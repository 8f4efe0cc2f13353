"""Stopping a ``concurrent.futures.ProcessPoolExecutor`` at once (the expert's roll-outs, the reproduction jobs).

``pool.shutdown(wait=False, cancel_futures=True)`` cancels only what has not started: the tasks running in the
workers go on, and the interpreter's exit then waits for them (minutes of planner roll-outs after a Ctrl-C or a
SIGTERM that already said "interrupted"). :func:`stop_pool` also terminates the workers, so an interrupted
command ends when it says it does. Nothing a worker computes is kept: every file is written whole or not at all.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def stop_pool(pool: ProcessPoolExecutor, join_timeout: float = 5.0) -> None:
    """Cancel ``pool``'s pending tasks and terminate its worker processes (SIGTERM, then wait up to
    ``join_timeout`` s each)."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # the executor has no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        if proc.is_alive():
            proc.terminate()
    for proc in workers:
        proc.join(join_timeout)

"""Safe artefact writing: atomic replace, config hashes, run manifests, output-folder locks.

Every file an experiment produces goes through :func:`atomic_write_bytes` (write to a temporary file
in the same folder, fsync, ``os.replace``), so a killed run never leaves a half-written checkpoint,
CSV or figure, and an existing file is either the old one or the new one.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import platform
import subprocess
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import filelock
import numpy as np

from sim2d.files import atomic_write_bytes  # noqa: F401  (the one atomic writer; sim2d's renderer uses it too)

FORMAT_VERSION = 1  #: bumped when a checkpoint or log layout changes incompatibly


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def finite_or_none(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float (recursively in dicts, lists, tuples) replaced by None,
    so that ``json.dumps`` writes strict JSON."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    return obj


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def atomic_save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (format from the suffix). An SVG carries no date and a fixed id salt,
    so the same figure gives the same bytes on a rerun (a republished plot shows in a diff only if it changed)."""
    import matplotlib

    path = Path(path)
    fmt = path.suffix.lstrip(".")
    buf = io.BytesIO()
    if fmt == "svg":
        kwargs.setdefault("metadata", {"Date": None})
    with matplotlib.rc_context({"svg.hashsalt": "plmr"}):
        fig.savefig(buf, format=fmt, **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_save_npz(path: str | Path, **arrays: Any) -> Path:
    """``numpy.savez_compressed`` of ``arrays`` to ``path``, atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def config_hash(config: Mapping[str, Any] | Any, length: int = 12) -> str:
    """A stable short hash of a config (pydantic model, dataclass-like mapping or plain dict)."""
    if hasattr(config, "model_dump"):
        config = config.model_dump(mode="json")
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


def git_commit() -> str:
    """The commit of the source tree (``unknown`` outside a git checkout)."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
            text=True, timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    """Versions of the packages that decide the numbers."""
    from importlib import metadata

    names = ["plmr", "numpy", "pymunk", "gymnasium", "torch", "scikit-learn", "pandas", "matplotlib"]
    versions = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def manifest(config: Any, seeds: list[int] | None = None, **extra: Any) -> dict[str, Any]:
    """The manifest written beside every artefact: config, seeds, versions, commit, time, machine."""
    if hasattr(config, "model_dump"):
        config = config.model_dump(mode="json")
    return {
        "format_version": FORMAT_VERSION,
        "config": config,
        "config_hash": config_hash(config),
        "seeds": seeds,
        "versions": package_versions(),
        "git_commit": git_commit(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        **extra,
    }


class OutputLocked(Exception):
    """Another run holds the output folder."""


LOCK_FILE = ".plmr.lock"


def _flock_acquire(path: Path) -> int | None:
    """Open and ``flock`` ``path`` without waiting; the fd, or None if another process holds it.

    The lock file is removed on release; a process that opened the old file just before it was removed
    would lock a deleted inode, so after locking, the path must still name the inode that was locked."""
    import fcntl

    for _ in range(10):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)  # released and removed meanwhile: lock the new file
    return None


@contextlib.contextmanager
def output_lock(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` for the duration of a run (a second run is refused).

    The lock file ``.plmr.lock`` exists only while a run holds it: it is removed on release, whatever
    ended the run (an error, an interrupt). A killed run leaves it behind, but the kernel releases its
    lock, so the next run takes it over."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    busy = OutputLocked(f"output folder {str(folder)!r} is in use by another plmr run")
    try:
        import fcntl  # noqa: F401
    except ImportError:  # pragma: no cover - not POSIX: filelock, which leaves the file behind
        lock = filelock.FileLock(str(path))
        try:
            lock.acquire(timeout=0)
        except filelock.Timeout as exc:
            raise busy from exc
        try:
            yield folder
        finally:
            lock.release()
        return
    fd = _flock_acquire(path)
    if fd is None:
        raise busy
    try:
        yield folder
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)  # before unlocking: a waiting opener then sees another inode and retries
        os.close(fd)

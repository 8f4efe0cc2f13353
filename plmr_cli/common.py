"""Pieces shared by the command modules: the choice enums, strict-JSON output, writable folders."""
from __future__ import annotations

import math
import os
from enum import Enum
from pathlib import Path
from typing import Any

from plmr_cli.errors import UserError


class PolicyName(str, Enum):
    global_ = "global"
    approach = "approach"
    tighten = "tighten"
    single = "single"
    master = "master"


class DamperName(str, Enum):
    fd5 = "FD-5"
    fdz5f = "FDZ-5F"


class DifficultyName(str, Enum):
    low = "low"
    high = "high"


def strict_json(obj: Any) -> Any:
    """NaN/inf -> None (recursively), so ``json.dumps`` writes strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


def check_writable(folder: Path, what: str = "output folder") -> None:
    """Create ``folder`` if needed; a one-line :class:`UserError` naming it if it cannot be written."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create {what} {str(folder)!r}: {exc.strerror or exc}") from None
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"{what} {str(folder)!r} is not writable")


def remove_if_empty(folder: Path) -> None:
    """Remove ``folder`` if it exists and is empty (a run that failed before writing anything)."""
    try:
        folder.rmdir()
    except OSError:
        pass


def _first_existing(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_creatable(folder: Path, what: str) -> None:
    """A one-line :class:`UserError` unless ``folder`` is a writable folder or could be created as one
    (its nearest existing ancestor a writable folder). Creates nothing."""
    if folder.exists():
        if not folder.is_dir():
            raise UserError(f"{what} {str(folder)!r} is a file, not a folder: allowed a folder path")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise UserError(f"{what} {str(folder)!r} is not writable")
        return
    base = _first_existing(folder)
    if not base.is_dir():
        raise UserError(f"{what} {str(folder)!r} cannot be created: {str(base)!r} is a file, not a folder "
                        "(allowed a folder path)")
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserError(f"{what} {str(folder)!r} cannot be created: {str(base)!r} is not writable")


def check_cache_env() -> None:
    """``$PLMR_CACHE_DIR``, if set, must name a usable folder (the expert's datasets and forests go there)."""
    value = os.environ.get("PLMR_CACHE_DIR")
    if value is None:
        return
    if not value.strip():
        raise UserError("PLMR_CACHE_DIR is set but empty: allowed a folder path (or unset it for ./cache)")
    check_creatable(Path(value), "PLMR_CACHE_DIR")


def check_mpl_backend() -> None:
    """``$MPLBACKEND``, if set, must be a backend matplotlib knows (it refuses others with a traceback on import)."""
    value = os.environ.get("MPLBACKEND")
    if value is None:
        return
    try:
        import matplotlib
    except ValueError as exc:  # matplotlib validates MPLBACKEND while it imports
        if "backend" not in str(exc).lower():
            raise
        raise UserError(f"invalid MPLBACKEND {value!r}: allowed a matplotlib backend such as 'Agg' (or unset "
                        "MPLBACKEND)") from None
    del matplotlib


def check_file_writable(path: Path, what: str) -> None:
    """A one-line :class:`UserError` unless a file can be written at ``path`` (probed with a temporary file
    in its folder, removed again; a folder still to be created must have a writable ancestor)."""
    import tempfile

    if path.is_dir():
        raise UserError(f"{what} {str(path)!r} is a folder: allowed a file path")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.exists():
        check_creatable(folder, f"folder of {what}")
        return
    if not folder.is_dir():
        raise UserError(f"{what} {str(path)!r}: {str(folder)!r} is a file, not a folder (allowed a path in a folder)")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".probe")
    except OSError as exc:
        raise UserError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)

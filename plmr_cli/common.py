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

"""Pieces shared by the command modules: the choice enums and strict-JSON output."""
from __future__ import annotations

import math
from enum import Enum
from typing import Any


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

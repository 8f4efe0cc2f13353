"""The paper's own Table 2 values — reference values for side-by-side display, never our results.

Read from ``/work/shared/paper/table2_paper.csv`` (the project's copy of the paper's data) when it
exists, else from the packaged copy ``reproductions/data/table2_paper.csv`` (identical content).
Every consumer labels these numbers "paper (reference)"; the claims report (:mod:`reproductions.claims`)
decides from *our* CSVs only and does not read this module.
"""
from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path
from typing import Any

SHARED_PATH = Path("/work/shared/paper/table2_paper.csv")
LABEL = "paper (reference)"
NUMERIC = ("success_pct_mean", "success_pct_std", "collision_pct_mean", "collision_pct_std", "path_length_mean",
           "path_length_std", "completion_time_s_mean", "completion_time_s_std")


def source() -> str:
    """Where the values are read from (written into manifests)."""
    return str(SHARED_PATH) if SHARED_PATH.is_file() else "reproductions/data/table2_paper.csv (packaged copy)"


def _text() -> str:
    if SHARED_PATH.is_file():
        return SHARED_PATH.read_text(encoding="utf-8")
    return resources.files("reproductions").joinpath("data", "table2_paper.csv").read_text(encoding="utf-8")


def load_table2() -> list[dict[str, Any]]:
    """Rows of the paper's Table 2: damper, difficulty, architecture and the metric means/stds (floats)."""
    rows = []
    for r in csv.DictReader(_text().splitlines()):
        row: dict[str, Any] = {k: r[k] for k in ("damper", "difficulty", "architecture")}
        row.update({k: float(r[k]) for k in NUMERIC})
        row["source"] = LABEL
        rows.append(row)
    return rows

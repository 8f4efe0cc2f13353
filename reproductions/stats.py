"""Statistics of the reports: per-seed aggregates, mean ± std over seeds, two-level bootstrap CIs.

Table 2 (like the paper) reports mean ± std over *training seeds* of a per-seed metric, each seed
evaluated on the same seeded episodes. The 95% confidence interval is a two-level (hierarchical)
percentile bootstrap: resample the seeds with replacement, then each chosen seed's episodes with
replacement, recompute the metric; this carries both the seed-to-seed and the episode-to-episode
variation. Path length and completion time are means over *successful* episodes only (NaN where a
resample has none).
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample std (ddof=1; 0 for a single value) of the finite values; NaN if none."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


def per_seed_metric(values: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean of ``values`` (where ``mask``), NaN if empty."""
    v = values if mask is None else values[mask]
    return float(np.mean(v)) if v.size else math.nan


def bootstrap_ci(values: list[np.ndarray], masks: list[np.ndarray] | None = None, *, n: int = 2000,
                 ci: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Two-level bootstrap CI of ``mean over seeds of (mean over episodes [where mask])``.

    ``values[k]`` holds seed k's per-episode values; ``masks[k]`` selects the episodes that count
    (successful ones for path length / time). Returns (low, high), NaN when undefined.
    """
    k = len(values)
    if k == 0 or all(v.size == 0 for v in values):
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    m = max(v.size for v in values)
    # pad seeds to a common episode count; padded entries never selected (weights below)
    vals = np.zeros((k, m))
    use = np.zeros((k, m), dtype=bool)
    sizes = np.array([v.size for v in values])
    for i, v in enumerate(values):
        vals[i, : v.size] = v
        use[i, : v.size] = True if masks is None else masks[i]
    seeds = rng.integers(0, k, size=(n, k))  # (n, k) chosen seeds
    # episode indices within each chosen seed, uniform over that seed's episodes
    u = rng.random((n, k, m))
    idx = np.minimum((u * sizes[seeds][:, :, None]).astype(int), m - 1)
    x = vals[seeds[:, :, None], idx]
    w = use[seeds[:, :, None], idx] & (np.arange(m)[None, None, :] < sizes[seeds][:, :, None])
    cnt = w.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_seed = np.where(cnt > 0, (x * w).sum(axis=2) / np.maximum(cnt, 1), np.nan)
        stat = np.nanmean(per_seed, axis=1)
    stat = stat[np.isfinite(stat)]
    if stat.size < max(10, n // 10):  # mostly undefined: no CI
        return math.nan, math.nan
    alpha = (1.0 - ci) / 2.0
    return float(np.quantile(stat, alpha)), float(np.quantile(stat, 1.0 - alpha))


def bootstrap_diff_ci(a: Sequence[float], b: Sequence[float], *, n: int = 2000, ci: float = 0.95,
                      seed: int = 0) -> tuple[float, float, float]:
    """Mean(a) - mean(b) and its percentile bootstrap CI (independent resampling; NaN CI below 2 values each)."""
    a = np.asarray([x for x in a if math.isfinite(x)], dtype=float)
    b = np.asarray([x for x in b if math.isfinite(x)], dtype=float)
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    if a.size < 2 or b.size < 2:  # one seed: no spread to resample, no CI
        return float(a.mean() - b.mean()), math.nan, math.nan
    rng = np.random.default_rng(seed)
    da = a[rng.integers(0, a.size, (n, a.size))].mean(axis=1)
    db = b[rng.integers(0, b.size, (n, b.size))].mean(axis=1)
    d = da - db
    alpha = (1.0 - ci) / 2.0
    return float(a.mean() - b.mean()), float(np.quantile(d, alpha)), float(np.quantile(d, 1 - alpha))


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average of the same length (shorter windows at the start)."""
    x = np.asarray(x, dtype=float)
    if window <= 1 or x.size == 0:
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    out = np.empty_like(x)
    for i in range(x.size):
        lo = max(0, i + 1 - window)
        out[i] = (c[i + 1] - c[lo]) / (i + 1 - lo)
    return out

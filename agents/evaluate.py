"""One evaluator for every table row: deterministic policy, separately seeded episodes, aggregates.

Any :class:`~agents.base.Policy` works (our DDPG/DQN agents, the hierarchical agent, the random-forest
expert, a scripted controller, a Stable-Baselines3 model): actions come from
:func:`agents.base.predict_action` with ``deterministic=True``. Episode ``i`` is reset with seed
``seed + i``, so two policies evaluated with the same seed meet the same start states and wind.

Definitions (Table 2 of the paper):

* success / collision / physics-fault rate: fraction of episodes whose *last* step reports
  ``info["success"]`` / ``info["collision"]`` / ``info["physics_fault"]``;
* path length: ``info["tool_path_length"]`` (m) at the end of a *successful* episode;
* completion time: ``info["time_s"]`` (s) at the end of a *successful* episode;
* means and standard deviations over episodes (population std, ``ddof=0``); NaN where no episode
  qualifies (e.g. no success) or the env does not report the quantity.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from agents.base import predict_action
from agents.parallel import to_env_action

EVAL_ROW_FIELDS = ("episode", "seed", "return", "length", "success", "collision", "physics_fault",
                   "tool_path_length", "time_s", "terminated")


def _mean_std(values: list[float]) -> tuple[float, float]:
    arr = np.asarray([v for v in values if not math.isnan(v)], dtype=np.float64)
    if arr.size == 0:
        return math.nan, math.nan
    return float(arr.mean()), float(arr.std())


def run_episode(policy: Any, env: gym.Env, seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """One deterministic episode from ``env.reset(seed=seed)``; returns its row."""
    obs, _ = env.reset(seed=seed)
    total, length, info = 0.0, 0, {}
    terminated = truncated = False
    while not (terminated or truncated):
        action = predict_action(policy, obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(to_env_action(env.action_space, action))
        total += float(reward)
        length += 1
        if max_steps is not None and length >= max_steps:
            truncated = True
    return {
        "seed": int(seed),
        "return": total,
        "length": length,
        "success": bool(info.get("success", False)),
        "collision": bool(info.get("collision", False)),
        "physics_fault": bool(info.get("physics_fault", False)),
        "tool_path_length": float(info["tool_path_length"]) if info.get("tool_path_length") is not None else math.nan,
        "time_s": float(info["time_s"]) if info.get("time_s") is not None else math.nan,
        "terminated": bool(terminated),
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregates of evaluation rows (see the module docstring)."""
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    ret_mean, ret_std = _mean_std([r["return"] for r in rows])
    path_mean, path_std = _mean_std([r["tool_path_length"] for r in ok])
    time_mean, time_std = _mean_std([r["time_s"] for r in ok])
    len_mean, _ = _mean_std([float(r["length"]) for r in rows])
    rate = (lambda key: sum(bool(r[key]) for r in rows) / n) if n else (lambda key: math.nan)
    return {
        "episodes": n,
        "return_mean": ret_mean,
        "return_std": ret_std,
        "success_rate": rate("success"),
        "collision_rate": rate("collision"),
        "physics_fault_rate": rate("physics_fault"),
        "path_length_mean": path_mean,
        "path_length_std": path_std,
        "completion_time_mean": time_mean,
        "completion_time_std": time_std,
        "length_mean": len_mean,
    }


def evaluate_policy(
    policy: Any,
    env_factory: Callable[[], gym.Env],
    episodes: int,
    seed: int,
    *,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` deterministic episodes (episode ``i`` reset with ``seed + i``).

    Returns the aggregates of :func:`summarize` plus ``"rows"`` (one dict per episode, keys
    :data:`EVAL_ROW_FIELDS`), ``"seed"`` and ``"wall_time_s"``. One env is built from
    ``env_factory`` and re-seeded at every reset (a seeded reset fully determines an episode).
    """
    if episodes < 0:
        raise ValueError(f"episodes must be >= 0, got {episodes!r}")
    start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    env = env_factory()
    try:
        for i in range(episodes):
            row = run_episode(policy, env, seed + i, max_steps=max_steps)
            rows.append({"episode": i, **row})
    finally:
        env.close()
    return {**summarize(rows), "seed": int(seed), "wall_time_s": time.perf_counter() - start, "rows": rows}

"""Fig. 5: one target task under several wind loads — (a) active sub-policy vs time, (b) joint positions.

The trained hierarchy of one training seed (``[fig5] training_seed``) on ``plmr/Master-v0`` runs the
same target task under every wind of ``[fig5] beaufort`` (default: none, Beaufort 2, Beaufort 3 at
:func:`sim2d.wind.beaufort_speed`), with the mean wind direction fixed (``wind_angle_deg``). The
scripted reference (:class:`sim2d.scripted.ScriptedMaster`, not learned) is traced under the same
winds as a labelled reference.

**Same task under every wind.** The env draws the damper layout, the target and then the start
configuration from ``reset(seed)``; the start is settled under the episode's wind, so a different
wind can give a different start branch. :func:`common_task_seed` takes the first seed from
``episode_seed`` on whose target, bolt-head layout and start configuration (within 0.05 rad) agree
under every wind. "No wind" is run at 0.001 m/s: at 0 m/s the wind model draws no turbulence
numbers, which would shift every later random draw; at 1 mm/s the aerodynamic force is ~1e-7 N.

``fig5/trace.csv`` columns: ``agent, beaufort, wind_speed_ms, time_s, decision, active_policy,
q_base, q_shoulder, q_elbow, q_wrist`` — one row per 10 Hz control step (plus the start at t = 0 with
an empty ``active_policy``). ``fig5/outcomes.csv``: per agent and wind, the episode's outcome and its
sequence of sub-policies with switch times.
"""
from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from reproductions import cache
from sim2d.tasks import SUBTASKS as SUB_POLICIES

AGENTS = ("hierarchical", "scripted reference")
TRACE_FIELDS = ("agent", "beaufort", "wind_speed_ms", "time_s", "decision", "active_policy",
                "q_base", "q_shoulder", "q_elbow", "q_wrist")
OUTCOME_FIELDS = ("agent", "beaufort", "wind_speed_ms", "episode_seed", "target", "head", "success", "collision",
                  "physics_fault", "time_s", "decisions", "sequence", "switch_times_s")
CALM_SPEED = 1e-3  # m/s used for "no wind" (see the module docstring)
START_TOL = 0.05  # rad


def wind_speed(level: int) -> float:
    from sim2d.wind import beaufort_speed

    return CALM_SPEED if level == 0 else float(beaufort_speed(level))


def common_task_seed(damper: str, difficulty: str, levels: list[int], angle: float, seed0: int,
                     tries: int = 200) -> int:
    """First seed >= ``seed0`` whose target and start configuration agree under every wind level."""
    import sim2d

    envs = [sim2d.make_env("master", damper=damper, difficulty=difficulty, wind=wind_speed(b), wind_angle=angle)
            for b in levels]
    try:
        for seed in range(seed0, seed0 + tries):
            starts = []
            for env in envs:
                _, info = env.reset(seed=seed)
                starts.append((info["target"], tuple(env.unwrapped.episode.world.heads),
                               np.array(env.unwrapped.episode.state.q)))
            same = all(s[0] == starts[0][0] and s[1] == starts[0][1] for s in starts)
            if same and all(np.max(np.abs(s[2] - starts[0][2])) < START_TOL for s in starts):
                return seed
    finally:
        for env in envs:
            env.close()
    return seed0  # none found: use the first seed (the outcomes CSV shows the start q per wind)


def trace_job(agent: str, damper: str, difficulty: str, beaufort: int, wind_angle: float, episode_seed: int,
              paths: dict[str, str], out_csv: str) -> dict[str, Any]:
    """Run one Fig. 5 episode and write its per-control-step trace (cached by ``out_csv``)."""
    import sim2d

    out = Path(out_csv)
    t0 = time.perf_counter()
    cached = out.is_file()
    speed = wind_speed(beaufort)
    if not cached:
        import torch

        torch.set_num_threads(1)
        if agent == "hierarchical":
            from reproductions.hierarchy import HierarchicalAgent

            hier = HierarchicalAgent.load(paths["master"], {n: paths[n] for n in SUB_POLICIES})
            env = hier.make_env(damper, difficulty, wind=speed, wind_angle=wind_angle)
            policy: Any = hier
        elif agent == "scripted reference":
            from sim2d.scripted import ScriptedMaster

            env = sim2d.make_env("master", damper=damper, difficulty=difficulty, wind=speed, wind_angle=wind_angle)
            policy = ScriptedMaster(env)
        else:
            raise ValueError(f"unknown Fig. 5 agent {agent!r}: allowed {', '.join(AGENTS)}")
        rows = []
        try:
            obs, info = env.reset(seed=episode_seed)
            q0 = env.unwrapped.episode.state.q
            base = {"agent": agent, "beaufort": beaufort, "wind_speed_ms": speed}
            rows.append({**base, "time_s": 0.0, "decision": 0, "active_policy": "", **_q(q0)})
            done, decision = False, 0
            while not done:
                action = policy.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = env.step(int(np.asarray(action).item()))
                decision += 1
                for step in info["trace"]:
                    rows.append({**base, "time_s": round(float(step["time_s"]), 6), "decision": decision,
                                 "active_policy": step["policy"], **_q(step["q"])})
                done = terminated or truncated
            outcome = {**base, "episode_seed": episode_seed, "target": info["target"], "head": info["head"],
                       "success": bool(info["success"]), "collision": bool(info["collision"]),
                       "physics_fault": bool(info["physics_fault"]), "time_s": float(info["time_s"]),
                       "decisions": decision}
        finally:
            env.close()
        cache.write_rows(out, TRACE_FIELDS, rows)
        cache.write_rows(out.with_suffix(".outcome.csv"), OUTCOME_FIELDS[:-2], [outcome])
    return {"path": str(out), "cached": cached, "wall_s": time.perf_counter() - t0}


def _q(q: Any) -> dict[str, float]:
    q = [float(x) for x in q]
    return {"q_base": q[0], "q_shoulder": q[1], "q_elbow": q[2], "q_wrist": q[3]}


def sequence(rows: list[dict[str, Any]]) -> tuple[list[str], list[float]]:
    """Run-length compressed sequence of active sub-policies and the time each run starts."""
    seq, times = [], []
    for r in rows:
        p = r["active_policy"]
        if not p:
            continue
        if not seq or seq[-1] != p:
            seq.append(p)
            times.append(round(float(r["time_s"]) - 0.1, 6))  # the step's start time
    return seq, times


def write_fig5(out_dir: Path, trace_csvs: list[Path]) -> dict[str, Path]:
    """Concatenate the per-episode traces into ``trace.csv`` and their outcomes into ``outcomes.csv``."""
    rows, outcomes = [], []
    for path in trace_csvs:
        with open(path, newline="") as fh:
            mine = list(csv.DictReader(fh))
        rows.extend(mine)
        with open(Path(path).with_suffix(".outcome.csv"), newline="") as fh:
            out = next(csv.DictReader(fh))
        seq, times = sequence(mine)
        out["sequence"] = ">".join(seq)
        out["switch_times_s"] = ";".join(f"{t:.1f}" for t in times)
        outcomes.append(out)
    return {"trace": cache.write_rows(out_dir / "trace.csv", TRACE_FIELDS, rows),
            "outcomes": cache.write_rows(out_dir / "outcomes.csv", OUTCOME_FIELDS, outcomes)}


def read_trace(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k in ("wind_speed_ms", "time_s", "q_base", "q_shoulder", "q_elbow", "q_wrist"):
            r[k] = float(r[k])
        r["beaufort"], r["decision"] = int(r["beaufort"]), int(r["decision"])
    return rows


def wind_label(level: int) -> str:
    return "no wind" if level == 0 else f"Beaufort {level} ({wind_speed(level):.2f} m/s)"



TASK_FIELDS = ("beaufort", "wind_speed_ms", "task", "episode_seed", "success", "collision", "time_s", "decisions",
               "sequence", "switch_times_s", "right_order")
TASK_SEED_OFFSET = 10_000  #: Fig. 5's many-task panel resets task i with fig5.episode_seed + this + i


def right_order(seq: list[str]) -> bool:
    """The run-length compressed sequence is exactly global > approach > tightening (C4's order)."""
    return seq == ["global", "approach", "tighten"]


def tasks_job(damper: str, difficulty: str, beaufort: int, wind_angle: float, seed0: int, tasks: int,
              paths: dict[str, str], out_csv: str) -> dict[str, Any]:
    """Fig. 5's many-task panel: the learned hierarchy on ``tasks`` random tasks (random start, random target
    bolt) at one wind load; one row per task with its sequence of sub-policies and their switch times."""
    out = Path(out_csv)
    t0 = time.perf_counter()
    cached = out.is_file()
    if not cached:
        import torch

        from reproductions.hierarchy import HierarchicalAgent

        torch.set_num_threads(1)
        speed = wind_speed(beaufort)
        hier = HierarchicalAgent.load(paths["master"], {n: paths[n] for n in SUB_POLICIES})
        env = hier.make_env(damper, difficulty, wind=speed, wind_angle=None)
        rows = []
        try:
            for i in range(tasks):
                seed = seed0 + TASK_SEED_OFFSET + i
                obs, _ = env.reset(seed=seed)
                steps, done, decisions = [], False, 0
                while not done:
                    obs, _, terminated, truncated, info = env.step(int(np.asarray(hier.predict(obs)).item()))
                    decisions += 1
                    steps += [{"active_policy": s["policy"], "time_s": s["time_s"]} for s in info["trace"]]
                    done = terminated or truncated
                seq, times = sequence(steps)
                rows.append({"beaufort": beaufort, "wind_speed_ms": speed, "task": i, "episode_seed": seed,
                             "success": bool(info["success"]), "collision": bool(info["collision"]),
                             "time_s": float(info["time_s"]), "decisions": decisions, "sequence": ">".join(seq),
                             "switch_times_s": ";".join(f"{t:.1f}" for t in times), "right_order": right_order(seq)})
        finally:
            env.close()
        cache.write_rows(out, TASK_FIELDS, rows)
    return {"path": str(out), "cached": cached, "wall_s": time.perf_counter() - t0}


def write_tasks(out_dir: Path, task_csvs: list[Path]) -> Path | None:
    """``tasks.csv`` (every task of every wind) and ``tasks_summary.csv`` (per wind: success, right order,
    mean switch times of the successful right-order tasks)."""
    rows = []
    for path in task_csvs:
        with open(path, newline="") as fh:
            rows.extend(csv.DictReader(fh))
    if not rows:
        return None
    cache.write_rows(out_dir / "tasks.csv", TASK_FIELDS, rows)
    summary = []
    for level in sorted({int(r["beaufort"]) for r in rows}):
        mine = [r for r in rows if int(r["beaufort"]) == level]
        ok = [r for r in mine if r["success"] in ("True", "1")]
        ordered = [r for r in ok if r["right_order"] in ("True", "1")]
        switch = [[float(t) for t in r["switch_times_s"].split(";")] for r in ordered]
        summary.append({"beaufort": level, "tasks": len(mine), "success_pct": 100 * len(ok) / len(mine),
                        "right_order_pct": 100 * len(ordered) / len(mine),
                        "right_order_of_successes_pct": 100 * len(ordered) / len(ok) if ok else math.nan,
                        "approach_starts_s_mean": float(np.mean([s[1] for s in switch])) if switch else math.nan,
                        "tighten_starts_s_mean": float(np.mean([s[2] for s in switch])) if switch else math.nan,
                        "end_s_mean": float(np.mean([float(r["time_s"]) for r in ordered])) if ordered else math.nan})
    return cache.write_rows(out_dir / "tasks_summary.csv", tuple(summary[0]), summary)

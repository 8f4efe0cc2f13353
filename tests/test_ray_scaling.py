"""experiments/ray_scaling.py: the bounds it measures the Ray backend against (no Ray, no sleeping)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

from reproductions.jobs import Job

_PATH = Path(__file__).resolve().parents[1] / "experiments" / "ray_scaling.py"
_spec = importlib.util.spec_from_file_location("ray_scaling", _PATH)
rs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rs)


def _job(key: str, seconds: float, deps: tuple[str, ...] = (), cpus: int = 1) -> Job:
    return Job(key, key, "train", "ray_scaling:sleep_job", {"seconds": seconds, "config": {"workers": cpus}}, deps=deps)


def test_critical_path_and_greedy_schedule():
    # a(4) -> c(1); b(2); d(2): serial 9, critical path 5
    jobs = [_job("a", 4.0), _job("b", 2.0), _job("c", 1.0, ("a",)), _job("d", 2.0)]
    assert rs.critical_path(jobs) == 5.0
    assert rs.ideal_greedy(jobs, 1) == 9.0
    assert rs.ideal_greedy(jobs, 2) == 5.0  # a | b then d, c after a
    assert rs.ideal_greedy(jobs, 8) == 5.0  # bound by the critical path
    assert rs.ideal_greedy([_job("w", 3.0, cpus=2), _job("x", 3.0)], 2) == 6.0  # a 2-CPU job fills both slots


def test_synthetic_plan_keeps_shape_and_scales_costs():
    real = [Job("t", "train", "train", "m:f", {"config": {"workers": 3}, "folder": "x"}, cost=30.0),
            Job("e", "eval", "eval", "m:f", {"out_csv": "e.csv"}, deps=("t",), cost=10.0)]
    fake = rs.synthetic(real, 4.0)
    assert [(j.key, j.deps, j.kwargs["config"]["workers"]) for j in fake] == [("t", (), 3), ("e", ("t",), 1)]
    assert [j.kwargs["seconds"] for j in fake] == [3.0, 1.0]
    assert rs.max_overlap({"a": {"start": 0, "end": 2}, "b": {"start": 1, "end": 3}, "c": {"start": 2, "end": 4}}) == 2

"""Claim rules on synthetic results: every rule of C1–C6 reaches reproduced, not reproduced and inconclusive
(no rule that cannot fail, none that cannot pass). The inputs are written in the layouts the rules read:
training curves as ``reproductions.fig4.read_curves`` returns them, ``fig5/outcomes.csv``,
``fig5/trace.csv`` and ``table2/table2.csv``."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from reproductions.claims import (INCONCLUSIVE, NOT_REPRODUCED, REPRODUCED, claim_c1, claim_c2, claim_c2_eval,
                                  claim_c3, claim_c4, claim_c5, claim_c6, evaluate_claims)

STEPS = [0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0]


def _seeds(curves: list[list[float]]) -> list[dict[str, list[float]]]:
    return [{"env_steps": STEPS, "return_mean": c, "success_rate": [0.5] * len(c), "collision_rate": [0.1] * len(c),
             "seed": [float(k)] * len(c)} for k, c in enumerate(curves)]


PLAIN = _seeds([[-200, -190, -150, -120, -100, -90], [-200, -180, -160, -110, -95, -85], [-200, -195, -140, -130, -100, -95]])


def test_c2_reproduced_when_imitation_starts_at_plain_ddpgs_final_level_and_keeps_it():
    imit = _seeds([[30, 20, 25, 28, 30, 31], [25, 22, 20, 26, 29, 30], [35, 30, 28, 31, 33, 34]])
    c = claim_c2_eval({"imitation": imit, "ddpg": PLAIN})
    assert c.verdict == REPRODUCED and "t* = 0" in c.numbers[0]


def test_c2_not_reproduced_when_fine_tuning_loses_the_clone():
    imit = _seeds([[30, -200, -200, -199, -180, -150], [25, -200, -190, -195, -170, -140], [35, -199, -200, -185, -160, -145]])
    c = claim_c2_eval({"imitation": imit, "ddpg": PLAIN})
    assert c.verdict == NOT_REPRODUCED and "ends below" in c.cause


def test_c2_not_reproduced_when_imitation_is_slow():
    imit = _seeds([[-200, -199, -198, -150, -95, -80]] * 3)
    assert claim_c2_eval({"imitation": imit, "ddpg": PLAIN}).verdict == NOT_REPRODUCED


def test_c2_inconclusive_with_too_few_seeds():
    imit = _seeds([[30, 20, 25, 28, 30, 31]])
    assert claim_c2_eval({"imitation": imit, "ddpg": PLAIN}).verdict == INCONCLUSIVE


# ---- C1–C6 ---------------------------------------------------------------------------------------------


def _runs(curves, offsets=(0.0, 2.0, -2.0), steps_per_episode=100):
    """Training curves (``read_curves`` layout) of one arm: the same curve per seed, shifted by ``offsets``."""
    out = []
    for k, off in enumerate(offsets):
        c = np.asarray(curves[k] if isinstance(curves, list) else curves, dtype=float) + off
        out.append({"return": c.tolist(), "env_steps": [steps_per_episode * (i + 1) for i in range(len(c))]})
    return out


def _rise(n_rise, n_flat, lo=-200.0, hi=50.0):
    return np.concatenate([np.linspace(lo, hi, n_rise), np.full(n_flat, hi)])


def _wiggle(n, level, amplitude):
    """A flat curve alternating level +- amplitude (its std over any even window is the amplitude)."""
    return level + amplitude * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)


def test_every_claim_is_inconclusive_without_results(tmp_path):
    claims = evaluate_claims(tmp_path)
    assert [c.cid for c in claims] == ["C1", "C2", "C3", "C4", "C5", "C6"]
    assert all(c.verdict == INCONCLUSIVE for c in claims)


# C1: DDQN ends above DQN (CI above 0) and its smoothed mean curve settles by episode 500.
def test_c1_reproduced_when_ddqn_settles_early_above_dqn():
    c = claim_c1({"a": {"ddqn": _runs(_rise(300, 700)), "dqn": _runs(np.full(1000, -100.0))}})
    assert c.verdict == REPRODUCED


@pytest.mark.parametrize("case", ["ends below", "settles late"])
def test_c1_not_reproduced(case):
    if case == "ends below":
        arms = {"ddqn": _runs(np.full(1000, -100.0)), "dqn": _runs(_rise(300, 700))}
    else:  # above DQN at the end, but still rising until episode 800
        arms = {"ddqn": _runs(_rise(800, 200)), "dqn": _runs(np.full(1000, -100.0))}
    c = claim_c1({"a": arms})
    assert c.verdict == NOT_REPRODUCED
    settle = int(c.numbers[1].rsplit(": ", 1)[1])
    assert (settle > 500) == (case == "settles late")


def test_c1_inconclusive_when_too_short_to_show_settling():
    c = claim_c1({"a": {"ddqn": _runs(_rise(100, 100)), "dqn": _runs(np.full(200, -100.0))}})
    assert c.verdict == INCONCLUSIVE and "only 200 episodes" in c.cause


# C2 from the training returns (no evaluation curves): imitation's early return vs DDPG's.
def test_c2_training_rule_reproduced_when_imitation_starts_where_ddpg_ends():
    b = {"imitation": _runs(np.full(100, 50.0)), "ddpg": _runs(np.linspace(-200, 0, 100))}
    assert claim_c2({"b": b}).verdict == REPRODUCED


def test_c2_training_rule_not_reproduced_when_imitation_starts_no_better():
    b = {"imitation": _runs(np.linspace(-210, -10, 100)), "ddpg": _runs(np.linspace(-200, 0, 100))}
    assert claim_c2({"b": b}).verdict == NOT_REPRODUCED


@pytest.mark.parametrize("imitation", ["ahead, short of DDPG's end", "did not run"])
def test_c2_training_rule_inconclusive(imitation):
    imit = _runs(np.linspace(-180, 20, 100)) if imitation.startswith("ahead") else "agents.imitation unavailable"
    c = claim_c2({"b": {"imitation": imit, "ddpg": _runs(np.linspace(-200, 0, 100))}})
    assert c.verdict == INCONCLUSIVE


# C3: approach's final return higher (CI above 0) and steadier (lower std) than tightening's.
def test_c3_reproduced_when_approach_is_higher_and_steadier():
    c = claim_c3({"c": {"approach": _runs(_wiggle(100, 50, 1)), "tighten": _runs(_wiggle(100, 0, 20))}})
    assert c.verdict == REPRODUCED


@pytest.mark.parametrize("case", ["lower", "higher but noisier"])
def test_c3_not_reproduced(case):
    if case == "lower":
        arms = {"approach": _runs(_wiggle(100, 0, 1)), "tighten": _runs(_wiggle(100, 50, 1))}
    else:
        arms = {"approach": _runs(_wiggle(100, 50, 20)), "tighten": _runs(_wiggle(100, 0, 1))}
    assert claim_c3({"c": arms}).verdict == NOT_REPRODUCED


def test_c3_inconclusive_within_the_seed_noise():
    arms = {"approach": _runs(_wiggle(100, 0, 1), offsets=(-10, 0, 10)),
            "tighten": _runs(_wiggle(100, 0, 5), offsets=(-5, 1, 4))}
    c = claim_c3({"c": arms})
    assert c.verdict == INCONCLUSIVE and "noise" in c.cause


# C4 and C5 read fig5/outcomes.csv and fig5/trace.csv.
OUTCOME_FIELDS = ("agent", "beaufort", "sequence", "switch_times_s", "success", "collision", "time_s")
TRACE_FIELDS = ("agent", "beaufort", "wind_speed_ms", "decision", "time_s", "q_base", "q_shoulder", "q_elbow", "q_wrist")
WINDS = (0, 2, 3)


def _write(path: Path, fields, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def _outcomes(fig5: Path, sequences: dict[int, str], success: bool = True, agents=("hierarchical",)) -> None:
    rows = [{"agent": agent, "beaufort": b, "sequence": seq, "switch_times_s": "0.0;8.0;9.0", "success": int(success),
             "collision": int(not success), "time_s": 10.0} for agent in agents for b, seq in sequences.items()]
    _write(fig5 / "outcomes.csv", OUTCOME_FIELDS, rows)


ORDER = "global>approach>tighten"


def test_c4_reproduced_when_every_wind_runs_the_three_phases_in_order(tmp_path):
    _outcomes(tmp_path, {b: ORDER for b in WINDS}, agents=("hierarchical", "scripted reference"))
    assert claim_c4(tmp_path).verdict == REPRODUCED


@pytest.mark.parametrize("case", ["order broken", "episode failed"])
def test_c4_not_reproduced(tmp_path, case):
    if case == "order broken":
        _outcomes(tmp_path, {0: ORDER, 2: "global>approach>global>approach>tighten", 3: ORDER})
    else:
        _outcomes(tmp_path, {b: ORDER for b in WINDS}, success=False)
    claim = claim_c4(tmp_path)
    assert claim.verdict == NOT_REPRODUCED
    if case == "order broken":  # the cause names the wind that broke it, and how
        assert claim.cause.endswith("Beaufort 2: completed out of order (global > approach > global > approach > "
                                    "tighten), after 4 switches"), claim.cause
    else:
        assert "Beaufort 0: a collision in the tighten policy" in claim.cause, claim.cause


def test_c4_inconclusive_without_a_learned_hierarchy_trace(tmp_path):
    _outcomes(tmp_path, {b: ORDER for b in WINDS}, agents=("scripted reference",))
    assert claim_c4(tmp_path).verdict == INCONCLUSIVE


def _traces(fig5: Path, deviation: float, duration: float = 3.0, dt: float = 0.1) -> None:
    """Joint traces of the learned hierarchy: the windy runs offset by ``deviation`` rad on every joint."""
    rows = []
    for b in WINDS:
        for i in range(int(round(duration / dt)) + 1):
            t = i * dt
            q = [math.sin(t + j) + (deviation if b else 0.0) for j in range(4)]
            rows.append(dict(zip(TRACE_FIELDS, ("hierarchical", b, 1.5 * b, i // 10, round(t, 3), *q))))
    _write(fig5 / "trace.csv", TRACE_FIELDS, rows)


def test_c5_reproduced_when_wind_barely_changes_successful_trajectories(tmp_path):
    _traces(tmp_path, 0.05)
    _outcomes(tmp_path, {b: ORDER for b in WINDS})
    assert claim_c5(tmp_path).verdict == REPRODUCED


def test_c5_not_reproduced_when_wind_changes_the_trajectories_a_lot(tmp_path):
    _traces(tmp_path, 0.5)
    _outcomes(tmp_path, {b: ORDER for b in WINDS})
    assert claim_c5(tmp_path).verdict == NOT_REPRODUCED


@pytest.mark.parametrize(("case", "cause"), [("between the thresholds", "between the two thresholds"),
                                             ("fails under every wind", "fails the task the same way"),
                                             ("too short", "too early to compare")])
def test_c5_inconclusive(tmp_path, case, cause):
    _traces(tmp_path, 0.2 if case == "between the thresholds" else 0.05, duration=1.0 if case == "too short" else 3.0)
    _outcomes(tmp_path, {b: ORDER for b in WINDS}, success=case != "fails under every wind")
    c = claim_c5(tmp_path)
    assert c.verdict == INCONCLUSIVE and cause in c.cause


# C6 reads table2/table2.csv (means over seeds per damper, difficulty and architecture).
TABLE2_FIELDS = ("damper", "difficulty", "architecture", "success_pct_mean", "collision_pct_mean", "path_length_mean",
                 "completion_time_s_mean")
#: success % of (hierarchical, single-policy): the gap grows with difficulty, FDZ-5F is harder than FD-5
SUCCESS = {("FD-5", "low"): (90, 80), ("FD-5", "high"): (80, 50), ("FDZ-5F", "low"): (85, 70), ("FDZ-5F", "high"): (70, 30)}


def _table2(folder: Path, edit=None) -> None:
    rows = []
    for (damper, diff), (hier, single) in SUCCESS.items():
        for arch, success, worse in (("hierarchical", hier, 0), ("single-policy", single, 1)):
            rows.append({"damper": damper, "difficulty": diff, "architecture": arch, "success_pct_mean": success,
                         "collision_pct_mean": 5 + 10 * worse, "path_length_mean": 1.0 + 0.5 * worse,
                         "completion_time_s_mean": 8.0 + 4 * worse})
    if edit:
        edit(rows)
    _write(folder / "table2.csv", TABLE2_FIELDS, rows)


def _row(rows, damper, diff, arch):
    return next(r for r in rows if (r["damper"], r["difficulty"], r["architecture"]) == (damper, diff, arch))


def test_c6_reproduced_when_the_hierarchy_wins_everywhere(tmp_path):
    _table2(tmp_path)
    c = claim_c6(tmp_path)
    assert c.verdict == REPRODUCED and all("-> reproduced" in n for n in c.numbers if n.startswith("part"))


@pytest.mark.parametrize("part", ["a", "b", "c"])
def test_c6_not_reproduced_when_any_part_fails(tmp_path, part):
    def edit(rows):
        if part == "a":  # a longer path in one setting
            _row(rows, "FD-5", "low", "hierarchical")["path_length_mean"] = 2.0
        elif part == "b":  # FD-5's gap shrinks with difficulty: 10 pp at low, 5 pp at high
            _row(rows, "FD-5", "high", "single-policy")["success_pct_mean"] = 75
        else:  # FDZ-5F easier than FD-5 for the hierarchy at low difficulty
            _row(rows, "FDZ-5F", "low", "hierarchical")["success_pct_mean"] = 95
            _row(rows, "FDZ-5F", "low", "single-policy")["success_pct_mean"] = 85

    _table2(tmp_path, edit)
    c = claim_c6(tmp_path)
    assert c.verdict == NOT_REPRODUCED and f"part ({part}): " in " ".join(c.numbers)
    assert any(n.startswith(f"part ({part})") and n.endswith("not reproduced") for n in c.numbers)


def test_c6_inconclusive_when_a_metric_is_undefined(tmp_path):
    def edit(rows):  # the single policy never succeeds at FDZ-5F high: no path length or completion time
        r = _row(rows, "FDZ-5F", "high", "single-policy")
        r.update(success_pct_mean=0, path_length_mean="", completion_time_s_mean="")

    _table2(tmp_path, edit)
    c = claim_c6(tmp_path)
    assert c.verdict == INCONCLUSIVE and any("undecidable" in n for n in c.numbers)


def test_robustness_lines_report_the_masters_wind_sweep_and_say_when_it_is_missing(tmp_path):
    from reproductions.claims import robustness_lines

    assert robustness_lines(tmp_path)[0].startswith("not measured")
    (tmp_path / "subpolicies").mkdir()
    rows = ["policy,damper,difficulty,seed,start,beaufort,wind_speed_ms,in_training_range,episodes,success,collision,path"]
    for seed, (s4, s5) in enumerate([(10, 0), (30, 20)]):
        rows.append(f"master,FD-5,low,{seed},free,4,6.7,False,20,{s4},50,m{seed}.pt")
        rows.append(f"master,FD-5,low,{seed},free,5,9.35,False,20,{s5},60,m{seed}.pt")
        rows.append(f"global,FD-5,low,{seed},free,4,6.7,False,20,99,1,g{seed}.pt")
    (tmp_path / "subpolicies" / "wind_sweep.csv").write_text("\n".join(rows) + "\n")
    (line,) = robustness_lines(tmp_path)
    assert "2 seeds x 20 episodes" in line
    assert "Beaufort 4: 20 % (beyond the training winds); Beaufort 5: 10 % (beyond the training winds)" in line

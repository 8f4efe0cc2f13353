"""The claims report: C1–C6 of the design brief, each decided by an explicit numeric rule from OUR CSVs.

Inputs (under the results folder): ``fig4/<panel>/<method>/seed<k>.csv``, ``fig5/trace.csv`` and
``fig5/outcomes.csv``, ``table2/per_seed.csv`` and ``table2/table2.csv``. The paper's numbers are
never read here. Output: ``claims.md`` (verdict, rule, numbers, likely cause when not reproduced) and
``claims.csv`` (claim, verdict, rule, numbers).

Verdicts: ``reproduced`` (the rule holds), ``not reproduced`` (the rule fails as stated next to it),
``inconclusive`` (the data cannot decide: an arm did not run, a metric is undefined, or the
difference is within the noise as stated by the rule).

Shared definitions: a seed's *final return* is its mean episode return over the last 20% of its
training episodes; differences between methods are means over seeds with a 95% percentile bootstrap
CI over seeds (:func:`reproductions.stats.bootstrap_diff_ci`).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reproductions import stats

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"
FINAL_FRACTION = 0.2
SETTLE_WINDOW = 50  # episodes, smoothing of the settle test
SETTLE_BAND = 0.10  # fraction of the smoothed curve's range
SETTLE_BY = 500  # episodes (the paper's "about 500 rounds")
SETTLE_MIN_EPISODES = 600  # fewer episodes cannot show settling by 500 and staying there
C5_SMALL, C5_LARGE = 0.10, 0.30  # rad, RMS joint deviation from the no-wind run
C5_MIN_TIME = 2.0  # s of common trajectory needed to compare


@dataclass
class Claim:
    cid: str
    statement: str
    verdict: str
    rule: str
    numbers: list[str] = field(default_factory=list)
    cause: str = ""


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _ci(d: float, lo: float, hi: float, digits: int = 2) -> str:
    return f"{_fmt(d, digits)} [95% CI {_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def _final(returns: list[float]) -> float:
    n = len(returns)
    if n == 0:
        return math.nan
    k = max(1, int(round(FINAL_FRACTION * n)))
    return float(np.mean(returns[-k:]))


def _final_std(returns: list[float]) -> float:
    n = len(returns)
    if n == 0:
        return math.nan
    k = max(1, int(round(FINAL_FRACTION * n)))
    return float(np.std(returns[-k:]))


def _curves(fig4_dir: Path) -> dict[str, dict[str, Any]]:
    from reproductions.fig4 import read_curves

    return read_curves(fig4_dir) if fig4_dir.is_dir() else {}


def _missing(cid: str, statement: str, rule: str, what: str) -> Claim:
    return Claim(cid, statement, INCONCLUSIVE, rule, [f"{what} not produced in this results folder"],
                 f"run `plmr reproduce {what.split('/')[0]}` first")


# --------------------------------------------------------------------------------------------------
def settle_episode(curve: np.ndarray) -> int | None:
    """First episode (1-based) after which the smoothed curve stays within the band around its final value."""
    sm = stats.moving_average(curve, SETTLE_WINDOW)
    if sm.size == 0:
        return None
    final = sm[-1]
    band = SETTLE_BAND * max(float(sm.max() - sm.min()), 1e-9)
    outside = np.nonzero(np.abs(sm - final) > band)[0]
    return 1 if outside.size == 0 else int(outside[-1]) + 2


def claim_c1(fig4: dict[str, Any]) -> Claim:
    statement = "Fig. 4a: the DDQN master settles within ~500 episodes and ends above DQN."
    rule = (f"(i) ends above: mean over seeds of the final return (last {FINAL_FRACTION:.0%} of episodes) DDQN − DQN "
            f"> 0 with the 95% bootstrap CI above 0; (ii) settles: the seed-mean DDQN curve, smoothed over "
            f"{SETTLE_WINDOW} episodes, stays within ±{SETTLE_BAND:.0%} of its range around its final value from "
            f"episode ≤ {SETTLE_BY} on (decidable only with ≥ {SETTLE_MIN_EPISODES} episodes). Reproduced: (i) and (ii). "
            "Not reproduced: the CI is entirely below 0, or (ii) is decidable and fails. Otherwise inconclusive.")
    a = fig4.get("a")
    if not a:
        return _missing("C1", statement, rule, "fig4/a")
    ddqn, dqn = a.get("ddqn"), a.get("dqn")
    if not isinstance(ddqn, list) or not isinstance(dqn, list) or not ddqn or not dqn:
        return Claim("C1", statement, INCONCLUSIVE, rule, ["an arm of Fig. 4a has no data"])
    fd = [_final(s["return"]) for s in ddqn]
    fq = [_final(s["return"]) for s in dqn]
    d, lo, hi = stats.bootstrap_diff_ci(fd, fq)
    n = min(len(s["return"]) for s in ddqn)
    mean_curve = np.mean([np.asarray(s["return"][:n]) for s in ddqn], axis=0) if n else np.zeros(0)
    settle = settle_episode(mean_curve)
    nums = [f"final return DDQN {_fmt(float(np.mean(fd)))} vs DQN {_fmt(float(np.mean(fq)))} "
            f"({len(fd)} vs {len(fq)} seeds); difference {_ci(d, lo, hi)}",
            f"DDQN episodes per seed (shortest) {n}; settle episode of the smoothed mean curve: {settle}"]
    above = lo > 0
    settles = None if n < SETTLE_MIN_EPISODES else (settle is not None and settle <= SETTLE_BY)
    if above and settles:
        verdict = REPRODUCED
    elif hi < 0 or settles is False:
        verdict = NOT_REPRODUCED
    else:
        verdict = INCONCLUSIVE
    cause = ""
    if verdict != REPRODUCED:
        parts = []
        if settles is None:
            parts.append(f"the master trained for only {n} episodes per seed (< {SETTLE_MIN_EPISODES}), so settling "
                         "by ~500 episodes cannot be shown")
        if not above:
            parts.append("DDQN and DQN final returns are not separated beyond the seed-to-seed noise ("
                         "both masters switch between the same frozen sub-policies)")
        cause = "; ".join(parts)
    return Claim("C1", statement, verdict, rule, nums, cause)


def _first_half_mean(seed: dict[str, list[float]], budget: float) -> float:
    r = [ret for ret, st in zip(seed["return"], seed["env_steps"]) if st <= budget / 2]
    return float(np.mean(r)) if r else math.nan


C2_FRACTION = 0.2  # issue #4: reach plain DDPG's final evaluation return within a fifth of the budget
C2_MIN_SEEDS = 3


def claim_c2_eval(evals: dict[str, list[dict[str, list[float]]]]) -> Claim:
    """C2 from Fig. 4b's noise-free evaluation curves (``fig4/b/<method>/eval_seed<k>.csv``)."""
    statement = "Fig. 4b: the imitation-initialised global policy learns far faster than plain DDPG."
    rule = (f"on the noise-free evaluations (seed-mean curve of evaluation return vs env steps): F = plain DDPG's final "
            f"evaluation return (mean over seeds); t* = the first evaluation at which the imitation arm's mean is >= F. "
            f"Reproduced: t* <= {C2_FRACTION:g} x the budget AND the imitation arm's final evaluation return is not "
            f"below DDPG's (95% bootstrap CI of imitation - DDPG not entirely below 0). Not reproduced: t* > "
            f"{C2_FRACTION:g} x the budget (or never), or imitation ends below DDPG (CI entirely below 0). Inconclusive "
            f"with fewer than {C2_MIN_SEEDS} seeds per arm.")
    imit, plain = evals.get("imitation", []), evals.get("ddpg", [])
    n_imit, n_plain = len(imit), len(plain)
    n = min([len(sd["env_steps"]) for sd in imit + plain] or [0])
    if n_imit < C2_MIN_SEEDS or n_plain < C2_MIN_SEEDS or n == 0:
        return Claim("C2", statement, INCONCLUSIVE, rule, [f"evaluation curves: imitation {n_imit}, DDPG {n_plain} seeds"],
                     f"fewer than {C2_MIN_SEEDS} seeds with evaluations per arm")
    steps = np.asarray(imit[0]["env_steps"][:n])
    budget = float(max(sd["env_steps"][-1] for sd in imit + plain))
    mean_imit = np.mean([sd["return_mean"][:n] for sd in imit], axis=0)
    final_plain = [sd["return_mean"][-1] for sd in plain]
    final_imit = [sd["return_mean"][-1] for sd in imit]
    target = float(np.mean(final_plain))
    hit = np.nonzero(mean_imit >= target)[0]
    t_star = float(steps[hit[0]]) if hit.size else math.inf
    d, lo, hi = stats.bootstrap_diff_ci(final_imit, final_plain)
    succ0 = float(np.mean([sd["success_rate"][0] for sd in imit]))
    nums = [f"DDPG final evaluation return F = {_fmt(target)} ({n_plain} seeds); imitation reaches it at "
            f"t* = {'never' if not hit.size else f'{t_star:.0f}'} env steps of {budget:.0f} "
            f"(limit {C2_FRACTION * budget:.0f})",
            f"imitation at step 0 (cloned actor): return {_fmt(float(mean_imit[0]))}, success {succ0:.0%}",
            f"final evaluation return imitation {_fmt(float(np.mean(final_imit)))} vs DDPG {_fmt(target)}; "
            f"difference {_ci(d, lo, hi)}"]
    if t_star <= C2_FRACTION * budget and not hi < 0:
        return Claim("C2", statement, REPRODUCED, rule, nums)
    cause = ("the imitation-initialised policy ends below plain DDPG: fine-tuning loses the cloned behaviour" if hi < 0
             else "the imitation arm does not reach plain DDPG's final level early enough")
    return Claim("C2", statement, NOT_REPRODUCED, rule, nums, cause)


def claim_c2(fig4: dict[str, Any], evals: dict[str, list[dict[str, list[float]]]] | None = None) -> Claim:
    """C2 from the evaluation curves when Fig. 4b has them (issue #4's rule), else from the training returns."""
    if evals and evals.get("imitation") and evals.get("ddpg"):
        return claim_c2_eval(evals)
    statement = "Fig. 4b: the imitation-initialised global policy learns far faster than plain DDPG."
    rule = ("early return = mean episode return over the first half of the env-step budget, per seed. Reproduced: "
            "imitation − DDPG early return > 0 with the 95% bootstrap CI above 0, AND imitation's early return ≥ "
            "DDPG's final return (last 20% of episodes) — i.e. it starts where DDPG ends. Not reproduced: the "
            "early-return difference ≤ 0. Otherwise inconclusive. If the imitation arm did not run: inconclusive.")
    b = fig4.get("b")
    if not b:
        return _missing("C2", statement, rule, "fig4/b")
    imit, plain = b.get("imitation"), b.get("ddpg")
    if isinstance(imit, str):
        return Claim("C2", statement, INCONCLUSIVE, rule, [f"imitation arm: {imit}"],
                     "the imitation-learning module (agents.imitation) was not available when this ran, so the "
                     "claim could not be tested; nothing is substituted for it")
    if not isinstance(plain, list) or not plain or not imit:
        return Claim("C2", statement, INCONCLUSIVE, rule, ["an arm of Fig. 4b has no data"])
    budget = max(max(s["env_steps"]) for s in plain + imit if s["env_steps"])
    ei = [_first_half_mean(s, budget) for s in imit]
    ep = [_first_half_mean(s, budget) for s in plain]
    fp = [_final(s["return"]) for s in plain]
    d, lo, hi = stats.bootstrap_diff_ci(ei, ep)
    nums = [f"early return imitation {_fmt(float(np.nanmean(ei)))} vs DDPG {_fmt(float(np.nanmean(ep)))}; "
            f"difference {_ci(d, lo, hi)}", f"DDPG final return {_fmt(float(np.mean(fp)))}"]
    if lo > 0 and np.nanmean(ei) >= np.mean(fp):
        verdict, cause = REPRODUCED, ""
    elif d <= 0:
        verdict, cause = NOT_REPRODUCED, "the imitation-initialised actor does not start better than plain DDPG here"
    else:
        verdict, cause = INCONCLUSIVE, "imitation is ahead, but not by the margin the rule asks"
    return Claim("C2", statement, verdict, rule, nums, cause)


def claim_c3(fig4: dict[str, Any]) -> Claim:
    statement = "Fig. 4c: local approach reaches a higher, steadier reward than local tightening."
    rule = ("higher: mean over seeds of the final return (last 20% of episodes) approach − tightening, 95% bootstrap "
            "CI above 0; steadier: mean over seeds of the std of those final returns is lower for approach. "
            "Reproduced: higher and steadier. Not reproduced: the CI is entirely below 0, or approach is higher "
            "(CI above 0) but not steadier. Otherwise inconclusive.")
    c = fig4.get("c")
    if not c:
        return _missing("C3", statement, rule, "fig4/c")
    ap, ti = c.get("approach"), c.get("tighten")
    if not isinstance(ap, list) or not isinstance(ti, list) or not ap or not ti:
        return Claim("C3", statement, INCONCLUSIVE, rule, ["an arm of Fig. 4c has no data"])
    fa, ft = [_final(s["return"]) for s in ap], [_final(s["return"]) for s in ti]
    sa, st = float(np.mean([_final_std(s["return"]) for s in ap])), float(np.mean([_final_std(s["return"]) for s in ti]))
    d, lo, hi = stats.bootstrap_diff_ci(fa, ft)
    nums = [f"final return approach {_fmt(float(np.mean(fa)))} vs tightening {_fmt(float(np.mean(ft)))}; difference "
            f"{_ci(d, lo, hi)}", f"std of final returns: approach {_fmt(sa)} vs tightening {_fmt(st)}"]
    higher, steadier = lo > 0, sa < st
    if higher and steadier:
        verdict, cause = REPRODUCED, ""
    elif hi < 0 or (higher and not steadier):
        verdict = NOT_REPRODUCED
        cause = ("in our model a tightening episode starts with the socket already on the bolt head, so its dense "
                 "reward is high from the first step, while approach must first find the head" if hi < 0 else
                 "approach ends higher but its returns fluctuate more")
    else:
        verdict, cause = INCONCLUSIVE, "the difference is within the seed-to-seed noise"
    if verdict != REPRODUCED and max(np.mean(fa), np.mean(ft)) < -150.0:
        cause = ("both local policies still end most training episodes in a collision (final returns near the −200 "
                 "penalty) at this budget, so the curves compare collision rates, not the converged reward levels "
                 "of Fig. 4c")
    return Claim("C3", statement, verdict, rule, nums, cause)


# --------------------------------------------------------------------------------------------------
def _flag(value: str) -> bool:
    """A CSV boolean as the reproductions write it ("1"/"0" or "True"/"False")."""
    return value in ("1", "True")


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def claim_c4(fig5_dir: Path) -> Claim:
    statement = ("Fig. 5a: the master runs global → approach → tightening in that order "
                 "(paper: ~0–8 s, 8–9 s, 9–10 s).")
    rule = ("for the learned hierarchy under every wind load of Fig. 5: the run-length-compressed sequence of "
            "active sub-policies is exactly global > approach > tighten and the episode succeeds. Reproduced: "
            "all winds. Not reproduced: any wind breaks it. (Switch times are reported, not judged: our model's "
            "time scale differs.)")
    path = fig5_dir / "outcomes.csv"
    if not path.is_file():
        return _missing("C4", statement, rule, "fig5")
    rows = _read_csv(path)
    learned = [r for r in rows if r["agent"] == "hierarchical"]
    if not learned:
        return Claim("C4", statement, INCONCLUSIVE, rule, ["no learned-hierarchy trace"])
    nums, ok, broken = [], True, []
    for r in learned:
        good = r["sequence"] == "global>approach>tighten" and _flag(r["success"])
        ok &= good
        if not good:
            broken.append(_c4_failure(r))
        nums.append(f"Beaufort {r['beaufort']}: sequence {r['sequence'] or '(none)'} starting at "
                    f"{r['switch_times_s'] or '-'} s; success {r['success']}, collision {r['collision']}, "
                    f"ended at {_fmt(float(r['time_s']), 1)} s")
    for r in rows:
        if r["agent"] != "hierarchical":
            nums.append(f"({r['agent']}, Beaufort {r['beaufort']}: {r['sequence']} at {r['switch_times_s']} s, "
                        f"success {r['success']})")
    tasks = fig5_dir / "tasks_summary.csv"
    if tasks.is_file():  # the many-task panel, reported beside the rule (the rule judges the Fig. 5 task)
        for r in _read_csv(tasks):
            nums.append(f"(many tasks, Beaufort {r['beaufort']}: {_fmt(float(r['success_pct']), 0)} % of {r['tasks']} "
                        f"completed, {_fmt(float(r['right_order_pct']), 0)} % completed in the order global > "
                        f"approach > tighten)")
    cause = "" if ok else "the learned hierarchy breaks the sequence under " + "; ".join(broken)
    return Claim("C4", statement, REPRODUCED if ok else NOT_REPRODUCED, rule, nums, cause)


def _c4_failure(row: dict[str, str]) -> str:
    """How one Fig. 5 run of the learned hierarchy broke C4's rule, e.g. "Beaufort 3: a collision in the global"."""
    seq = [s for s in row["sequence"].split(">") if s]
    last = seq[-1] if seq else "no"
    if _flag(row["collision"]):
        how = f"a collision in the {last} policy"
    elif _flag(row["success"]):
        how = f"completed out of order ({' > '.join(seq)})"
    else:
        how = f"no completion by {_fmt(float(row['time_s']), 0)} s, last in the {last} policy"
    if len(seq) > 3:
        how += f", after {len(seq) - 1} switches"
    return f"Beaufort {row['beaufort']}: {how}"


def claim_c5(fig5_dir: Path) -> Claim:
    statement = "Fig. 5b: joint trajectories change little across wind loads within Beaufort 3."
    rule = (f"learned hierarchy: for each windy run, the RMS over the common time span (≥ {C5_MIN_TIME:.0f} s) of "
            f"the joint-position difference to the no-wind run, max over the four joints. Reproduced: ≤ {C5_SMALL} "
            f"rad for every wind AND the hierarchy completes the task under every wind (a policy that fails the "
            f"same way under every wind says nothing about robustness). Not reproduced: > {C5_LARGE} rad for any "
            f"wind. Otherwise (or a common span < {C5_MIN_TIME:.0f} s) inconclusive.")
    path = fig5_dir / "trace.csv"
    if not path.is_file():
        return _missing("C5", statement, rule, "fig5")
    from reproductions.fig5 import read_trace

    rows = [r for r in read_trace(path) if r["agent"] == "hierarchical"]
    levels = sorted({r["beaufort"] for r in rows})
    if 0 not in levels or len(levels) < 2:
        return Claim("C5", statement, INCONCLUSIVE, rule, ["no no-wind reference run"])
    keys = ("q_base", "q_shoulder", "q_elbow", "q_wrist")
    ref = {round(r["time_s"], 3): r for r in rows if r["beaufort"] == 0}
    worst, nums, short = 0.0, [], False
    for level in levels:
        if level == 0:
            continue
        mine = {round(r["time_s"], 3): r for r in rows if r["beaufort"] == level}
        common = sorted(set(ref) & set(mine))
        span = (common[-1] - common[0]) if common else 0.0
        short |= span < C5_MIN_TIME
        rms = max(math.sqrt(np.mean([(mine[t][k] - ref[t][k]) ** 2 for t in common])) for k in keys) if common else math.nan
        worst = max(worst, rms) if math.isfinite(rms) else worst
        nums.append(f"Beaufort {level}: max-joint RMS deviation from no wind {_fmt(rms, 3)} rad over {_fmt(span, 1)} s")
    outcomes = fig5_dir / "outcomes.csv"
    learned = [r for r in _read_csv(outcomes) if r["agent"] == "hierarchical"] if outcomes.is_file() else []
    all_succeed = bool(learned) and all(_flag(r["success"]) for r in learned)
    nums.append(f"learned hierarchy completes the task under {sum(r['success'] in ('1', 'True') for r in learned)} "
                f"of {len(learned)} winds")
    if short:
        verdict = INCONCLUSIVE
        cause = "an episode ended (collision or success) too early to compare trajectories"
    elif worst <= C5_SMALL and not all_succeed:
        verdict = INCONCLUSIVE
        cause = ("the trajectories barely change with the wind, but the learned hierarchy fails the task the same "
                 "way under every wind (see C4), so this does not show a robust policy")
    elif worst <= C5_SMALL:
        verdict, cause = REPRODUCED, ""
    elif worst > C5_LARGE:
        verdict, cause = NOT_REPRODUCED, ("wind changes the learned policies' trajectories a lot (the master picks "
                                          "different sub-policies, or the sub-policies react to the noisy state)")
    else:
        verdict, cause = INCONCLUSIVE, "deviation between the two thresholds"
    return Claim("C5", statement, verdict, rule, nums, cause)


# --------------------------------------------------------------------------------------------------
def _val(r: dict[str, str], k: str) -> float:
    try:
        return float(r[k])
    except (KeyError, TypeError, ValueError):
        return math.nan


def claim_c6(table2_dir: Path) -> Claim:
    statement = ("Table 2: hierarchical beats single-policy on success, collision, path length and time in all four "
                 "settings; the gap grows with difficulty; FDZ-5F is harder than FD-5.")
    rule = ("means over training seeds from table2.csv. (a) beats: hierarchical success higher, collision lower, "
            "path length and completion time shorter, in every setting (a comparison with a metric undefined, "
            "i.e. no successful episode, is undecidable); (b) gap grows: (hier − single) success at high > at "
            "low, for each damper; (c) FDZ-5F harder: success of FDZ-5F < FD-5 for each difficulty and "
            "architecture. Each part: reproduced if every decidable comparison holds and none is undecidable; "
            "not reproduced if any decidable comparison fails; else inconclusive. C6: reproduced if (a), (b), (c) "
            "all are; not reproduced if any is not; else inconclusive.")
    path = table2_dir / "table2.csv"
    if not path.is_file():
        return _missing("C6", statement, rule, "table2")
    rows = {(r["damper"], r["difficulty"], r["architecture"]): r for r in _read_csv(path)}
    settings = sorted({(d, diff) for d, diff, _ in rows}, key=lambda s: (s[0], s[1] != "low"))
    parts: dict[str, tuple[int, int, int]] = {}
    nums = []
    # (a)
    held = failed = undecided = 0
    for d, diff in settings:
        h, s = rows.get((d, diff, "hierarchical")), rows.get((d, diff, "single-policy"))
        if h is None or s is None:
            undecided += 4
            continue
        cmp = []
        for metric, better in (("success_pct", 1), ("collision_pct", -1), ("path_length", -1), ("completion_time_s", -1)):
            hv, sv = _val(h, f"{metric}_mean"), _val(s, f"{metric}_mean")
            if not (math.isfinite(hv) and math.isfinite(sv)):
                undecided += 1
                cmp.append(f"{metric} {_fmt(hv, 1)} vs {_fmt(sv, 1)} (undecidable)")
                continue
            win = (hv - sv) * better > 0
            held += win
            failed += not win
            cmp.append(f"{metric} {_fmt(hv, 1)} vs {_fmt(sv, 1)} ({'holds' if win else 'fails'})")
        nums.append(f"(a) {d} {diff}, hierarchical vs single-policy: " + "; ".join(cmp))
    parts["a"] = (held, failed, undecided)
    # (b)
    held = failed = undecided = 0
    for d in sorted({d for d, _ in settings}):
        gaps = {}
        for diff in ("low", "high"):
            h, s = rows.get((d, diff, "hierarchical")), rows.get((d, diff, "single-policy"))
            gaps[diff] = (_val(h, "success_pct_mean") - _val(s, "success_pct_mean")) if h and s else math.nan
        if not all(math.isfinite(g) for g in gaps.values()):
            undecided += 1
            continue
        win = gaps["high"] > gaps["low"]
        held += win
        failed += not win
        nums.append(f"(b) {d}: success gap (hier − single) low {_fmt(gaps['low'], 1)} pp, high {_fmt(gaps['high'], 1)} pp "
                    f"({'holds' if win else 'fails'})")
    parts["b"] = (held, failed, undecided)
    # (c)
    held = failed = undecided = 0
    for diff in ("low", "high"):
        for arch in ("hierarchical", "single-policy"):
            a, b = rows.get(("FD-5", diff, arch)), rows.get(("FDZ-5F", diff, arch))
            if a is None or b is None:
                undecided += 1
                continue
            va, vb = _val(a, "success_pct_mean"), _val(b, "success_pct_mean")
            win = vb < va
            held += win
            failed += not win
            nums.append(f"(c) {diff} {arch}: success FD-5 {_fmt(va, 1)}% vs FDZ-5F {_fmt(vb, 1)}% "
                        f"({'holds' if win else 'fails'})")
    parts["c"] = (held, failed, undecided)
    verdicts = {}
    for k, (h, f, u) in parts.items():
        verdicts[k] = NOT_REPRODUCED if f else (REPRODUCED if u == 0 and h > 0 else INCONCLUSIVE)
        nums.append(f"part ({k}): {h} hold, {f} fail, {u} undecidable -> {verdicts[k]}")
    vs = set(verdicts.values())
    verdict = NOT_REPRODUCED if NOT_REPRODUCED in vs else (REPRODUCED if vs == {REPRODUCED} else INCONCLUSIVE)
    cause = ""
    if verdict != REPRODUCED:
        succ = [_val(r, "success_pct_mean") for k, r in rows.items() if k[2] != "scripted reference"]
        low = [s for s in succ if math.isfinite(s)]
        if low and max(low) < 20.0:
            cause = (f"the learned policies succeed in at most {max(low):.0f}% of the episodes at this preset's budget, "
                     "so the comparisons are between two architectures that mostly fail (ties at 0% success fail "
                     "the strict 'beats' rule); budget-limited, not evidence against the paper")
        else:
            cause = "see the failing comparisons above"
    return Claim("C6", statement, verdict, rule, nums, cause)


# --------------------------------------------------------------------------------------------------
def evaluate_claims(results: Path) -> list[Claim]:
    fig4 = _curves(results / "fig4")
    from reproductions.fig4 import read_evals

    evals = read_evals(results / "fig4") if (results / "fig4").is_dir() else {}
    return [claim_c1(fig4), claim_c2(fig4, evals), claim_c3(fig4), claim_c4(results / "fig5"), claim_c5(results / "fig5"),
            claim_c6(results / "table2")]


def robustness_lines(results: Path) -> list[str]:
    """Beyond the paper (not a claim): the whole hierarchy's success at each Beaufort level, from the shipped
    masters' rows of ``results/subpolicies/wind_sweep.csv`` (``plmr policies evaluate``), 4 and 5 lying
    beyond the training winds."""
    rows = [r for r in _read_csv(results / "subpolicies" / "wind_sweep.csv") if r.get("policy") == "master"] \
        if (results / "subpolicies" / "wind_sweep.csv").is_file() else []
    if not rows:
        return ["not measured: `plmr policies evaluate` writes the shipped masters' wind sweep "
                "(results/subpolicies/wind_sweep.csv)"]
    lines = []
    for setting in sorted({(r["damper"], r["difficulty"]) for r in rows}):
        mine = [r for r in rows if (r["damper"], r["difficulty"]) == setting]
        parts = []
        for level in sorted({int(r["beaufort"]) for r in mine}):
            at = [float(r["success"]) for r in mine if int(r["beaufort"]) == level]
            beyond = "" if str(next(r for r in mine if int(r["beaufort"]) == level)["in_training_range"]) \
                in ("True", "1") else " (beyond the training winds)"
            parts.append(f"Beaufort {level}: {np.mean(at):.0f} %{beyond}")
        episodes = mine[0]["episodes"]
        lines.append(f"{setting[0]} {setting[1]}, {len({r['seed'] for r in mine})} seeds x {episodes} episodes per "
                     f"level, mean success: " + "; ".join(parts))
    return lines


def write_claims(results: Path, preset_name: str = "", extra_notes: list[str] | None = None) -> list[Claim]:
    """Decide C1–C6 from the CSVs under ``results`` and write ``claims.md`` and ``claims.csv``."""
    from agents.io import atomic_write_text
    from reproductions.cache import write_rows

    claims = evaluate_claims(results)
    lines = ["# Claims report", "",
             f"Preset: `{preset_name}`. Every verdict below is computed from this folder's CSVs by the rule written "
             "next to it (reproductions/claims.py); the paper's numbers are not used. Verdicts: reproduced / not "
             "reproduced / inconclusive.", "",
             "| Claim | Verdict |", "|---|---|"]
    lines += [f"| {c.cid}: {c.statement} | **{c.verdict}** |" for c in claims]
    lines.append("")
    for c in claims:
        lines += [f"## {c.cid} — {c.verdict}", "", c.statement, "", f"*Rule.* {c.rule}", "", "*Numbers (ours).*", ""]
        lines += [f"- {n}" for n in c.numbers]
        if c.cause:
            lines += ["", f"*Likely cause.* {c.cause}"]
        lines.append("")
    lines += ["## Beyond the paper: the hierarchy under stronger wind", "",
              "Not one of the paper's claims, and not decided by a rule: the learned hierarchy's success rate at "
              "fixed mean wind speeds of Beaufort 0-5.", ""] + [f"- {n}" for n in robustness_lines(results)] + [""]
    if extra_notes:
        lines += ["## Notes on this run", ""] + [f"- {n}" for n in extra_notes] + [""]
    atomic_write_text(results / "claims.md", "\n".join(lines))
    write_rows(results / "claims.csv", ("claim", "verdict", "rule", "numbers", "cause"),
               [{"claim": c.cid, "verdict": c.verdict, "rule": c.rule, "numbers": " | ".join(c.numbers),
                 "cause": c.cause} for c in claims])
    return claims

"""Soak every plmr env under random and adversarial actions; count what goes wrong (issue #19 item 6).

Each env below is stepped ``--steps`` times (the master ``--master-steps`` decisions: each is 10 control
steps of the scripted sub-policies, ``MasterEnv(sub_policies=None)``, about 100 times slower) with a new
(damper, difficulty) every 200 episodes and episode ``i`` reset with a seed drawn from ``--seed``. Each step's
action is, with the weights of :data:`KINDS`: uniform in the action space, or adversarial: out of range
(up to 10 times the limits), NaN, +-inf, huge (+-1e30 .. 1e300, inf once cast to float32), a mix of those
per entry, or float64 instead of float32. The master's actions are -1, 0, 1, or adversarial (NaN, inf,
huge, fractions, out of range), which it must refuse with one ``ValueError`` and then go on.

Counted per env: ``exceptions`` (anything raised by reset or step, except the master's refusal of an
invalid action; the first few are listed), ``non_finite_obs``, ``obs_outside_space``, ``non_finite_rewards``,
``unrefused_invalid`` (an invalid master action taken), and for information ``steps``, ``episodes``,
``physics_faults``, ``refused``. Prints a line per env about every 30 s and a JSON of the counts at the end
(also written to ``--out``). Exit status 1 if any problem count is not 0.

    python experiments/soak.py --steps 1000000 --out soak.json      # make soak
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

MASTER_ID = "plmr/Master-v0"  #: stepped by decisions (``--master-steps``), with the master's actions
#: the envs soaked: (name, id, keyword arguments): the paper's interface and the recipes' bolt interface
ENVS = [
    ("global", "plmr/GlobalAvoid-v0", {}),
    ("approach", "plmr/LocalApproach-v0", {}),
    ("approach-bolt", "plmr/LocalApproach-v0", {"frame": "bolt", "tightening": "spin", "start": "handover",
                                                "start_distance": "adaptive"}),
    ("tighten", "plmr/LocalTighten-v0", {}),
    ("tighten-bolt", "plmr/LocalTighten-v0", {"frame": "bolt", "tightening": "spin", "start": "seated"}),
    ("single", "plmr/FullTask-v0", {}),
    ("master", MASTER_ID, {}),  # sub_policies=None: the scripted controller's phases
    # the bolt interface of the shipped global, single and master policies (sim2d.interface: spin torque,
    # proximity sensing, sub-goal periods)
    ("global-bolt", "plmr/GlobalAvoid-v0", {"tightening": "spin", "proximity": True}),
    ("single-bolt", "plmr/FullTask-v0", {"tightening": "spin", "proximity": True}),
    ("master-bolt", MASTER_ID, {"tightening": "spin", "period": "subgoal"}),
]
#: kinds of torque-env actions and their weights
KINDS = {"random": 0.5, "out_of_range": 0.1, "nan": 0.08, "inf": 0.08, "huge": 0.08, "mixed": 0.1, "float64": 0.06}
PROBLEMS = ("exceptions", "non_finite_obs", "obs_outside_space", "non_finite_rewards", "unrefused_invalid")
EPISODES_PER_SETTING = 200
MAX_LISTED = 5


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="experiments/soak.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=1_000_000, help="env steps per torque-level env (default 1,000,000)")
    p.add_argument("--master-steps", type=int, default=None,
                   help="decisions of the master env (default: --steps / 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the actions, resets and settings (default 0)")
    p.add_argument("--envs", nargs="+", choices=[name for name, _, _ in ENVS], default=None,
                   help="soak only these (default: all)")
    p.add_argument("--out", default=None, help="also write the JSON of the counts here")
    p.add_argument("--report-every", type=float, default=30.0, help="seconds between progress lines (default 30)")
    args = p.parse_args(argv)
    if args.steps < 0 or (args.master_steps is not None and args.master_steps < 0):
        p.error("--steps and --master-steps: allowed counts >= 0")
    return args


def torque_action(rng, space, kind: str):
    """One action of ``kind`` for a Box action space."""
    import numpy as np

    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    shape = space.shape
    if kind == "random":
        return rng.uniform(low, high).astype(np.float32)
    if kind == "float64":
        return rng.uniform(low, high)
    if kind == "out_of_range":
        return (rng.uniform(-10.0, 10.0, shape) * high).astype(np.float32)
    if kind == "nan":
        a = rng.uniform(low, high)
        a[rng.random(shape) < 0.5] = np.nan
        return a.astype(np.float32)
    if kind == "inf":
        return (rng.choice([-1.0, 1.0], shape) * np.inf).astype(np.float32)
    if kind == "huge":
        return rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(30, 300, shape)  # float64: inf as float32
    values = np.array([np.nan, np.inf, -np.inf, 1e300, -1e30, 0.0, 1e-300])  # mixed: per entry
    a = rng.uniform(low, high)
    pick = rng.random(shape) < 0.5
    a[pick] = rng.choice(values, int(pick.sum()))
    return a


def master_action(rng):
    """(action, valid) for the master: -1, 0, 1 mostly, else something it must refuse."""
    if rng.random() < 0.8:
        return int(rng.integers(-1, 2)), True
    bad = [float("nan"), float("inf"), -float("inf"), 1e300, 0.5, -0.5, 2, -7, 1e30]
    return bad[int(rng.integers(len(bad)))], False


def soak_env(name: str, env_id: str, kwargs: dict, steps: int, seed: int, report_every: float) -> dict:
    import gymnasium as gym
    import numpy as np

    import sim2d

    rng = np.random.default_rng([seed, sum(map(ord, name))])
    settings = [(d, f) for d in sim2d.DAMPERS for f in sim2d.DIFFICULTIES]
    counts = {k: 0 for k in PROBLEMS} | {"steps": 0, "episodes": 0, "physics_faults": 0, "refused": 0}
    listed: list[str] = []
    master = env_id == MASTER_ID
    kinds, weights = list(KINDS), np.array(list(KINDS.values())) / sum(KINDS.values())
    t0 = last = time.perf_counter()

    def problem(key: str, what: str) -> None:
        counts[key] += 1
        if len(listed) < MAX_LISTED:
            listed.append(f"{key} at step {counts['steps']}: {what}")

    def check(obs, space, where: str) -> None:
        arr = np.asarray(obs)
        if not np.all(np.isfinite(arr)):
            problem("non_finite_obs", where)
        elif not space.contains(arr.astype(space.dtype)):
            problem("obs_outside_space", where)

    env = None
    while counts["steps"] < steps:
        if env is None or counts["episodes"] % EPISODES_PER_SETTING == 0:
            if env is not None:
                env.close()
            damper, difficulty = settings[(counts["episodes"] // EPISODES_PER_SETTING) % len(settings)]
            env = gym.make(env_id, damper=damper, difficulty=difficulty, **kwargs)
        try:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
        except Exception as exc:  # noqa: BLE001 - counted
            problem("exceptions", f"reset: {type(exc).__name__}: {exc}")
            env = None
            counts["episodes"] += 1
            continue
        counts["episodes"] += 1
        check(obs, env.observation_space, "reset")
        done = False
        while not done and counts["steps"] < steps:
            if master:
                action, valid = master_action(rng)
            else:
                action, valid = torque_action(rng, env.action_space, kinds[rng.choice(len(kinds), p=weights)]), True
            counts["steps"] += 1
            try:
                obs, reward, terminated, truncated, info = env.step(action)
            except ValueError as exc:
                if master and not valid and "allowed -1, 0, 1" in str(exc):
                    counts["refused"] += 1
                    continue
                problem("exceptions", f"step {action!r}: ValueError: {exc}")
                break
            except Exception as exc:  # noqa: BLE001 - counted
                problem("exceptions", f"step {action!r}: {type(exc).__name__}: {exc}")
                break
            if master and not valid:
                problem("unrefused_invalid", repr(action))
            check(obs, env.observation_space, f"step {action!r}")
            if not math.isfinite(float(reward)):
                problem("non_finite_rewards", f"step {action!r}: {reward}")
            counts["physics_faults"] += int(bool(info.get("physics_fault")))
            done = terminated or truncated
            now = time.perf_counter()
            if now - last >= report_every:
                last = now
                rate = counts["steps"] / (now - t0)
                print(f"soak {name}: {counts['steps']}/{steps} steps, {rate:,.0f}/s, ETA "
                      f"{(steps - counts['steps']) / rate:,.0f} s; problems "
                      f"{sum(counts[k] for k in PROBLEMS)}", flush=True)
    if env is not None:
        env.close()
    counts["wall_s"] = round(time.perf_counter() - t0, 1)
    counts["first_problems"] = listed
    return counts


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    master_steps = args.master_steps if args.master_steps is not None else args.steps // 100
    report = {"seed": args.seed, "steps": args.steps, "master_steps": master_steps, "envs": {}}
    for name, env_id, kwargs in ENVS:
        if args.envs is not None and name not in args.envs:
            continue
        steps = master_steps if env_id == MASTER_ID else args.steps
        counts = soak_env(name, env_id, kwargs, steps, args.seed, args.report_every)
        report["envs"][name] = {"id": env_id, "kwargs": kwargs, **counts}
        print(f"soak {name}: {counts['steps']} steps, {counts['episodes']} episodes, "
              + ", ".join(f"{k} {counts[k]}" for k in PROBLEMS), flush=True)
        if args.out:
            from agents.io import atomic_write_json

            atomic_write_json(args.out, report)  # after every env: a long soak keeps what it has
    report["problems"] = sum(e[k] for e in report["envs"].values() for k in PROBLEMS)
    text = json.dumps(report, indent=2, sort_keys=True)
    print(text)
    if args.out:
        from agents.io import atomic_write_json

        atomic_write_json(args.out, report)
    return 1 if report["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())

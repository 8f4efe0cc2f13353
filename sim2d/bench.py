"""``plmr bench env``: control steps per second of every env, against the bare pymunk space.

Each env is built with ``gymnasium.make`` (so with its registered wrappers), wind on at 5.4 m/s
(Beaufort 3), and stepped single-process with small seeded random torques; time spent in
``reset`` is measured separately: excluded from ``steps_per_s``, included in
``steps_per_s_with_resets`` (what a training loop sees). The bare rate steps the same
pymunk space (same bodies, constraints, sub-steps) with no wind, actuation, sensing or rewards,
through pymunk's public ``Space.step``, so ``overhead_ratio = bare_steps_per_s / steps_per_s`` is
what our layer costs over a plain pymunk loop of the scene.

``reset_ms`` is the mean of the resets after the first, at least :data:`MIN_TIMED_RESETS` of them
(more are made after the stepping if the episodes were too few: the master env has about 4 in 300
decisions); ``first_reset_ms`` is the first, which also builds the env's pymunk scene once.
"""
from __future__ import annotations

import platform
import time

import numpy as np

BENCH_ENVS = ("global", "approach", "tighten", "single", "master")
WIND = 5.4  # m/s
MIN_TIMED_RESETS = 20  #: resets timed after the first, per env


class _ZeroPolicy:
    def predict(self, obs, deterministic: bool = True):
        return np.zeros(4, dtype=np.float32)


def _bench_one(policy: str, steps: int, seed: int) -> dict:
    import sim2d

    kwargs = {"sub_policies": {p: _ZeroPolicy() for p in sim2d.SUB_POLICIES}} if policy == "master" else {}
    env = sim2d.make_env(policy, damper="FD-5", difficulty="high", wind=WIND, **kwargs)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    t0 = time.perf_counter()
    env.reset(seed=seed)
    first_reset = time.perf_counter() - t0
    reset_time, resets = first_reset, 1
    per_step = 10 if policy == "master" else 1  # a master decision runs 10 control steps
    n_actions = max(1, steps // per_step)
    step_time = 0.0
    for _ in range(n_actions):
        if policy == "master":
            action = int(rng.integers(-1, 2))
        else:
            action = (0.2 * rng.uniform(-1, 1, 4) * env.action_space.high).astype(np.float32)
        t = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        step_time += time.perf_counter() - t
        if term or trunc:
            t = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - t
            resets += 1
    control_steps = n_actions * per_step
    world = env.unwrapped.episode.world
    t = time.perf_counter()
    for _ in range(control_steps):
        world.step_bare()
    bare = control_steps / (time.perf_counter() - t)
    timed, timed_resets = reset_time - first_reset, resets - 1
    while timed_resets < MIN_TIMED_RESETS:  # after the bare steps, which keep the run's last state
        t = time.perf_counter()
        env.reset()
        timed += time.perf_counter() - t
        timed_resets += 1
    ours = control_steps / step_time
    env.close()
    return {
        "env": sim2d.POLICY_ENV_IDS[policy], "control_steps": control_steps,
        "steps_per_s": round(ours, 1),
        "steps_per_s_with_resets": round(control_steps / (step_time + reset_time), 1),
        "bare_steps_per_s": round(bare, 1),
        "overhead_ratio": round(bare / ours, 2), "resets": resets,
        "reset_ms": round(1e3 * timed / timed_resets, 2), "timed_resets": timed_resets,
        "first_reset_ms": round(1e3 * first_reset, 2),
    }


def run_env_bench(steps: int = 3000, seed: int = 0, envs: tuple[str, ...] = BENCH_ENVS) -> list[dict]:
    """Measure every env in ``envs``; one row per env."""
    return [_bench_one(p, steps, seed) for p in envs]


def format_env_bench(rows: list[dict]) -> str:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"plmr bench env — wind {WIND} m/s, single process, {platform.processor() or platform.machine()}")
    for col in ("env", "steps/s", "with resets", "bare pymunk steps/s", "overhead", "reset ms", "first reset ms"):
        table.add_column(col, justify="right" if col != "env" else "left")
    for r in rows:
        table.add_row(r["env"], f"{r['steps_per_s']:.0f}", f"{r['steps_per_s_with_resets']:.0f}",
                      f"{r['bare_steps_per_s']:.0f}",
                      f"{r['overhead_ratio']:.1f}x", f"{r['reset_ms']:.1f}", f"{r['first_reset_ms']:.1f}")
    console = Console(record=True, width=100)
    with console.capture() as cap:
        console.print(table)
    return cap.get()

"""``plmr bench train``: measured training throughput of our DDPG against Stable-Baselines3's, on this machine.

Everything is measured in the one call, on the same env, single-threaded (``torch.set_num_threads(1)``):

* **ours**: the real :class:`agents.trainer.Trainer` (in-process worker, OU noise, one gradient update of
  batch 64 per env step once the buffer holds more than ``learning_starts`` transitions, the paper's
  networks), timed over its learning loop only (evaluation and checkpoints switched off);
* **SB3**: ``stable_baselines3.DDPG`` with ``net_arch`` pi=[128, 256], qf=[128, 256] (SB3's critic
  concatenates state and action at its input; ours has a separate 256-unit action path), batch 64,
  ``train_freq=1``, ``gradient_steps=1``, the same ``learning_starts``, OU noise, timed over ``learn()``;
  both do the same number of env steps and of gradient updates;
* **decomposition**: both runs wrap their env in :class:`EnvClock` (time inside ``reset``/``step``), so
  the result also gives each library's non-env milliseconds per step and their ratio: the two
  untrained actors collide at different rates, so the two runs do different amounts of env work;
* **ours with 2 workers**: the Trainer with :class:`~agents.parallel.ProcessSource` (still one update per
  env step received; an extra, labelled number, not part of the like-for-like ratio);
* **learner**: ``agent.update`` alone on a pre-filled buffer (sampling included), its FLOPs counted by
  ``torch.utils.flop_counter.FlopCounterMode`` (matmuls, forward and backward), and the fraction of this
  CPU's single-thread float32 ``torch.mm`` peak that rate represents;
* **seed batch**: 5 seeds trained one after another by the Trainer against the same 5 seeds batched in
  one process (:mod:`agents.seed_batch_run`, ``plmr train --seeds``), seed-env-steps/s over the learning
  loops (``seed_batch_speedup``);
* **collection**: :class:`agents.parallel.ProcessSource` with 1 and 2 workers acting with the actor plus
  noise, no learning, timed after every worker has delivered its first chunk (start-up excluded);
* **ceilings** (:func:`ceilings`): the most ``ratio_vs_sb3`` and ``seed_batch_speedup`` could be on this CPU
  with these nets if everything but the env and the update's matmul FLOPs cost nothing and the update ran at
  the matmul peak. A ceiling below its target says the target cannot be met here by a faster loop.

The env is ``plmr/GlobalAvoid-v0`` when :mod:`sim2d` can build it, otherwise ``Pendulum-v1``; the result
says which (``env_id``) and why (``env_note``).
"""
from __future__ import annotations

import math
import os
import platform
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

SIM_ENV_ID = "plmr/GlobalAvoid-v0"
FALLBACK_ENV_ID = "Pendulum-v1"
#: issue #17's targets: (result key, "min" or "max", bound). ``loop_over_update`` is our time outside the
#: env per step over the learner's own time for the updates of that step (1.0: the loop adds nothing).
TARGETS = (("ratio_vs_sb3", "min", 3.0), ("seed_batch_speedup", "min", 2.5),
           ("matmul_peak_fraction", "min", 0.4), ("loop_over_update", "max", 1.3), ("workers_speedup", "min", 1.6))


def check_targets(result: dict[str, Any]) -> dict[str, Any]:
    """Each target of :data:`TARGETS` with the measured value and whether it is met (NaN: not met)."""
    out: dict[str, Any] = {}
    for key, kind, bound in TARGETS:
        value = float(result.get(key, math.nan))
        met = value >= bound if kind == "min" else value <= bound
        out[key] = {kind: bound, "value": value, "met": bool(met and not math.isnan(value))}
    return out


def ceilings(result: dict[str, Any]) -> dict[str, float]:
    """Upper bounds of the two end-to-end ratios from the run's own measurements.

    The fastest a training step of ours can be is its env time plus its updates' FLOPs at this CPU's
    single-thread matmul peak: ``floor_ms = env_ms + updates_per_step * update_flops / peak``. Then
    ``ratio_vs_sb3 <= sb3_ms / floor_ms``, and, since a batch of seeds still steps one env per seed and
    does every seed's FLOPs, ``seed_batch_speedup <= sequential_ms / floor_ms`` (per seed-env-step).
    """
    steps = float(result.get("steps", math.nan))
    env_ms = 1e3 * result.get("ours_env_s", math.nan) / steps
    updates_per_step = result.get("ours_updates", math.nan) / steps
    flops_ms = 1e3 * updates_per_step * result.get("update_flops", math.nan) / (1e9 * result.get("matmul_peak_gflops", math.nan))
    floor_ms = env_ms + flops_ms
    sb3_ms = 1e3 / result.get("sb3_steps_per_s", math.nan)
    sequential_ms = 1e3 / result.get("seed_sequential_steps_per_s", math.nan)
    return {"floor_ms_per_step": floor_ms, "env_ms_per_step": env_ms, "update_flops_ms_at_peak": flops_ms,
            "ratio_vs_sb3": sb3_ms / floor_ms, "seed_batch_speedup": sequential_ms / floor_ms}


def pick_env() -> tuple[str, str]:
    """(env id, note): the sim2d global-policy env if it builds here, else Pendulum."""
    try:
        import sim2d  # noqa: F401  (registers plmr/*)

        gym.make(SIM_ENV_ID).close()
        return SIM_ENV_ID, "sim2d"
    except Exception as exc:  # noqa: BLE001 - any failure means "not available"
        return FALLBACK_ENV_ID, f"sim2d unavailable ({type(exc).__name__}); fell back to {FALLBACK_ENV_ID}"


class _GymFactory:
    """A picklable ``gym.make(env_id)``."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self) -> gym.Env:
        if self.env_id.startswith("plmr/"):
            import sim2d  # noqa: F401
        return gym.make(self.env_id)


class EnvClock(gym.Wrapper):
    """Adds the wall time spent inside ``reset``/``step`` to a shared dict (does not change the env)."""

    def __init__(self, env: gym.Env, totals: dict[str, float]) -> None:
        super().__init__(env)
        self.totals = totals

    def reset(self, **kwargs: Any) -> Any:
        t = time.perf_counter()
        try:
            return self.env.reset(**kwargs)
        finally:
            self.totals["reset_s"] += time.perf_counter() - t
            self.totals["resets"] += 1

    def step(self, action: Any) -> Any:
        t = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            self.totals["step_s"] += time.perf_counter() - t


class _ClockedFactory(_GymFactory):
    """In-process only: every env it builds reports its time into ``self.totals``."""

    def __init__(self, env_id: str) -> None:
        super().__init__(env_id)
        self.totals = {"reset_s": 0.0, "step_s": 0.0, "resets": 0}

    def __call__(self) -> gym.Env:
        return EnvClock(super().__call__(), self.totals)


def matmul_peak_flops(n: int = 1024, repeats: int = 7) -> float:
    """Single-thread float32 ``torch.mm`` rate (FLOP/s), best of ``repeats`` n x n products."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    out = torch.empty(n, n)
    torch.mm(a, b, out=out)
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        torch.mm(a, b, out=out)
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best


def update_flops(agent: Any, batch: Any) -> tuple[float, str]:
    """FLOPs of one ``agent.update(batch)``: counted by FlopCounterMode, else 3 x forward matmuls."""
    try:
        from torch.utils.flop_counter import FlopCounterMode

        counter = FlopCounterMode(display=False)
        with counter:
            agent.update(batch)
        total = float(counter.get_total_flops())
        if total > 0:
            return total, "FlopCounterMode (forward + backward)"
    except Exception:  # noqa: BLE001
        pass
    # 3 x forward: critic target (actor' + critic'), critic, actor through critic; each linear 2*B*in*out.
    k = batch.obs.shape[0]
    lin = [m for net in (agent.actor, agent.critic) for m in net.modules() if isinstance(m, torch.nn.Linear)]
    fwd = sum(2.0 * k * m.in_features * m.out_features for m in lin)
    return 3.0 * 2.0 * fwd, "estimate: 3 x forward matmuls"


def _random_buffer(env: gym.Env, n: int, seed: int) -> Any:
    from agents.base import Transition
    from agents.replay import ReplayBuffer

    rng = np.random.default_rng(seed)
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, n, seed)
    low = np.nan_to_num(env.observation_space.low, neginf=-1.0).clip(-10, 10)
    high = np.nan_to_num(env.observation_space.high, posinf=1.0).clip(-10, 10)
    for _ in range(n):
        buf.add(Transition(rng.uniform(low, high).astype(np.float32), env.action_space.sample(),
                           float(rng.normal()), rng.uniform(low, high).astype(np.float32), False))
    return buf


def bench_learner(env_id: str, seed: int, updates: int = 300) -> dict[str, float | str]:
    """Gradient updates per second of our DDPG alone (batch 64, sampling included) and its FLOP rate."""
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    env = _GymFactory(env_id)()
    env.action_space.seed(seed)
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(batch_size=64), seed)
    buf = _random_buffer(env, 2048, seed)
    env.close()
    for _ in range(20):  # warm-up (allocator, optimiser state)
        agent.update(buf.sample(64))
    t = time.perf_counter()
    for _ in range(updates):
        agent.update(buf.sample(64))
    rate = updates / (time.perf_counter() - t)
    flops, method = update_flops(agent, buf.sample(64))
    return {"learner_updates_per_s": rate, "update_flops": flops, "flop_count_method": method}


def _train_config(env_id: str, steps: int, seed: int, learning_starts: int, workers: int) -> Any:
    from agents.run_config import make_config

    return make_config(overrides={
        "env_id": env_id, "steps": steps, "seed": seed, "workers": workers, "eval_every": 0, "eval_episodes": 0,
        "checkpoint_every": 0, "save_buffer": False,
        "ddpg": {"batch_size": 64, "learning_starts": learning_starts, "buffer_size": max(steps, 1000),
                 "updates_per_step": 1},
    })


def bench_ours(env_id: str, steps: int, seed: int, learning_starts: int) -> dict[str, float]:
    """Env steps/s of the real Trainer loop (1 in-process worker, 1 update per step, batch 64)."""
    from agents.ddpg import DDPG
    from agents.parallel import InlineSource
    from agents.trainer import Trainer

    cfg = _train_config(env_id, steps, seed, learning_starts, workers=1)
    factory = _ClockedFactory(env_id)
    probe = _GymFactory(env_id)()
    agent = DDPG(probe.observation_space, probe.action_space, cfg.ddpg, seed)
    probe.close()
    with tempfile.TemporaryDirectory(prefix="plmr-bench-") as out:
        source = InlineSource(factory, agent, seed)
        trainer = Trainer(cfg, _GymFactory(env_id), agent, source, out, quiet=True, progress=False)
        summary = trainer.run()
    env_s = factory.totals["reset_s"] + factory.totals["step_s"]
    return {"ours_steps_per_s": summary["loop_steps_per_s"], "ours_updates": float(summary["updates"]),
            "ours_episodes": int(summary["episodes"]), "ours_env_s": env_s,
            "ours_non_env_ms_per_step": 1e3 * (summary["loop_wall_s"] - env_s) / max(summary["env_steps"], 1)}


def bench_ours_workers(env_id: str, steps: int, seed: int, learning_starts: int, workers: int) -> float:
    """Env steps/s of the Trainer with ``workers`` process workers (still 1 update per env step)."""
    from agents.trainer import build_trainer

    cfg = _train_config(env_id, steps, seed, learning_starts, workers=workers)
    with tempfile.TemporaryDirectory(prefix="plmr-bench-") as out:
        summary = build_trainer(cfg, out, quiet=True, progress=False).run()
    return float(summary["loop_steps_per_s"])


def bench_seed_batch(env_id: str, steps: int, seed: int, learning_starts: int, k: int = 5) -> dict[str, Any]:
    """Seed-env-steps/s of ``k`` seeds trained one after another (``plmr train --seed S``, the real Trainer) and
    of the same ``k`` seeds batched in one process (``plmr train --seeds``, :mod:`agents.seed_batch_run`),
    each timed over its learning loop; same configs, same machine, one after the other."""
    from agents.seed_batch_run import SeedBatch
    from agents.trainer import build_trainer

    cfg = _train_config(env_id, steps, seed, learning_starts, workers=1)
    seeds = list(range(seed, seed + k))
    with tempfile.TemporaryDirectory(prefix="plmr-bench-") as out:
        wall = done = 0.0
        for s in seeds:
            summary = build_trainer(cfg.model_copy(update={"seed": s}), f"{out}/solo-s{s}", quiet=True,
                                    progress=False).run()
            wall, done = wall + summary["loop_wall_s"], done + summary["loop_wall_s"] * summary["loop_steps_per_s"]
        batch = SeedBatch.of_seeds(cfg, seeds, f"{out}/batch", quiet=True, progress=False)
        batch.run()
    sequential, batched = done / wall, batch.loop_steps / batch.loop_wall_s
    return {"seed_batch_k": k, "seed_sequential_steps_per_s": sequential, "seed_batch_steps_per_s": batched,
            "seed_batch_speedup": batched / sequential}


def bench_sb3(env_id: str, steps: int, seed: int, learning_starts: int) -> dict[str, Any]:
    """Env steps/s of ``stable_baselines3.DDPG.learn`` with the closest settings SB3 allows."""
    try:
        import stable_baselines3 as sb3
        from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
    except ImportError as exc:
        return {"sb3_steps_per_s": math.nan, "sb3_note": f"stable-baselines3 not installed ({exc})"}
    clock = _ClockedFactory(env_id)
    env = clock()
    n = env.action_space.shape[0]
    half = (env.action_space.high - env.action_space.low) / 2.0
    model = sb3.DDPG(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=max(steps, 1000), learning_starts=learning_starts,
        batch_size=64, tau=1e-3, gamma=0.99, train_freq=1, gradient_steps=1,
        action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(n), 0.2 * half, theta=0.15, dt=0.1),
        policy_kwargs={"net_arch": {"pi": [128, 256], "qf": [128, 256]}}, seed=seed, device="cpu", verbose=0,
    )
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default logger makes a /tmp/SB3-* folder per learn()
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    dt = time.perf_counter() - t
    episodes = int(model._episode_num)
    env_s = clock.totals["reset_s"] + clock.totals["step_s"]
    # SB3's learner alone, on the buffer it has just filled: one train() call of `updates` steps.
    updates = 300
    model.train(gradient_steps=20, batch_size=64)
    t = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=64)
    learner = updates / (time.perf_counter() - t)
    env.close()
    return {"sb3_steps_per_s": steps / dt, "sb3_version": sb3.__version__, "sb3_episodes": episodes,
            "sb3_updates": float(max(steps - learning_starts, 0)), "sb3_learner_updates_per_s": learner,
            "sb3_env_s": env_s, "sb3_non_env_ms_per_step": 1e3 * (dt - env_s) / steps}


def bench_collection(env_id: str, workers: int, steps: int, seed: int) -> float:
    """Env steps/s delivered by ProcessSource with ``workers`` workers (actor + noise, no learning)."""
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG
    from agents.parallel import ProcessSource

    factory = _GymFactory(env_id)
    env = factory()
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed)
    env.close()
    source = ProcessSource(factory, agent, workers, seed, chunk_size=32)
    source.start(agent.actor_state())
    try:
        deadline = time.monotonic() + 120
        while min(source.worker_steps) == 0:  # start-up excluded: every worker is running
            if time.monotonic() > deadline:
                raise RuntimeError("workers did not start within 120 s")
            source.poll(1024, timeout=0.5)
        start_steps, t = source.env_steps, time.perf_counter()
        while source.env_steps - start_steps < steps:
            source.poll(1024, timeout=0.5)
        return (source.env_steps - start_steps) / (time.perf_counter() - t)
    finally:
        source.close()


def run_train_bench(steps: int = 1000, seed: int = 0, repeats: int = 2) -> dict[str, Any]:
    """All measurements of the module docstring, as one JSON-ready dict.

    Ours and SB3 (end to end, then each learner alone) are measured alternately ``repeats`` times and
    the best run of each is kept: on a shared machine other load can only slow a run down, so the
    best run is the least disturbed estimate, and alternating exposes both to the same conditions.
    All runs are listed under ``runs``.
    """
    threads_before = torch.get_num_threads()
    torch.set_num_threads(1)
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    try:
        env_id, note = pick_env()
        learning_starts = max(min(100, steps // 10), 64)
        result: dict[str, Any] = {"env_id": env_id, "env_note": note, "steps": steps, "seed": seed,
                                  "learning_starts": learning_starts, "batch_size": 64, "torch_threads": 1}
        all_runs: dict[str, list[dict[str, Any]]] = {"ours": [], "sb3": [], "learner": []}
        for _ in range(max(repeats, 1)):
            all_runs["ours"].append(bench_ours(env_id, steps, seed, learning_starts))
            all_runs["sb3"].append(bench_sb3(env_id, steps, seed, learning_starts))
            all_runs["learner"].append(bench_learner(env_id, seed))
        result.update(max(all_runs["ours"], key=lambda r: r["ours_steps_per_s"]))
        result.update(max(all_runs["sb3"], key=lambda r: r["sb3_steps_per_s"]))
        best_sb3_learner = max(r.get("sb3_learner_updates_per_s", math.nan) for r in all_runs["sb3"])
        result["sb3_learner_updates_per_s"] = best_sb3_learner
        result.update(max(all_runs["learner"], key=lambda r: r["learner_updates_per_s"]))
        result["runs"] = all_runs
        ours, sb3 = result["ours_steps_per_s"], result["sb3_steps_per_s"]
        result["ratio_vs_sb3"] = ours / sb3 if sb3 and not math.isnan(sb3) else math.nan
        # The same two runs with the time inside env.reset/step taken out: the training machinery alone.
        # (The episode counts differ with each library's initial actor, hence the env work differs.)
        if "sb3_non_env_ms_per_step" in result:
            result["ratio_vs_sb3_excluding_env"] = result["sb3_non_env_ms_per_step"] / result["ours_non_env_ms_per_step"]
        result["ours_workers_2_steps_per_s"] = bench_ours_workers(env_id, steps, seed, learning_starts, 2)
        result.update(bench_seed_batch(env_id, steps, seed, learning_starts))
        peak = matmul_peak_flops()
        result["matmul_peak_gflops"] = peak / 1e9
        result["learner_gflops"] = result["learner_updates_per_s"] * result["update_flops"] / 1e9
        result["matmul_peak_fraction"] = result["learner_gflops"] * 1e9 / peak
        update_ms_per_step = 1e3 / result["learner_updates_per_s"] * result["ours_updates"] / steps
        result["loop_over_update"] = result.get("ours_non_env_ms_per_step", math.nan) / update_ms_per_step
        # Alternate 1 and 2 workers twice and keep the best of each: other load on a shared machine can
        # only slow a run down, so the best run is the least disturbed estimate of both.
        runs: dict[int, list[float]] = {1: [], 2: []}
        for workers in (1, 2, 1, 2):
            runs[workers].append(bench_collection(env_id, workers, steps, seed))
        w1, w2 = max(runs[1]), max(runs[2])
        result.update(workers_1_steps_per_s=w1, workers_2_steps_per_s=w2, workers_speedup=w2 / w1,
                      collection_runs={str(k): v for k, v in runs.items()})
        result["targets"] = check_targets(result)
        result["ceilings"] = ceilings(result)
        result["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform(),
                             "processor": platform.processor() or platform.machine(), "torch": torch.__version__,
                             "load_avg_1min_start": load_start,
                             "load_avg_1min_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan}
        # Other processes were using the CPU when we started: every rate above is then a lower bound.
        result["machine_busy"] = bool(load_start > 0.5)
        return result
    finally:
        torch.set_num_threads(threads_before)


def format_train_bench(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`run_train_bench`'s result."""
    def f(x: Any, unit: str = "") -> str:
        if isinstance(x, float):
            return "n/a" if math.isnan(x) else f"{x:,.3g}{unit}" if abs(x) < 100 else f"{x:,.0f}{unit}"
        return str(x)

    m = result.get("machine", {})
    rows = [
        ("env", f"{result['env_id']} ({result['env_note']})"),
        ("ours: env steps/s (1 update/step, batch 64)", f(result["ours_steps_per_s"])),
        ("SB3 DDPG: env steps/s (same settings)", f(result["sb3_steps_per_s"])),
        ("ratio ours / SB3 (target >= 3)", f(result["ratio_vs_sb3"], "x")),
        ("non-env ms per step: ours / SB3",
         f"{f(result.get('ours_non_env_ms_per_step', math.nan))} / {f(result.get('sb3_non_env_ms_per_step', math.nan))}"
         f" (ratio {f(result.get('ratio_vs_sb3_excluding_env', math.nan), 'x')})"),
        ("ours with 2 workers: env steps/s", f(result.get("ours_workers_2_steps_per_s", math.nan))),
        ("episodes in those steps: ours / SB3", f"{result['ours_episodes']} / {result.get('sb3_episodes', 'n/a')}"),
        ("learner alone: updates/s, ours / SB3",
         f"{f(result['learner_updates_per_s'])} / {f(result.get('sb3_learner_updates_per_s', math.nan))}"),
        ("FLOPs per update", f"{f(result['update_flops'] / 1e6)} M ({result['flop_count_method']})"),
        ("learner GFLOP/s / matmul peak GFLOP/s", f"{f(result['learner_gflops'])} / {f(result['matmul_peak_gflops'])}"),
        ("fraction of matmul peak (target >= 40%)", f"{100 * result['matmul_peak_fraction']:.2f}%"),
        ("non-env time per step / its updates alone (target <= 1.3)", f(result.get("loop_over_update", math.nan), "x")),
        ("5 seeds one after another: seed-env-steps/s", f(result.get("seed_sequential_steps_per_s", math.nan))),
        ("5 seeds batched (--seeds): seed-env-steps/s", f(result.get("seed_batch_steps_per_s", math.nan))),
        ("batched / one after another (target >= 2.5)", f(result.get("seed_batch_speedup", math.nan), "x")),
        ("collection, 1 worker: steps/s", f(result["workers_1_steps_per_s"])),
        ("collection, 2 workers: steps/s", f(result["workers_2_steps_per_s"])),
        ("2 / 1 workers (target >= 1.6)", f(result["workers_speedup"], "x")),
        ("machine", f"{m.get('cpus')} CPUs, {m.get('processor')}, torch {m.get('torch')}, "
                    f"load avg {f(m.get('load_avg_1min_start'))} -> {f(m.get('load_avg_1min_end'))}"),
    ]
    c = result.get("ceilings")
    if c:
        rows.append(("ceilings at the matmul peak (env + update FLOPs only)",
                     f"ratio_vs_sb3 <= {f(c['ratio_vs_sb3'], 'x')}, seed_batch_speedup <= {f(c['seed_batch_speedup'], 'x')}"
                     f" (floor {f(c['floor_ms_per_step'])} ms/step: env {f(c['env_ms_per_step'])}"
                     f" + FLOPs {f(c['update_flops_ms_at_peak'])})"))
    t = result.get("targets", {})
    if t:
        rows.append(("targets", "; ".join(f"{k} {'>=' if 'min' in v else '<='} {v.get('min', v.get('max'))}: "
                                          f"{'met' if v['met'] else 'NOT met'}" for k, v in t.items())))
    if result.get("machine_busy"):
        rows.append(("WARNING", "other processes were using the CPU: rates are lower bounds, ratios noisy"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)

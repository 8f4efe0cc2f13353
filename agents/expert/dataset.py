"""The imitation dataset D = {<S, u*>} of Sect. 2.2.3, rolled out with the planner expert.

Each episode of ``plmr/GlobalAvoid-v0`` (damper, difficulty) is reset with seed ``seed + i``; at every
control step the planner expert (:class:`~agents.expert.planner.PlannerExpert`, reading the true
state) gives the label u*, and the observation S is what the global policy itself sees (the env's
25-dim observation, with its wind-driven disturbance). By default the expert's own action is
executed; with a ``driver`` policy and ``beta < 1`` the executed action is the driver's with
probability ``1 - beta`` per step while the label stays the expert's (DAgger-style aggregation,
Ross et al. 2011); with ``action_noise`` the executed expert action carries Gaussian noise (DART,
Laskey et al. 2017), so D also covers the states just off the expert's path, labelled by the expert.

Files (``<cache>/expert/dataset-<hash>.npz`` and ``.json``, both written atomically): arrays ``obs``
(N, 25) float32 ((N, 34) with ``proximity``), ``actions`` (N, 4) float32 (u*, N·m), ``executed`` (N, 4), ``rewards`` (N,),
``terminated`` (N,), ``episode`` (N,) int32, ``step`` (N,) int32, and per-episode ``ep_seed``,
``ep_success``, ``ep_collision``, ``ep_length``; the JSON is :func:`agents.io.manifest` of the
config plus summary numbers. The same config (hash of :class:`DatasetConfig`) is loaded, not
recomputed.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_serializer

from agents.expert.planner import PlannerConfig, PlannerExpert, PlannerStats
from agents.imitation_config import drop_defaults
from agents.io import atomic_save_npz, atomic_write_json, config_hash, manifest
from agents.pools import stop_pool

DATASET_FORMAT = 1


def default_cache_dir() -> Path:
    """``$PLMR_CACHE_DIR`` or ``./cache`` (git-ignored)."""
    return Path(os.environ.get("PLMR_CACHE_DIR", "cache"))


class DatasetConfig(BaseModel):
    """What a dataset is made of (its hash names the cached file)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: int = Field(DATASET_FORMAT, description="Dataset layout version (bumped when the layout changes).")
    damper: str = Field("FD-5", description="Damper model (FD-5, FDZ-5F).")
    difficulty: str = Field("low", description="Difficulty level (low, high).")
    episodes: int = Field(100, gt=0, le=1_000_000, description="Episodes rolled out.")
    seed: int = Field(0, ge=0, description="Episode i is reset with seed + i.")
    wind: float | None = Field(None, description="Mean wind speed (m/s); None draws it from the difficulty.")
    planner: PlannerConfig = Field(default_factory=PlannerConfig, description="Planner expert settings.")
    action_noise: float = Field(0.0, ge=0.0, le=2.0, description="Std of Gaussian noise added to the *executed* expert action, in units of the action half-range (DART-style noise injection, Laskey et al. 2017; the label stays the expert's).")
    tag: str = Field("", description="Free label that separates otherwise equal configs (e.g. a DAgger round).")
    proximity: bool = Field(False, description="Observations with the proximity features (sim2d.proximity, A32).")

    @model_serializer(mode="wrap")
    def _hash_stable(self, handler):
        """Leave ``proximity`` out while it is False: the cache keys of the datasets made before it existed hold."""
        return drop_defaults(handler(self), self, ("proximity",))


@dataclass
class Dataset:
    """D = {<S, u*>} with its provenance."""

    obs: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    executed: np.ndarray
    episodes: dict[str, np.ndarray]
    config: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    def __len__(self) -> int:
        return int(len(self.obs))

    @property
    def success_rate(self) -> float:
        s = self.episodes.get("success")
        return float(np.mean(s)) if s is not None and len(s) else float("nan")

    def split(self, holdout: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks (train, held-out) splitting *by episode* (no episode on both sides)."""
        eps = np.unique(self.episode)
        rng = np.random.default_rng(seed)
        n_out = max(1, int(round(holdout * len(eps)))) if len(eps) > 1 else 0
        out = set(rng.choice(eps, n_out, replace=False).tolist()) if n_out else set()
        test = np.isin(self.episode, list(out))
        return ~test, test

    def save(self, path: str | Path, meta: dict[str, Any]) -> Path:
        path = Path(path)
        atomic_save_npz(
            path, obs=self.obs, actions=self.actions, episode=self.episode, step=self.step, rewards=self.rewards,
            terminated=self.terminated, executed=self.executed,
            **{f"ep_{k}": v for k, v in self.episodes.items()},
        )
        atomic_write_json(path.with_suffix(".json"), meta)
        self.path = path
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        path = Path(path)
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(path.with_suffix(".json").read_text())
        episodes = {k[3:]: v for k, v in arrays.items() if k.startswith("ep_")}
        return cls(arrays["obs"], arrays["actions"], arrays["episode"], arrays["step"], arrays["rewards"],
                   arrays["terminated"], arrays["executed"], episodes, meta["config"], meta.get("info", {}), path)

    @staticmethod
    def concatenate(parts: list[Dataset]) -> Dataset:
        """One dataset from several (episode ids renumbered to stay distinct)."""
        offs, eps = 0, []
        for p in parts:
            eps.append(p.episode + offs)
            offs += int(p.episode.max()) + 1 if len(p) else 0
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        keys = set.intersection(*(set(p.episodes) for p in parts)) if parts else set()
        return Dataset(cat("obs"), cat("actions"), np.concatenate(eps).astype(np.int32), cat("step"), cat("rewards"),
                       cat("terminated"), cat("executed"),
                       {k: np.concatenate([p.episodes[k] for p in parts]) for k in keys},
                       {"parts": [p.config for p in parts]})


def global_env(damper: str, difficulty: str, *, wind: float | None = None, proximity: bool = False):
    """The global policy's env, with the proximity features of A32 when ``proximity``."""
    import sim2d

    return sim2d.make_env("global", damper=damper, difficulty=difficulty, wind=wind, proximity=proximity)


def _make_env(cfg: DatasetConfig):
    return global_env(cfg.damper, cfg.difficulty, wind=cfg.wind, proximity=cfg.proximity)


#: the per-step columns of a roll-out and the per-episode ones
_STEP_COLUMNS = ("obs", "actions", "executed", "rewards", "terminated", "episode", "step")
_EPISODE_COLUMNS = ("seed", "success", "collision", "length", "fault")


def default_workers() -> int:
    """``$PLMR_EXPERT_WORKERS``, else the number of cores this process may use."""
    value = os.environ.get("PLMR_EXPERT_WORKERS", "").strip()
    if value:
        try:
            n = int(value)
        except ValueError:
            raise ValueError(f"PLMR_EXPERT_WORKERS={value!r}: allowed a whole number >= 1") from None
        if n < 1:
            raise ValueError(f"PLMR_EXPERT_WORKERS={value!r}: allowed a whole number >= 1")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | None, episodes: int) -> int:
    """Processes for ``episodes`` roll-outs: ``workers`` (None: :func:`default_workers`), at most one per
    episode, and 1 inside a daemonic process (which may not start processes of its own)."""
    import multiprocessing

    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(n, episodes))


def episodes_independent(cfg: DatasetConfig, driver: Any = None, beta: float = 1.0) -> bool:
    """True when no episode depends on the ones before it.

    Every episode's draws are seeded by its index (reset ``seed + i``, planner ``[seed, i + 1]``) except
    the mixing stream ``[rng_seed, seed, 17]``: one stream through all episodes, 4 normals a step for
    DART noise and one uniform a step with a driver. Its values matter only with noise, or with a driver
    and ``0 < beta < 1``; then an episode of another length shifts the stream of all later episodes.
    """
    return cfg.action_noise == 0 and (driver is None or beta <= 0.0 or beta >= 1.0)


def _episode(env: Any, expert: PlannerExpert, cfg: DatasetConfig, i: int, mix: np.random.Generator, driver: Any,
             beta: float, cols: dict[str, list], ep_rows: dict[str, list], first: tuple | None = None) -> None:
    """Roll out episode ``i`` into ``cols`` and ``ep_rows``. ``first`` = (expert state, expert action) of its
    first step, computed by another process (:func:`_first_step`), is used instead of planning here."""
    from agents.base import predict_action

    low, high = env.action_space.low, env.action_space.high
    obs, info = env.reset(seed=cfg.seed + i)
    if first is not None:
        expert.resume_episode(first[0])
    done, k = False, 0
    while not done:
        raw = first[1] if (first is not None and k == 0) else expert.predict(obs)
        u_star = np.clip(raw, low, high).astype(np.float32)
        act = u_star
        if cfg.action_noise > 0:
            act = np.clip(u_star + cfg.action_noise * high * mix.standard_normal(4), low, high).astype(np.float32)
        if driver is not None and mix.random() >= beta:
            act = np.clip(predict_action(driver, obs, True), low, high).astype(np.float32)
        nxt, r, term, trunc, info = env.step(act)
        cols["obs"].append(obs)
        cols["actions"].append(u_star)
        cols["executed"].append(act)
        cols["rewards"].append(r)
        cols["terminated"].append(term)
        cols["episode"].append(i)
        cols["step"].append(k)
        obs, k, done = nxt, k + 1, term or trunc
    ep_rows["seed"].append(cfg.seed + i)
    ep_rows["success"].append(bool(info.get("success")))
    ep_rows["collision"].append(bool(info.get("collision")))
    ep_rows["fault"].append(bool(info.get("physics_fault")))
    ep_rows["length"].append(k)


# ---------------------------------------------------------------------- worker processes
_WORKER: dict[str, Any] = {}


def _worker_init(cfg: DatasetConfig, driver_blob: bytes | None, beta: float) -> None:
    import pickle
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent process handles Ctrl-C and stops the pool
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the forked parent's handler, which would only raise here
    driver = pickle.loads(driver_blob) if driver_blob is not None else None
    if driver is not None:
        import torch

        torch.set_num_threads(1)
    env = _make_env(cfg)
    _WORKER.update(cfg=cfg, env=env, expert=PlannerExpert(env, cfg.planner, seed=cfg.seed), driver=driver, beta=beta)


def _first_step(i: int) -> tuple[dict[str, Any], np.ndarray]:
    """(expert state, expert action) at the first step of episode ``i``: before any draw of the mixing
    stream, so computable in any process; usually the episode's most expensive plan."""
    w = _WORKER
    expert = w["expert"]
    expert.stats = PlannerStats()
    expert.skip_episodes(i)
    obs, _ = w["env"].reset(seed=w["cfg"].seed + i)
    action = expert.predict(obs)
    return expert.episode_state(), action


def _whole_episode(i: int) -> tuple[dict[str, list], dict[str, list], PlannerStats]:
    """Episode ``i`` when episodes are independent (:func:`episodes_independent`)."""
    w = _WORKER
    expert = w["expert"]
    expert.stats = PlannerStats()
    expert.skip_episodes(i)
    cols: dict[str, list] = {k: [] for k in _STEP_COLUMNS}
    rows: dict[str, list] = {k: [] for k in _EPISODE_COLUMNS}
    unused = np.random.default_rng(0)  # its values cannot matter here (no noise; beta <= 0 or >= 1)
    _episode(w["env"], expert, w["cfg"], i, unused, w["driver"], w["beta"], cols, rows)
    return cols, rows, expert.stats


def rollout(cfg: DatasetConfig, *, driver: Any = None, beta: float = 1.0, rng_seed: int = 0,
            progress: Any = None, workers: int | None = None) -> Dataset:
    """Roll out ``cfg.episodes`` episodes; labels from the planner expert (see the module docstring).

    ``workers`` processes share the work (None: :func:`default_workers`; 1: all in this process). The
    data are byte-identical whatever their number. Independent episodes (:func:`episodes_independent`,
    e.g. DAgger's roll-outs) run whole in the workers; otherwise (DART noise) the workers compute every
    episode's first plan, which no draw of the mixing stream precedes, and this process rolls the
    episodes out in order from there. ``progress(done, total)`` is called after every episode.
    """
    n_workers = resolve_workers(workers, cfg.episodes)
    mix = np.random.default_rng([rng_seed, cfg.seed, 17])
    cols: dict[str, list] = {k: [] for k in _STEP_COLUMNS}
    ep_rows: dict[str, list] = {k: [] for k in _EPISODE_COLUMNS}
    t0 = time.perf_counter()
    env = _make_env(cfg)
    expert = PlannerExpert(env, cfg.planner, seed=cfg.seed)
    try:
        if n_workers <= 1:
            for i in range(cfg.episodes):
                _episode(env, expert, cfg, i, mix, driver, beta, cols, ep_rows)
                if progress is not None:
                    progress(i + 1, cfg.episodes)
        else:
            _rollout_in_pool(cfg, env, expert, mix, driver, beta, cols, ep_rows, n_workers, progress)
    finally:
        env.close()
    ds = Dataset(
        obs=np.asarray(cols["obs"], np.float32).reshape(-1, env.observation_space.shape[0]),
        actions=np.asarray(cols["actions"], np.float32).reshape(-1, 4),
        episode=np.asarray(cols["episode"], np.int32), step=np.asarray(cols["step"], np.int32),
        rewards=np.asarray(cols["rewards"], np.float32), terminated=np.asarray(cols["terminated"], bool),
        executed=np.asarray(cols["executed"], np.float32).reshape(-1, 4),
        episodes={k: np.asarray(v) for k, v in ep_rows.items()}, config=cfg.model_dump(mode="json"),
    )
    ds.info = {"wall_time_s": time.perf_counter() - t0, "samples": len(ds), "success_rate": ds.success_rate,
               "collision_rate": float(np.mean(ds.episodes["collision"])) if cfg.episodes else float("nan"),
               "planner": expert.stats.as_dict(), "beta": beta, "driver": driver is not None,
               "workers": n_workers}
    return ds


def _rollout_in_pool(cfg: DatasetConfig, env: Any, expert: PlannerExpert, mix: np.random.Generator, driver: Any,
                     beta: float, cols: dict[str, list], ep_rows: dict[str, list], n_workers: int,
                     progress: Any) -> None:
    """:func:`rollout`'s loop with ``n_workers`` processes (forked where the platform can, as torch's data
    loaders are: no ``if __name__ == "__main__"`` needed in the caller's script; spawned elsewhere)."""
    import multiprocessing
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    independent = episodes_independent(cfg, driver, beta)
    blob = pickle.dumps(driver) if (driver is not None and independent) else None
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(n_workers, mp_context=multiprocessing.get_context(method),
                               initializer=_worker_init, initargs=(cfg, blob, beta))
    try:
        futures = [pool.submit(_whole_episode if independent else _first_step, i) for i in range(cfg.episodes)]
        for i, fut in enumerate(futures):
            if independent:
                part, rows, stats = fut.result()
                for k in _STEP_COLUMNS:
                    cols[k].extend(part[k])
                for k in _EPISODE_COLUMNS:
                    ep_rows[k].extend(rows[k])
                expert.stats.merge(stats)
            else:
                _episode(env, expert, cfg, i, mix, driver, beta, cols, ep_rows, first=fut.result())
            if progress is not None:
                progress(i + 1, cfg.episodes)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _evaluation_episode(i: int, reset_seed: int) -> tuple[dict[str, Any], PlannerStats]:
    from agents.evaluate import run_episode

    w = _WORKER
    expert = w["expert"]
    expert.stats = PlannerStats()
    expert.skip_episodes(i)
    return run_episode(expert, w["env"], reset_seed + i), expert.stats


def evaluate_planner(damper: str, difficulty: str, episodes: int, reset_seed: int, *, seed: int = 0,
                     planner: PlannerConfig | None = None, workers: int | None = None,
                     progress: Any = None) -> dict[str, Any]:
    """:func:`agents.evaluate.evaluate_policy` of ``PlannerExpert(env, planner, seed=seed)`` on episodes reset
    with ``reset_seed + i``, on ``workers`` processes (the same rows whatever their number: episode ``i``'s
    planner draws from ``[seed, i + 1]`` as in one process); plus ``"planner"``, the planner's counts."""
    from agents.evaluate import evaluate_policy, summarize

    cfg = DatasetConfig(damper=damper, difficulty=difficulty, episodes=max(episodes, 1), seed=seed,
                        planner=planner or PlannerConfig())
    n_workers = resolve_workers(workers, episodes)
    if n_workers <= 1:
        expert_env = _make_env(cfg)
        expert = PlannerExpert(expert_env, cfg.planner, seed=seed)
        res = evaluate_policy(expert, lambda: expert_env, episodes, reset_seed)
        return {**res, "planner": expert.stats.as_dict(), "workers": 1}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    start = time.perf_counter()
    stats = PlannerStats()
    rows: list[dict[str, Any]] = []
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(n_workers, mp_context=multiprocessing.get_context(method),
                               initializer=_worker_init, initargs=(cfg, None, 1.0))
    try:
        futures = [pool.submit(_evaluation_episode, i, reset_seed) for i in range(episodes)]
        for i, fut in enumerate(futures):
            row, part = fut.result()
            rows.append({"episode": i, **row})
            stats.merge(part)
            if progress is not None:
                progress(i + 1, episodes)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
    return {**summarize(rows), "seed": int(reset_seed), "wall_time_s": time.perf_counter() - start, "rows": rows,
            "planner": stats.as_dict(), "workers": n_workers}


def dataset_path(cfg: DatasetConfig, cache_dir: str | Path | None = None) -> Path:
    return Path(cache_dir or default_cache_dir()) / "expert" / f"dataset-{config_hash(cfg)}.npz"


def collect_dataset(damper: str = "FD-5", difficulty: str = "low", episodes: int = 100, seed: int = 0, *,
                    planner: PlannerConfig | None = None, wind: float | None = None, cache_dir: str | Path | None = None,
                    out: str | Path | None = None, tag: str = "", driver: Any = None, beta: float = 1.0,
                    action_noise: float = 0.0, reuse: bool = True, progress: Any = None,
                    workers: int | None = None, proximity: bool = False) -> Dataset:
    """D for (damper, difficulty): loaded from the cache when the same config was collected before.

    ``out`` overrides the file path (its ``.json`` sidecar goes beside it). With a ``driver`` the
    config must carry a distinct ``tag`` (the driver's identity is not part of the hash). ``workers``: as
    :func:`rollout` (not part of the config: the data do not depend on it).
    """
    cfg = DatasetConfig(damper=damper, difficulty=difficulty, episodes=episodes, seed=seed, wind=wind,
                        planner=planner or PlannerConfig(), action_noise=action_noise, tag=tag, proximity=proximity)
    if driver is not None and not tag:
        raise ValueError("a dataset rolled out with a driver policy needs a tag (the driver is not hashed)")
    path = Path(out) if out is not None else dataset_path(cfg, cache_dir)
    if reuse and path.is_file() and path.with_suffix(".json").is_file():
        meta = json.loads(path.with_suffix(".json").read_text())
        if meta.get("config_hash") == config_hash(cfg):
            return Dataset.load(path)
    ds = rollout(cfg, driver=driver, beta=beta, progress=progress, workers=workers)
    meta = manifest(cfg, seeds=[seed + i for i in range(episodes)], kind="expert-dataset", info=ds.info)
    ds.save(path, meta)
    ds.info = meta["info"]
    return ds

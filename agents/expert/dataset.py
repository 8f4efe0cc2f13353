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
(N, 25) float32, ``actions`` (N, 4) float32 (u*, N·m), ``executed`` (N, 4), ``rewards`` (N,),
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
from pydantic import BaseModel, ConfigDict, Field

from agents.expert.planner import PlannerConfig, PlannerExpert
from agents.io import atomic_save_npz, atomic_write_json, config_hash, manifest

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


def _make_env(cfg: DatasetConfig):
    import sim2d

    return sim2d.make_env("global", damper=cfg.damper, difficulty=cfg.difficulty, wind=cfg.wind)


def rollout(cfg: DatasetConfig, *, driver: Any = None, beta: float = 1.0, rng_seed: int = 0,
            progress: Any = None) -> Dataset:
    """Roll out ``cfg.episodes`` episodes; labels from the planner expert (see the module docstring)."""
    from agents.base import predict_action

    env = _make_env(cfg)
    expert = PlannerExpert(env, cfg.planner, seed=cfg.seed)
    mix = np.random.default_rng([rng_seed, cfg.seed, 17])
    cols: dict[str, list] = {k: [] for k in ("obs", "actions", "executed", "rewards", "terminated", "episode", "step")}
    ep_rows: dict[str, list] = {k: [] for k in ("seed", "success", "collision", "length", "fault")}
    low, high = env.action_space.low, env.action_space.high
    t0 = time.perf_counter()
    try:
        for i in range(cfg.episodes):
            obs, info = env.reset(seed=cfg.seed + i)
            done, k = False, 0
            while not done:
                u_star = np.clip(expert.predict(obs), low, high).astype(np.float32)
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
            if progress is not None:
                progress(i + 1, cfg.episodes)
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
               "planner": expert.stats.as_dict(), "beta": beta, "driver": driver is not None}
    return ds


def dataset_path(cfg: DatasetConfig, cache_dir: str | Path | None = None) -> Path:
    return Path(cache_dir or default_cache_dir()) / "expert" / f"dataset-{config_hash(cfg)}.npz"


def collect_dataset(damper: str = "FD-5", difficulty: str = "low", episodes: int = 100, seed: int = 0, *,
                    planner: PlannerConfig | None = None, wind: float | None = None, cache_dir: str | Path | None = None,
                    out: str | Path | None = None, tag: str = "", driver: Any = None, beta: float = 1.0,
                    action_noise: float = 0.0, reuse: bool = True, progress: Any = None) -> Dataset:
    """D for (damper, difficulty): loaded from the cache when the same config was collected before.

    ``out`` overrides the file path (its ``.json`` sidecar goes beside it). With a ``driver`` the
    config must carry a distinct ``tag`` (the driver's identity is not part of the hash).
    """
    cfg = DatasetConfig(damper=damper, difficulty=difficulty, episodes=episodes, seed=seed, wind=wind,
                        planner=planner or PlannerConfig(), action_noise=action_noise, tag=tag)
    if driver is not None and not tag:
        raise ValueError("a dataset rolled out with a driver policy needs a tag (the driver is not hashed)")
    path = Path(out) if out is not None else dataset_path(cfg, cache_dir)
    if reuse and path.is_file() and path.with_suffix(".json").is_file():
        meta = json.loads(path.with_suffix(".json").read_text())
        if meta.get("config_hash") == config_hash(cfg):
            return Dataset.load(path)
    ds = rollout(cfg, driver=driver, beta=beta, progress=progress)
    meta = manifest(cfg, seeds=[seed + i for i in range(episodes)], kind="expert-dataset", info=ds.info)
    ds.save(path, meta)
    ds.info = meta["info"]
    return ds

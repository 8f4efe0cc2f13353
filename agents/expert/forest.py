"""The learnable expert policy pi*_g of Sect. 2.2.3: a random forest fitted on D = {<S, u*>}.

A scikit-learn :class:`~sklearn.ensemble.RandomForestRegressor` (multi-output) maps the global
policy's observation to the four joint torques. It is fitted on the torques *normalised by the action
bounds* (u / u_limit in [-1, 1]), so that the splitting criterion (summed MSE over outputs) weighs the
wrist's 5 N·m like the shoulder's 40 N·m; predictions are scaled back and clipped to the action space.

Files (atomic): ``<name>.joblib`` (a joblib dump of ``{"model", "low", "high", "config"}``) and
``<name>.json`` (manifest with the config, the dataset it was fitted on and the held-out metrics).
Loading a joblib file unpickles it: only load files you wrote yourself.
"""
from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.expert.dataset import Dataset
from agents.imitation_config import ForestConfig  # defined apart, for a light run-config validation
from agents.io import atomic_write_bytes, atomic_write_json, config_hash, manifest


class ForestExpert:
    """A fitted forest as a :class:`~agents.base.Policy`: ``predict(obs)`` -> torques within bounds."""

    def __init__(self, model: Any, low: np.ndarray, high: np.ndarray, config: ForestConfig,
                 metrics: dict[str, Any] | None = None) -> None:
        self.model = model
        self.low = np.asarray(low, np.float32)
        self.high = np.asarray(high, np.float32)
        self.config = config
        self.metrics = metrics or {}

    @property
    def scale(self) -> np.ndarray:
        return (self.high - self.low) / 2.0

    @property
    def centre(self) -> np.ndarray:
        return (self.high + self.low) / 2.0

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        x = np.asarray(obs, np.float32)
        single = x.ndim == 1
        y = self.model.predict(x.reshape(1, -1) if single else x)
        u = np.clip(y * self.scale + self.centre, self.low, self.high).astype(np.float32)
        return u[0] if single else u

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        import joblib

        path = Path(path)
        buf = io.BytesIO()
        joblib.dump({"model": self.model, "low": self.low, "high": self.high,
                     "config": self.config.model_dump(mode="json"), "metrics": self.metrics}, buf, compress=3)
        atomic_write_bytes(path, buf.getvalue())
        atomic_write_json(path.with_suffix(".json"), manifest(self.config, kind="expert-forest", metrics=self.metrics,
                                                              **(extra or {})))
        return path

    @classmethod
    def load(cls, path: str | Path) -> ForestExpert:
        import joblib

        blob = joblib.load(Path(path))
        return cls(blob["model"], blob["low"], blob["high"], ForestConfig(**blob["config"]), blob.get("metrics"))


def normalise(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return (np.asarray(actions, np.float64) - (high + low) / 2.0) / ((high - low) / 2.0)


def fit_metrics(y_true: np.ndarray, y_pred: np.ndarray, scale: np.ndarray) -> dict[str, Any]:
    """R^2 (uniform average and per joint) and MSE in N·m^2 and in normalised units."""
    from sklearn.metrics import mean_squared_error, r2_score

    y_true, y_pred = np.asarray(y_true, float), np.asarray(y_pred, float)
    if len(y_true) < 2:
        return {"n": int(len(y_true))}
    return {
        "n": int(len(y_true)),
        "r2": float(r2_score(y_true, y_pred)),
        "r2_per_joint": [float(v) for v in r2_score(y_true, y_pred, multioutput="raw_values")],
        "mse_nm2": float(mean_squared_error(y_true, y_pred)),
        "mse_normalised": float(np.mean(((y_true - y_pred) / scale) ** 2)),
    }


def fit_forest(ds: Dataset, low: np.ndarray, high: np.ndarray, config: ForestConfig | None = None) -> ForestExpert:
    """Fit on D's training episodes, report the held-out fit, then refit on all of D.

    The returned expert's ``metrics`` hold ``heldout`` (R^2, MSE on the held-out episodes, fitted
    without them), ``train`` (fit on the training part) and the sample counts.
    """
    from sklearn.ensemble import RandomForestRegressor

    cfg = config or ForestConfig()
    low, high = np.asarray(low, np.float32), np.asarray(high, np.float32)
    scale = (high - low) / 2.0
    y = normalise(ds.actions, low, high)

    def make():
        return RandomForestRegressor(n_estimators=cfg.n_estimators, max_depth=cfg.max_depth,
                                     min_samples_leaf=cfg.min_samples_leaf, max_features=cfg.max_features,
                                     random_state=cfg.seed, n_jobs=cfg.n_jobs)

    t0 = time.perf_counter()
    metrics: dict[str, Any] = {"samples": len(ds)}
    if cfg.holdout > 0 and len(np.unique(ds.episode)) > 1:
        train, test = ds.split(cfg.holdout, cfg.seed)
        model = make().fit(ds.obs[train], y[train])
        expert = ForestExpert(model, low, high, cfg)
        metrics["heldout"] = fit_metrics(ds.actions[test], expert.predict(ds.obs[test]), scale)
        metrics["train"] = fit_metrics(ds.actions[train], expert.predict(ds.obs[train]), scale)
    model = make().fit(ds.obs, y)
    metrics["fit_time_s"] = time.perf_counter() - t0
    return ForestExpert(model, low, high, cfg, metrics)


def forest_path(ds_config: dict[str, Any], config: ForestConfig, cache_dir: str | Path) -> Path:
    key = config_hash({"dataset": ds_config, "forest": config.model_dump(mode="json")})
    return Path(cache_dir) / "expert" / f"forest-{key}.joblib"


def fit_or_load_forest(ds: Dataset, low: np.ndarray, high: np.ndarray, config: ForestConfig | None = None, *,
                       cache_dir: str | Path, out: str | Path | None = None, reuse: bool = True) -> ForestExpert:
    """:func:`fit_forest`, cached by the hash of (dataset config, forest config)."""
    cfg = config or ForestConfig()
    path = Path(out) if out is not None else forest_path(ds.config, cfg, cache_dir)
    if reuse and path.is_file() and path.with_suffix(".json").is_file():
        meta = json.loads(path.with_suffix(".json").read_text())
        if meta.get("dataset_config_hash") == config_hash(ds.config) and meta.get("config_hash") == config_hash(cfg):
            return ForestExpert.load(path)
    expert = fit_forest(ds, low, high, cfg)
    expert.save(path, extra={"dataset": str(ds.path) if ds.path else None, "dataset_config": ds.config,
                             "dataset_config_hash": config_hash(ds.config)})
    return expert

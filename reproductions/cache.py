"""Trained policies (and their evaluations) cached by a hash of what produced them.

Layout (default ``<out>/cache/``, i.e. ``results/cache/`` for ``plmr reproduce --out results``;
``--cache DIR`` moves it)::

    cache/
      .gitignore                      "*": checkpoints are a few MB each and are not committed
      train/<policy>-<key>/           one agents.trainer run folder (agent.pt, episodes.csv, summary.json, ...)
      eval/<kind>-<key>.csv           per-episode rows of one evaluation (agents.evaluate.EVAL_ROW_FIELDS)
      fig5/                           Fig. 5 traces and the chosen task seed
      expert/                         the imitation expert's datasets and forests (PLMR_CACHE_DIR of agents.expert)

``key`` = :func:`agents.io.config_hash` of: the full :class:`agents.run_config.TrainConfig` (all defaults
filled in) with the master's sub-policy *paths* (and a stage's ``init_from``) replaced by their own keys, plus
:func:`code_fingerprint` (the source of the simulator and the learning code). Fig. 4, Fig. 5 and
Table 2 ask for policies by config, so whatever one artefact trained the others reuse; a change of
the simulator or the algorithms changes every key, so a stale policy is never reused.

A training folder counts as finished when its ``summary.json`` and ``agent.pt`` exist. An unfinished
folder (a killed run) is continued from its ``resume.pt`` with ``resume=True`` and restarted from
scratch otherwise.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import shutil
import time
from functools import cache
from pathlib import Path
from typing import Any

from agents.io import atomic_write_text, config_hash

CACHE_SCHEMA = 1
#: source files whose content decides a trained policy (renderer, CLI and benchmarks excluded)
_FINGERPRINT_EXCLUDE = {"render.py", "snapshot.py", "snapshot_builder.py", "bench.py",
                        "ray_source.py"}  # plmr train --backend ray only: no cached run uses it


@cache
def code_fingerprint() -> str:
    """Hash of the simulator and learning source (sim2d/**/*.py and data, agents/**/*.py incl. the expert)."""
    import agents
    import sim2d

    h = hashlib.sha256()
    for pkg in (sim2d, agents):
        root = Path(pkg.__file__).resolve().parent
        files = sorted([*root.rglob("*.py"), *root.rglob("*.toml")])
        for f in files:
            if f.name in _FINGERPRINT_EXCLUDE:
                continue
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def ensure_cache_dir(cache_dir: Path) -> Path:
    cache_dir.mkdir(parents=True, exist_ok=True)
    ignore = cache_dir / ".gitignore"
    if not ignore.exists():
        atomic_write_text(ignore, "# plmr policy cache: trained checkpoints, not committed\n*\n")
    return cache_dir


def train_key(config: dict[str, Any], sub_keys: dict[str, str] | None = None) -> str:
    """Cache key of a training run (``config`` = ``TrainConfig.model_dump(mode='json')``)."""
    cfg = dict(config)
    cfg.pop("sub_policies", None)
    if sub_keys and "init_from" in sub_keys:  # the start run's key stands for its folder's path
        cfg.pop("init_from", None)
    return config_hash({"schema": CACHE_SCHEMA, "code": code_fingerprint(), "train": cfg,
                        "sub_policies": dict(sorted((sub_keys or {}).items()))})


def train_dir(cache_dir: Path, policy: str, key: str) -> Path:
    return Path(cache_dir) / "train" / f"{policy}-{key}"


def is_finished(folder: Path) -> bool:
    return (folder / "summary.json").is_file() and (folder / "agent.pt").is_file()


def train_cached(config: dict[str, Any], folder: str | Path, resume: bool = False) -> dict[str, Any]:
    """Train ``config`` into ``folder`` unless it is already there; returns a small result dict.

    The result holds ``path`` (agent.pt), ``cached`` (nothing trained now), ``wall_s`` / ``cpu_s`` of
    this call, and the run's ``env_steps``, ``episodes`` and total training ``train_wall_s``.
    """
    from agents.run_config import TrainConfig
    from agents.trainer import build_trainer

    folder = Path(folder)
    t0, c0 = time.perf_counter(), time.process_time()
    cached = is_finished(folder)
    if not cached:
        cfg = TrainConfig.model_validate(config)
        trainer = build_trainer(cfg, folder, resume=_prepare_folder(folder, resume), quiet=True)
        trainer.run()
    return _run_result(folder, cached, time.perf_counter() - t0, time.process_time() - c0)


def _prepare_folder(folder: Path, resume: bool) -> bool:
    """Make ``folder`` ready to train into: kept when ``resume`` and it holds a checkpoint (True), else emptied."""
    again = resume and (folder / "resume.pt").is_file()
    if folder.exists() and not again:
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return again


def _run_result(folder: Path, cached: bool, wall_s: float, cpu_s: float, share: int = 1) -> dict[str, Any]:
    """What a training job returns about the finished run in ``folder``; ``share``: the seeds of a batch that
    shared its process, whose summaries each hold the whole batch's wall-clock."""
    summary = json.loads((folder / "summary.json").read_text())
    return {
        "path": str(folder / "agent.pt"), "folder": str(folder), "cached": cached, "wall_s": wall_s, "cpu_s": cpu_s,
        "env_steps": int(summary["env_steps"]), "episodes": int(summary["episodes"]),
        "train_wall_s": float(summary["wall_time_s"]) / share, "imitation": _imitation_note(folder),
    }


def train_batch_cached(configs: list[dict[str, Any]], folders: list[str], resume: bool = False) -> dict[str, Any]:
    """Train the seeds ``configs`` (one policy's, differing only in ``agents.seed_batch_run.PER_SEED_FIELDS``) into
    ``folders`` as one seed batch (``agents.seed_batch_run.SeedBatch``), those not already there.

    Returns ``wall_s`` / ``cpu_s`` of this call and ``cached`` (nothing trained now); each seed's own result is
    its job's, :func:`batch_member`. An interrupted batch whose seeds stopped at different env steps (it can only
    have been run seed by seed) resumes seed by seed."""
    from agents.run_config import TrainConfig
    from agents.seed_batch_run import SeedBatch
    from agents.trainer import ResumeError

    t0, c0 = time.perf_counter(), time.process_time()
    dirs = [Path(f) for f in folders]
    todo = [k for k, d in enumerate(dirs) if not is_finished(d)]
    if todo:
        cfgs = [TrainConfig.model_validate(configs[k]) for k in todo]
        again = [_prepare_folder(dirs[k], resume) for k in todo]
        try:
            SeedBatch(cfgs, [dirs[k] for k in todo], resume=any(again), quiet=True, progress=False).run()
        except ResumeError:
            for k in todo:
                train_cached(configs[k], dirs[k], resume=True)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "cached": not todo}


def batch_member(folder: str, share: int) -> dict[str, Any]:
    """A seed of a training batch of ``share`` seeds, after the batch: its run's result, as :func:`train_cached`
    gives it (``wall_s`` 0: the batch's job has it; ``train_wall_s`` its share of the batch's)."""
    return _run_result(Path(folder), False, 0.0, 0.0, share=share)


def _imitation_note(folder: Path) -> Any:
    try:
        cfg = json.loads((folder / "config.json").read_text())
    except OSError:
        return None
    return cfg.get("init")


def eval_key(spec: dict[str, Any]) -> str:
    return config_hash({"schema": CACHE_SCHEMA, "code": code_fingerprint(), "eval": spec})


def eval_path(cache_dir: Path, kind: str, key: str) -> Path:
    return Path(cache_dir) / "eval" / f"{kind}-{key}.csv"


def write_rows(path: Path, fields: tuple[str, ...], rows: list[dict[str, Any]]) -> Path:
    """Rows as CSV, atomically (floats with repr, NaN as empty)."""
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: _cell(v) for k, v in row.items()})
    return atomic_write_text(path, buf.getvalue())


def _cell(v: Any) -> Any:
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v

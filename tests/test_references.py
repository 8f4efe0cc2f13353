"""Determinism pinned by stored references (issue #19 item 5).

For every registered env, a seeded 200-step rollout (seeded random actions) is hashed: observations, rewards
and flags. For one short seeded training run, its evaluation rows are stored. A deliberate change of the
physics, the observations or the learner updates these references in the same commit, with its reason:

    PLMR_UPDATE_REFERENCES=1 python -m pytest tests/test_references.py
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sim2d

REFS = Path(__file__).parent / "data" / "references.json"
UPDATE = os.environ.get("PLMR_UPDATE_REFERENCES") == "1"
ENVS = [  # (id, keyword arguments): the bolt interface as the recipes use it, and the paper's (the defaults)
    ("plmr/GlobalAvoid-v0", {}),
    ("plmr/LocalApproach-v0", {"frame": "bolt", "tightening": "spin", "start": "handover"}),
    ("plmr/LocalApproach-v0", {}),
    ("plmr/LocalTighten-v0", {"frame": "bolt", "tightening": "spin", "start": "seated"}),
    ("plmr/LocalTighten-v0", {}),
    ("plmr/FullTask-v0", {"tightening": "spin"}),
    ("plmr/Master-v0", {"tightening": "spin"}),  # the master runs the scripted phases
]


def _load() -> dict:
    return json.loads(REFS.read_text()) if REFS.is_file() else {}


def _check(key: str, value) -> None:
    refs = _load()
    if UPDATE:
        refs[key] = value
        REFS.write_text(json.dumps(refs, indent=1, sort_keys=True) + "\n")
        return
    assert key in refs, f"no stored reference {key!r}: run with PLMR_UPDATE_REFERENCES=1 and commit the reason"
    assert refs[key] == value, f"{key}: differs from the stored reference (physics, observations or learner changed)"


def rollout_hash(env_id: str, kwargs: dict, steps: int = 200, seed: int = 7) -> str:
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(seed)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    h.update(np.asarray(obs, np.float32).tobytes())
    for _ in range(steps):
        obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        h.update(np.asarray(obs, np.float32).tobytes())
        h.update(np.float64(reward).tobytes() + bytes([term, trunc]))
        if term or trunc:
            obs, _ = env.reset()
            h.update(np.asarray(obs, np.float32).tobytes())
    env.close()
    return h.hexdigest()


@pytest.mark.parametrize("env_id,kwargs", ENVS, ids=[f"{e}{'-bolt' if k else ''}" for e, k in ENVS])
def test_seeded_rollout_matches_its_stored_hash(env_id, kwargs):
    assert sim2d.POLICY_ENV_IDS  # registers the ids
    _check(f"rollout {env_id} {json.dumps(kwargs, sort_keys=True)}", rollout_hash(env_id, kwargs))


def test_short_training_run_gives_its_stored_evaluation_rows(tmp_path):
    from agents.run_config import make_config
    from agents.trainer import build_trainer

    cfg = make_config("reproductions/recipes/tighten.toml" if Path("reproductions").is_dir() else None,
                      {"steps": 400, "eval_every": 200, "eval_episodes": 3, "seed": 5,
                       "ddpg": {"learning_starts": 100}})
    # evaluated from seated starts as the training (no shipped approach policy of seed 5 to lead in, A29)
    cfg = cfg.model_copy(update={"env_kwargs": {"start": "seated"}})
    build_trainer(cfg, tmp_path / "run", quiet=True).run()
    with open(tmp_path / "run" / "eval.csv", newline="") as fh:
        rows = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(fh)]
    _check("training tighten recipe seed 5, 400 steps: eval rows", rows)

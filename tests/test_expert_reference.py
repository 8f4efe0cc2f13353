"""The planner expert's dataset pinned by a stored reference (issue #19: "the expert dataset is not reproducible").

A tiny dataset config (the default imitation settings: DART noise 0.2, the default planner; a few FD-5 low
episodes) is rolled out and hashed: observations, labels, executed actions, rewards, flags and the episode
table. Rolling it out twice in one process must give the same hash (every draw is seeded: env resets with
``seed + i``, the planner's generator with ``[seed, episode]``, the noise with ``[0, seed, 17]``), and the hash
must be the stored one, so that a change of the planner, the checker or the env shows here and not as a
dataset of another size months later. A deliberate change updates the reference in the same commit, with
its reason:

    PLMR_UPDATE_REFERENCES=1 python -m pytest tests/test_expert_reference.py

What was found about the gap (D of the default config, hash c204c224015c: 35,965 samples and expert
success 0.866 built at 74a8247 and again now, against 36,462 / 0.8775 in results/expert, committed at
62ed324). No draw is unseeded: the rollout at HEAD reproduces the cached D episode for episode. The config
is the same (same hash). The code of 62ed324, given the same inputs (the episode's reset seed, the planner's
generator, the noise stream advanced past the earlier episodes of today's D), gives today's bytes on every
episode of D (670 compared byte for byte on 2026-12-17, the other 130 by length and outcome before), and
so does 98b45da (before fecb617 reused the pymunk space between episodes) on episodes 0-29. One episode of
another length shifts the noise stream (4 normals per step) of all later episodes, so the published D
came from code that 62ed324 does not hold: the session's working tree before that commit, reused from the
cache because the cache key hashes the config, not the code ("cached": true in the results JSON).
The parallel builder (tests/test_expert_parallel.py) must give these hashes too.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from agents.expert.dataset import DatasetConfig, rollout
from agents.imitation_config import ImitationConfig
from agents.io import config_hash

REFS = Path(__file__).parent / "data" / "expert_reference.json"
UPDATE = os.environ.get("PLMR_UPDATE_REFERENCES") == "1"
#: (seed, episodes): the first episodes of the default D, and three from seed 16 (56, 30, 60 steps)
CONFIGS = [(0, 3), (16, 3)]


def tiny_config(seed: int, episodes: int) -> DatasetConfig:
    imitation = ImitationConfig()
    return DatasetConfig(damper="FD-5", difficulty="low", episodes=episodes, seed=seed, planner=imitation.planner,
                         action_noise=imitation.action_noise)


def dataset_digest(cfg: DatasetConfig) -> dict:
    ds = rollout(cfg)
    h = hashlib.sha256()
    for name in ("obs", "actions", "executed", "rewards", "terminated", "episode", "step"):
        h.update(np.ascontiguousarray(getattr(ds, name)).tobytes())
    for name in sorted(ds.episodes):
        h.update(name.encode() + np.ascontiguousarray(ds.episodes[name]).tobytes())
    return {"config_hash": config_hash(cfg), "samples": len(ds), "lengths": ds.episodes["length"].tolist(),
            "success": ds.episodes["success"].astype(int).tolist(), "sha256": h.hexdigest()}


@pytest.mark.parametrize(("seed", "episodes"), CONFIGS)
def test_tiny_expert_dataset_matches_its_stored_reference(seed, episodes):
    cfg = tiny_config(seed, episodes)
    got = dataset_digest(cfg)
    assert dataset_digest(cfg) == got  # no unseeded draw: the same config gives the same data
    key = f"dataset FD-5 low seed {seed}, {episodes} episodes"
    refs = json.loads(REFS.read_text()) if REFS.is_file() else {}
    if UPDATE:
        refs[key] = got
        REFS.write_text(json.dumps(refs, indent=1, sort_keys=True) + "\n")
        return
    assert key in refs, f"no stored reference {key!r}: run with PLMR_UPDATE_REFERENCES=1 and commit the reason"
    assert got == refs[key], f"{key}: differs from the stored reference (planner, checker or env changed)"

"""The planner expert's roll-outs over several processes (issue #17 item 5): the same bytes whatever the
number of workers, and no random-forest fit that no policy needs.

Episode ``i`` of a roll-out is reset with ``seed + i`` and its planner draws from ``[seed, i + 1]``; only
the mixing stream (DART noise, the driver's share) runs through all episodes. With it the workers plan
each episode's first step and this process rolls the episodes out in order; without it whole episodes
run in the workers. Either way the data must equal the one-process roll-out, and the stored references
of tests/test_expert_reference.py hold with 2 workers too.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from agents.expert.dataset import (DatasetConfig, default_workers, episodes_independent, evaluate_planner,
                                   resolve_workers, rollout)
from agents.imitation_config import ImitationConfig

REFS = Path(__file__).parent / "data" / "expert_reference.json"


def digest(ds) -> str:
    """The hash of tests/test_expert_reference.py (arrays and the episode table)."""
    h = hashlib.sha256()
    for name in ("obs", "actions", "executed", "rewards", "terminated", "episode", "step"):
        h.update(np.ascontiguousarray(getattr(ds, name)).tobytes())
    for name in sorted(ds.episodes):
        h.update(name.encode() + np.ascontiguousarray(ds.episodes[name]).tobytes())
    return h.hexdigest()


def config(seed: int, episodes: int, noise: float | None = None) -> DatasetConfig:
    im = ImitationConfig()
    return DatasetConfig(damper="FD-5", difficulty="low", episodes=episodes, seed=seed, planner=im.planner,
                         action_noise=im.action_noise if noise is None else noise)


class Pusher:
    """A picklable stand-in for the actor DAgger rolls out: a fixed torque from the observation."""

    def predict(self, obs, deterministic=True):
        return np.tanh(np.asarray(obs[:4], np.float32) * 3.0) * np.array([40.0, 30.0, 15.0, 5.0], np.float32)


@pytest.mark.parametrize(("seed", "episodes"), [(0, 3), (16, 3)])
def test_two_workers_give_the_stored_reference_dataset(seed, episodes):
    """DART noise 0.2 (one mixing stream through the episodes): the first plans come from the workers."""
    ref = json.loads(REFS.read_text())[f"dataset FD-5 low seed {seed}, {episodes} episodes"]
    cfg = config(seed, episodes)
    assert not episodes_independent(cfg)
    ds = rollout(cfg, workers=2)
    assert ds.info["workers"] == 2
    assert digest(ds) == ref["sha256"] and ds.episodes["length"].tolist() == ref["lengths"]


@pytest.mark.parametrize(("noise", "beta"), [(0.0, 0.0), (0.2, 0.5)])
def test_driven_rollouts_are_byte_identical_with_one_or_two_workers(noise, beta):
    """DAgger's roll-outs (driver, beta 0, no noise: independent episodes, run whole in the workers) and a
    mixed one (noise, beta 0.5: the mixing stream decides each step)."""
    cfg = DatasetConfig(damper="FD-5", difficulty="low", episodes=3, seed=300, planner=ImitationConfig().planner,
                        action_noise=noise, tag="test")
    assert episodes_independent(cfg, Pusher(), beta) == (noise == 0.0)
    one, two = (rollout(cfg, driver=Pusher(), beta=beta, workers=w) for w in (1, 2))
    assert digest(one) == digest(two)
    drop = lambda s: {k: v for k, v in s.items() if k != "plan_time_s"}  # noqa: E731
    assert drop(one.info["planner"]) == drop(two.info["planner"])


def test_planner_evaluation_rows_do_not_depend_on_the_workers():
    one, two = (evaluate_planner("FD-5", "low", 2, 1_000_000, seed=0, workers=w) for w in (1, 2))
    assert one["rows"] == two["rows"] and two["workers"] == 2
    assert one["success_rate"] == two["success_rate"] and one["planner"]["plans"] == two["planner"]["plans"]


def test_progress_is_reported_after_every_episode_with_workers():
    seen = []
    rollout(config(0, 2), workers=2, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]


def test_worker_count_defaults_and_bounds(monkeypatch):
    monkeypatch.delenv("PLMR_EXPERT_WORKERS", raising=False)
    assert default_workers() >= 1
    assert resolve_workers(8, 3) == 3 and resolve_workers(None, 1) == 1
    monkeypatch.setenv("PLMR_EXPERT_WORKERS", "2")
    assert default_workers() == 2
    for bad in ("0", "two"):
        monkeypatch.setenv("PLMR_EXPERT_WORKERS", bad)
        with pytest.raises(ValueError, match="PLMR_EXPERT_WORKERS"):
            default_workers()
    with pytest.raises(ValueError, match="workers"):
        resolve_workers(0, 5)


def test_cli_refuses_a_bad_worker_count_in_one_line(tmp_path, monkeypatch, capsys):
    main = pytest.importorskip("plmr_cli.main").main
    assert main(["expert", "collect", "--episodes", "1", "--workers", "0", "--cache", str(tmp_path)]) == 2
    monkeypatch.setenv("PLMR_EXPERT_WORKERS", "many")
    assert main(["expert", "collect", "--episodes", "1", "--cache", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--workers" in err[0] and "PLMR_EXPERT_WORKERS='many'" in err[1]
    assert not list(tmp_path.rglob("*.npz"))


def test_cloning_on_the_planners_labels_fits_no_forest(tmp_path, monkeypatch, one_torch_thread):
    """``expert evaluate --policy planner --policy bc`` used to fit (and cache, 77 MB) a forest that
    neither policy needs; with the planner's labels the forest is not fitted, with the forest's it is."""
    import agents.imitation as imitation
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG
    import sim2d

    def no_forest(*args, **kwargs):
        raise AssertionError("the random forest was fitted")

    monkeypatch.setattr(imitation, "fit_or_load_forest", no_forest)
    env = sim2d.make_env("global")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed=0)
    env.close()
    cfg = ImitationConfig(episodes=2, epochs=1, critic_steps=0, dagger_rounds=1, dagger_episodes=2, dagger_epochs=1)
    info = imitation.pretrain_global_actor(agent, "FD-5", "low", imitation=cfg, seed=0, cache_dir=tmp_path,
                                           workers=2)
    assert info["forest_metrics"] is None and info["dataset_samples"] > 0 and len(info["dagger"]) == 1
    assert not list(tmp_path.rglob("forest-*"))
    forest_cfg = cfg.model_copy(update={"label_source": "forest"})
    with pytest.raises(AssertionError, match="forest was fitted"):
        imitation.pretrain_global_actor(agent, "FD-5", "low", imitation=forest_cfg, seed=0, cache_dir=tmp_path)

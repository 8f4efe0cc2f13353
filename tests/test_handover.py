"""Hand-over starts (departure A29): a local episode begins where a frozen lead sub-policy hands over."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim2d
from sim2d import tasks
from sim2d.subpolicy import LEAD_IN_DECISIONS, LEAD_IN_TRIES, LEADS

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_GLOBAL = ROOT / "results" / "policies" / "global" / "FD-5-low-s0.pt"
BOLT = {"frame": "bolt", "tightening": "spin"}


class _Still:
    """A lead that never moves the arm (so never hands over)."""

    calls = 0

    def predict(self, obs, deterministic=True):
        _Still.calls += 1
        return np.zeros(4, dtype=np.float32)


def _scripted_global_lead(env):
    from sim2d.scripted import ScriptedController

    return ScriptedController(env).phase_policy("global")


def test_rollout_start_begins_where_the_global_sub_goal_holds():
    env = sim2d.make_env("approach", **BOLT)
    env.unwrapped.lead_policy = _scripted_global_lead(env)
    for seed in (0, 1, 2):
        obs, info = env.reset(seed=seed, options={"start": "rollout"})
        ep = env.unwrapped.episode
        _, e, _ = ep.errors()
        assert info["start_kind"] == "rollout"
        assert tasks.subgoal_reached("global", e, ep.progress, ep.params.thresholds)
        assert ep.time == 0.0 and ep.path_length == 0.0 and info["time_s"] == 0.0
        assert env.observation_space.contains(obs)


def test_rollout_start_is_reproducible_from_the_seed():
    def start(seed):
        env = sim2d.make_env("approach", **BOLT)
        env.unwrapped.lead_policy = _scripted_global_lead(env)
        obs, _ = env.reset(seed=seed, options={"start": "rollout"})
        return obs, env.unwrapped.episode.state.qd.copy()

    (a, qa), (b, qb) = start(5), start(5)
    assert np.array_equal(a, b) and np.array_equal(qa, qb)


def test_a_lead_that_never_hands_over_falls_back_to_the_fallback_start():
    _Still.calls = 0
    env = sim2d.make_env("approach", start="rollout", lead_policy=_Still(), **BOLT)
    _, info = env.reset(seed=3)
    assert info["start_kind"] == LEADS["approach"][2] == "handover"
    assert _Still.calls == LEAD_IN_TRIES * LEAD_IN_DECISIONS * 10  # every try ran to its time limit


def test_rollout_share_mixes_rollout_and_fallback_starts_and_only_fallbacks_feed_the_curriculum():
    env = sim2d.make_env("approach", start="rollout", lead_policy=_Still(), rollout_share=0.0,
                         start_distance="adaptive", **BOLT)
    kinds = [env.reset(seed=s)[1]["start_kind"] for s in range(4)]
    assert kinds == ["handover"] * 4
    assert env.unwrapped.curriculum is not None


@pytest.mark.parametrize("kwargs, match", [
    ({"start": "rollout"}, "needs lead_policy"),
    ({"start": "rollout", "lead_policy": _Still(), "rollout_share": 1.5}, "rollout_share 1.5"),
    ({"start": "rollout", "lead_policy": "some/path.pt"}, "allowed a policy with predict"),
])
def test_bad_rollout_settings_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim2d.make_env("approach", **kwargs)


def test_rollout_start_is_refused_on_a_task_without_a_lead():
    with pytest.raises(ValueError, match="start 'rollout' on 'global'"):
        sim2d.make_env("global", start="rollout", lead_policy=_Still())
    env = sim2d.make_env("global")
    with pytest.raises(ValueError, match="start 'rollout' on 'global'"):
        env.reset(seed=0, options={"start": "rollout"})


@pytest.mark.skipif(not SHIPPED_GLOBAL.is_file(), reason="no shipped global policy")
def test_env_factory_loads_the_lead_by_a_path_with_the_run_s_setting_and_seed(tmp_path):
    from agents.run_config import TrainConfig
    from agents.trainer import EnvFactory

    template = str(ROOT / "results" / "policies" / "global" / "{damper}-{difficulty}-s{seed}.pt")
    config = TrainConfig(policy="approach", seed=0, env_kwargs={"start": "rollout", "lead_policy": template})
    factory = EnvFactory.from_config(config)
    assert factory.env_kwargs["lead_policy"] == str(SHIPPED_GLOBAL)
    env = factory()
    _, info = env.reset(seed=0)
    assert info["start_kind"] in ("rollout", "handover")
    with pytest.raises(ValueError, match="lead_policy 'x-{bad}.pt'"):
        EnvFactory.from_config(TrainConfig(policy="approach", env_kwargs={"start": "rollout", "lead_policy": "x-{bad}.pt"}))


@pytest.mark.skipif(not SHIPPED_GLOBAL.is_file(), reason="no shipped global policy")
def test_training_envs_name_their_lead_by_setting_and_seed_too(tmp_path):
    """``train_env_kwargs`` may start from a lead's hand-overs as the evaluation env may (approach_refine.toml):
    the run builds (its training env probed with the lead loaded) where the unfilled path could not be read."""
    from agents.run_config import TrainConfig
    from agents.trainer import build_trainer, with_lead_path

    template = str(ROOT / "results" / "policies" / "global" / "{damper}-{difficulty}-s{seed}.pt")
    kwargs = {"start": "rollout", "lead_policy": template, "rollout_share": 0.5}
    config = TrainConfig(policy="approach", seed=0, steps=10, train_env_kwargs=kwargs)
    assert with_lead_path(kwargs, config) == {**kwargs, "lead_policy": str(SHIPPED_GLOBAL)}
    trainer = build_trainer(config, tmp_path / "run", quiet=True)
    assert trainer.source.env_factory.env_kwargs["lead_policy"] == str(SHIPPED_GLOBAL)
    trainer.source.close()

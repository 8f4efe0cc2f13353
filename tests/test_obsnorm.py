"""DDPG options of departures A14 (fixed input normalisation) and A15 (small actor output layer).

The fast update with both options is checked against the plain reference of ``test_fast_update`` (the
reference uses the modules' own forwards, which carry the normalisation), checkpoints carry the
normalisation buffers, and the defaults leave the networks exactly as before (no extra buffers).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.checkpoint import load_agent, save_agent
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from agents.obsnorm import INDICATOR_SCALES, policy_obs_scale
from agents.run_config import ConfigError, TrainConfig, make_config
from agents.trainer import build_agent
from test_fast_update import BOX, N_UPDATES, OBS, RefDDPG, _assert_modules_close, _batches

NORM = (np.linspace(-0.5, 0.5, 25).astype(np.float32), np.geomspace(0.01, 3.0, 25).astype(np.float32))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_defaults_keep_the_paper_networks():
    agent = DDPG(OBS, BOX, DDPGConfig(), seed=0)
    assert set(agent.actor.state_dict()) == {"action_scale", "action_bias", "body.0.weight", "body.0.bias",
                                             "body.2.weight", "body.2.bias", "body.4.weight", "body.4.bias"}
    assert "obs_scale" not in agent.critic.state_dict()
    # Glorot output layer: bound sqrt(6 / (256 + 4)) ~ 0.15, far above the small init
    assert float(agent.actor.body[-1].weight.detach().abs().max()) > 0.05


def test_small_output_init_gives_a_near_zero_policy():
    agent = DDPG(OBS, BOX, DDPGConfig(actor_out_init=3e-3), seed=0)
    last = agent.actor.body[-1]
    assert float(last.weight.detach().abs().max()) <= 3e-3 and float(last.bias.detach().abs().max()) <= 3e-3
    x = np.random.default_rng(0).uniform(-1, 1, (32, 25)).astype(np.float32)
    assert np.all(np.abs(agent.predict(x)) <= 0.05 * BOX.high)


def test_normalised_forward_is_the_scaled_input():
    agent = DDPG(OBS, BOX, DDPGConfig(obs_norm="indicators"), seed=1, obs_norm=NORM)
    raw = DDPG(OBS, BOX, DDPGConfig(), seed=1)  # same weights (same seed), no normalisation
    x = torch.rand(8, 25)
    z = (x - torch.from_numpy(NORM[0])) / torch.from_numpy(NORM[1])
    torch.testing.assert_close(agent.actor(x), raw.actor(z), rtol=0, atol=0)
    a = torch.rand(8, 4)
    torch.testing.assert_close(agent.critic(x, a), raw.critic(z, a), rtol=0, atol=0)


def test_fast_update_matches_reference_with_both_options():
    agent = DDPG(OBS, BOX, DDPGConfig(obs_norm="indicators", actor_out_init=3e-3), seed=3, obs_norm=NORM)
    ref = RefDDPG(agent)
    for b in _batches(N_UPDATES, discrete=False):
        out = agent.update(b)
        critic_loss, actor_loss = ref.update(b)
        assert out["critic_loss"] == pytest.approx(critic_loss, rel=1e-5)
        assert out["actor_loss"] == pytest.approx(actor_loss, rel=1e-5, abs=1e-6)
    for mine, theirs in ((agent.actor, ref.actor), (agent.critic, ref.critic),
                         (agent.actor_target, ref.actor_t), (agent.critic_target, ref.critic_t)):
        _assert_modules_close(mine, theirs)
    for net in (agent.actor, agent.critic, agent.actor_target, agent.critic_target):
        np.testing.assert_array_equal(net.obs_scale.numpy(), NORM[1])


def test_checkpoint_carries_the_normalisation(tmp_path):
    agent = DDPG(OBS, BOX, DDPGConfig(obs_norm="indicators"), seed=2, obs_norm=NORM)
    for b in _batches(5, discrete=False):
        agent.update(b)
    path = save_agent(tmp_path / "a.ckpt", agent, policy="approach", env_id="plmr/Toy-v0", env_kwargs={},
                      config=agent.config)
    loaded, _ = load_agent(path)
    np.testing.assert_array_equal(loaded.actor.obs_scale.numpy(), NORM[1])
    np.testing.assert_array_equal(loaded.critic_target.obs_offset.numpy(), NORM[0])
    x = np.random.default_rng(1).uniform(-1, 1, (16, 25)).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(x), agent.predict(x))
    b = next(_batches(1, discrete=False, seed=9))
    assert loaded.update(b) == agent.update(b)


def test_indicator_table_matches_every_policy_observation():
    from sim2d.tasks import INDICATORS, POLICY_INDICATORS, policy_index

    assert {n for n, _, _ in INDICATORS} == set(INDICATOR_SCALES)
    for policy in POLICY_INDICATORS:
        offset, scale = policy_obs_scale(policy)
        assert scale.shape == offset.shape == policy_index(policy).shape
        assert np.all(scale > 0) and np.all(offset == 0)
    with pytest.raises(ValueError, match="unknown policy"):
        policy_obs_scale("nope")


def test_trainer_builds_the_policy_normalisation():
    sim2d = pytest.importorskip("sim2d")
    cfg = TrainConfig(policy="approach", ddpg=DDPGConfig(obs_norm="indicators"))
    env = sim2d.make_env("approach")
    agent = build_agent(cfg, env)
    np.testing.assert_array_equal(agent.actor.obs_scale.numpy(), policy_obs_scale("approach")[1])
    with pytest.raises(ConfigError, match="obs_norm"):
        make_config(overrides={"env_id": "Pendulum-v1", "ddpg": {"obs_norm": "indicators"}})
    assert isinstance(env.observation_space, gym.spaces.Box)

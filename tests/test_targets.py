"""TD targets of eq. 3 on hand-computed tensors (DQN vs DDQN, termination vs truncation, DDPG)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.base import Batch
from agents.config import DDPGConfig, DQNConfig
from agents.ddpg import DDPG, ddpg_targets
from agents.dqn import DQN, td_targets

GAMMA = 0.9

# Two transitions. Row 0: online argmax (a=0) differs from target argmax (a=2).
# Row 1: both argmaxes are a=1.
Q_ONLINE_NEXT = torch.tensor([[5.0, 1.0, 2.0], [0.0, 4.0, 1.0]])
Q_TARGET_NEXT = torch.tensor([[1.0, 0.0, 3.0], [2.0, 6.0, 1.0]])
REWARDS = torch.tensor([1.0, -1.0])


def test_ddqn_uses_online_argmax_and_target_value():
    y = td_targets(Q_ONLINE_NEXT, Q_TARGET_NEXT, REWARDS, torch.zeros(2), GAMMA, double=True)
    # row 0: a* = argmax online = 0 -> Q'(s', 0) = 1.0 ; row 1: a* = 1 -> Q'(s', 1) = 6.0
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.9 * 1.0, -1.0 + 0.9 * 6.0]))


def test_dqn_uses_target_max():
    y = td_targets(Q_ONLINE_NEXT, Q_TARGET_NEXT, REWARDS, torch.zeros(2), GAMMA, double=False)
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.9 * 3.0, -1.0 + 0.9 * 6.0]))


def test_dqn_and_ddqn_differ_only_where_argmaxes_differ():
    y_dqn = td_targets(Q_ONLINE_NEXT, Q_TARGET_NEXT, REWARDS, torch.zeros(2), GAMMA, double=False)
    y_ddqn = td_targets(Q_ONLINE_NEXT, Q_TARGET_NEXT, REWARDS, torch.zeros(2), GAMMA, double=True)
    assert y_dqn[0] > y_ddqn[0]  # DQN's max overestimates relative to the decoupled estimate
    assert y_dqn[1] == y_ddqn[1]


def test_termination_stops_bootstrap_truncation_does_not():
    terminated = torch.tensor([1.0, 0.0])  # row 1 stands for a time-limit truncation: terminated=False
    for double in (False, True):
        y = td_targets(Q_ONLINE_NEXT, Q_TARGET_NEXT, REWARDS, terminated, GAMMA, double=double)
        assert y[0] == REWARDS[0]
        torch.testing.assert_close(y[1], torch.tensor(-1.0 + 0.9 * 6.0))


def test_dqn_agent_targets_use_its_networks():
    obs_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    agent = DQN(obs_space, gym.spaces.Discrete(3, start=-1), DQNConfig(gamma=GAMMA), seed=0)
    batch = Batch(torch.zeros(2, 2), torch.tensor([-1, 1]), REWARDS, torch.randn(2, 2), torch.tensor([0.0, 1.0]))
    with torch.no_grad():
        expected = td_targets(agent.qnet(batch.next_obs), agent.qnet_target(batch.next_obs), REWARDS,
                              batch.terminated, GAMMA, double=True)
    torch.testing.assert_close(agent.targets(batch), expected)
    assert agent.targets(batch)[1] == REWARDS[1]


def test_ddpg_target_hand_example():
    rewards = torch.tensor([0.5, 2.0, -1.0])
    q_next = torch.tensor([10.0, 10.0, -4.0])
    terminated = torch.tensor([0.0, 1.0, 0.0])
    y = ddpg_targets(rewards, terminated, q_next, 0.99)
    torch.testing.assert_close(y, torch.tensor([0.5 + 9.9, 2.0, -1.0 - 3.96]))


@pytest.mark.parametrize("reward_scale", [1.0, 0.01])
def test_ddpg_agent_target_goes_through_target_actor_and_critic(reward_scale):
    """y = s R + gamma (1 - terminated) Q'(S', mu'(S')), s the reward scale (1: paper; departure A24)."""
    obs_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    act_space = gym.spaces.Box(-3.0, 3.0, (1,), np.float32)
    agent = DDPG(obs_space, act_space, DDPGConfig(gamma=0.5, reward_scale=reward_scale), seed=0)
    with torch.no_grad():
        # Target critic Q'(s, a) = 4 + 2 * a_normalised, target actor mu'(s) = 3 * tanh(c) with c fixed.
        for p in agent.critic_target.parameters():
            p.zero_()
        agent.critic_target.out.bias.fill_(4.0)
        agent.critic_target.out.weight.fill_(1.0)
        agent.critic_target.action_path.weight[0, 0] = 2.0
        agent.critic_target.action_path.bias[0] = 10.0  # keeps the ReLU unit active
        for p in agent.actor_target.parameters():
            p.zero_()
        agent.actor_target.body[-1].bias.fill_(float(np.arctanh(0.5)))  # mu' = 3 * 0.5 = 1.5 -> normalised 0.5
    batch = Batch(torch.zeros(2, 2), torch.zeros(2, 1), torch.tensor([1.0, 1.0]), torch.zeros(2, 2),
                  torch.tensor([0.0, 1.0]))
    q_next = 4.0 + 10.0 + 2.0 * 0.5
    torch.testing.assert_close(agent.critic_targets(batch),
                               torch.tensor([reward_scale + 0.5 * q_next, reward_scale]))

"""Per-parameter ("l2norm") gradient clipping and MATLAB-style Ornstein–Uhlenbeck noise."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.clipping import add_l2_to_grads_, clip_grad_per_parameter_
from agents.noise import OrnsteinUhlenbeckNoise


def _params_with_grads(*grads):
    params = [torch.nn.Parameter(torch.zeros_like(g)) for g in grads]
    for p, g in zip(params, grads):
        p.grad = g.clone()
    return params


def test_per_parameter_clipping_treats_each_tensor_on_its_own():
    small = torch.tensor([0.3, 0.4])          # norm 0.5: untouched
    large = torch.tensor([[3.0, 0.0], [0.0, 4.0]])  # norm 5: scaled to norm exactly 1
    params = _params_with_grads(small, large)
    norms = clip_grad_per_parameter_(params, 1.0)
    torch.testing.assert_close(norms, torch.tensor([0.5, 5.0]))
    torch.testing.assert_close(params[0].grad, small)
    torch.testing.assert_close(torch.linalg.vector_norm(params[1].grad), torch.tensor(1.0))
    torch.testing.assert_close(params[1].grad, large / 5.0)


def test_per_parameter_clipping_differs_from_global():
    small, large = torch.tensor([0.3, 0.4]), torch.tensor([3.0, 4.0])
    ours = _params_with_grads(small, large)
    glob = _params_with_grads(small, large)
    clip_grad_per_parameter_(ours, 1.0)
    torch.nn.utils.clip_grad_norm_(glob, 1.0)  # MATLAB "global-l2norm": one factor 1/||(g1, g2)||
    total = math.sqrt(0.5**2 + 5.0**2)
    torch.testing.assert_close(glob[0].grad, small / total)
    assert not torch.allclose(ours[0].grad, glob[0].grad)
    assert not torch.allclose(ours[1].grad, glob[1].grad)


def test_l2_applies_to_weights_not_biases():
    layer = torch.nn.Linear(2, 2)
    with torch.no_grad():
        layer.weight.fill_(2.0)
        layer.bias.fill_(3.0)
    layer.weight.grad = torch.zeros_like(layer.weight)
    layer.bias.grad = torch.zeros_like(layer.bias)
    add_l2_to_grads_(layer, 1e-4)
    torch.testing.assert_close(layer.weight.grad, torch.full((2, 2), 2e-4))
    torch.testing.assert_close(layer.bias.grad, torch.zeros(2))


def test_ou_mean_attraction_without_noise():
    noise = OrnsteinUhlenbeckNoise(2, mean=1.0, std=0.0, mean_attraction=0.15, sample_time=0.1, seed=0)
    noise.x = np.array([0.0, 3.0])
    x = noise.sample()
    # x <- x + 0.15 * (1 - x) * 0.1
    np.testing.assert_allclose(x, [0.015, 3.0 - 0.03], rtol=1e-6)
    for _ in range(2000):
        x = noise.sample()
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-4)


def test_ou_step_matches_matlab_formula():
    noise = OrnsteinUhlenbeckNoise(3, std=0.2, mean_attraction=0.15, sample_time=0.1, seed=7)
    draws = np.random.default_rng(7).standard_normal(3)
    np.testing.assert_allclose(noise.sample(), 0.2 * math.sqrt(0.1) * draws, rtol=1e-6)


def test_ou_std_decays_per_sample_to_floor():
    noise = OrnsteinUhlenbeckNoise(1, std=0.2, std_decay=1e-4, std_min=0.19, seed=0)
    noise.sample()
    assert noise.std == pytest.approx(0.2 * (1 - 1e-4), rel=1e-12)
    for _ in range(9):
        noise.sample()
    assert noise.std == pytest.approx(0.2 * (1 - 1e-4) ** 10, rel=1e-12)
    for _ in range(2000):
        noise.sample()
    assert noise.std == 0.19
    noise.reset()  # reset returns the state to the mean but keeps the decayed std
    assert noise.std == 0.19 and np.all(noise.x == 0.0)


def test_ou_seeded_reproducible_and_resumable():
    a, b = OrnsteinUhlenbeckNoise(2, seed=3), OrnsteinUhlenbeckNoise(2, seed=3)
    np.testing.assert_array_equal(np.stack([a.sample() for _ in range(5)]), np.stack([b.sample() for _ in range(5)]))
    assert not np.array_equal(OrnsteinUhlenbeckNoise(2, seed=4).sample(), OrnsteinUhlenbeckNoise(2, seed=3).sample())
    state = a.state_dict()
    cont = np.stack([a.sample() for _ in range(5)])
    c = OrnsteinUhlenbeckNoise(2, seed=999)
    c.load_state_dict(state)
    np.testing.assert_array_equal(np.stack([c.sample() for _ in range(5)]), cont)
    assert c.std == a.std


def test_epsilon_decays_per_step_with_matlab_semantics():
    import gymnasium as gym

    from agents.config import DQNConfig
    from agents.dqn import DQN

    agent = DQN(gym.spaces.Box(-1.0, 1.0, (2,), np.float32), gym.spaces.Discrete(3, start=-1), DQNConfig(), seed=0)
    explorer = agent.make_explorer(0)
    obs = np.zeros(2, np.float32)
    seen = {explorer.act(obs) for _ in range(10)}
    assert explorer.epsilon == pytest.approx(0.995**10, rel=1e-12)
    assert seen <= {-1, 0, 1}
    explorer.reset()  # epsilon is not reset per episode
    assert explorer.epsilon == pytest.approx(0.995**10, rel=1e-12)
    explorer.epsilon = 0.0101
    explorer.act(obs)
    explorer.act(obs)
    assert explorer.epsilon == 0.01  # floored, then no further decay

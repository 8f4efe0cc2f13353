"""The fast DDPG/DQN updates (agents.fused) against a plain reference written from the equations.

The reference below uses the modules' own forwards, ``backward()``, explicit L2 on weights, explicit
per-parameter clipping and a hand-written Adam (PyTorch/MATLAB defaults), on deep copies of the agent's
initial networks; after 50 updates on the same batches every parameter (online and target) must agree.
"""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.base import Batch
from agents.config import DDPGConfig, DQNConfig
from agents.ddpg import DDPG
from agents.dqn import DQN

OBS = gym.spaces.Box(-1.0, 1.0, (25,), np.float32)
BOX = gym.spaces.Box(np.array([-40.0, -20.0, -5.0, -1.0], np.float32), np.array([40.0, 20.0, 5.0, 1.0], np.float32))
MASTER = gym.spaces.Discrete(3, start=-1)
N_UPDATES, K, ATOL = 50, 64, 1e-6


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class RefAdam:
    """Adam from its equations: m, v moving averages, bias correction, theta -= lr m_hat / (sqrt(v_hat) + eps)."""

    def __init__(self, params, lr, betas=(0.9, 0.999), eps=1e-8):
        self.params, self.lr, (self.b1, self.b2), self.eps = list(params), lr, betas, eps
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.t = 0

    @torch.no_grad()
    def step(self):
        self.t += 1
        for p, m, v in zip(self.params, self.m, self.v):
            g = p.grad
            m.mul_(self.b1).add_((1 - self.b1) * g)
            v.mul_(self.b2).add_((1 - self.b2) * g * g)
            m_hat = m / (1 - self.b1 ** self.t)
            v_hat = v / (1 - self.b2 ** self.t)
            p.sub_(self.lr * m_hat / (v_hat.sqrt() + self.eps))


@torch.no_grad()
def ref_regularise_and_clip(module, l2, threshold):
    """MATLAB: g += l2 * w for weights (not biases), then each parameter's gradient to norm <= threshold."""
    for name, p in module.named_parameters():
        if not name.endswith("bias"):
            p.grad += l2 * p
        norm = torch.sqrt((p.grad ** 2).sum())
        if norm > threshold:
            p.grad *= threshold / norm


@torch.no_grad()
def ref_soft_update(target, online, tau):
    for tp, p in zip(target.parameters(), online.parameters()):
        tp.copy_(tau * p + (1 - tau) * tp)


class RefDDPG:
    def __init__(self, agent: DDPG):
        self.c = agent.config
        self.actor, self.critic = copy.deepcopy(agent.actor), copy.deepcopy(agent.critic)
        self.actor_t, self.critic_t = copy.deepcopy(agent.actor_target), copy.deepcopy(agent.critic_target)
        self.actor_opt = RefAdam(self.actor.parameters(), self.c.actor_lr)
        self.critic_opt = RefAdam(self.critic.parameters(), self.c.critic_lr)

    def update(self, b: Batch):
        c = self.c
        with torch.no_grad():  # eq. 3
            y = b.rewards + c.gamma * (1 - b.terminated) * self.critic_t(b.next_obs, self.actor_t(b.next_obs))
        for p in self.critic.parameters():
            p.grad = None
        critic_loss = ((y - self.critic(b.obs, b.actions)) ** 2).sum() / len(y)  # eq. 2
        critic_loss.backward()
        ref_regularise_and_clip(self.critic, c.l2, c.grad_threshold)
        self.critic_opt.step()
        for p in self.actor.parameters():
            p.grad = None
        actor_loss = -self.critic(b.obs, self.actor(b.obs)).sum() / len(y)  # eq. 4, on the updated critic
        actor_loss.backward(inputs=list(self.actor.parameters()))
        ref_regularise_and_clip(self.actor, c.l2, c.grad_threshold)
        self.actor_opt.step()
        ref_soft_update(self.critic_t, self.critic, c.tau)
        ref_soft_update(self.actor_t, self.actor, c.tau)
        return critic_loss.item(), actor_loss.item()


class RefDQN:
    def __init__(self, agent: DQN):
        self.c, self.start = agent.config, agent.start
        self.q, self.q_t = copy.deepcopy(agent.qnet), copy.deepcopy(agent.qnet_target)
        self.opt = RefAdam(self.q.parameters(), self.c.lr)

    def update(self, b: Batch):
        c = self.c
        idx = b.actions.long() - self.start
        with torch.no_grad():
            q_t_next = self.q_t(b.next_obs)
            if c.double:
                q_next = q_t_next[torch.arange(len(idx)), self.q(b.next_obs).argmax(1)]
            else:
                q_next = q_t_next.max(1).values
            y = b.rewards + c.gamma * (1 - b.terminated) * q_next
        for p in self.q.parameters():
            p.grad = None
        loss = ((y - self.q(b.obs)[torch.arange(len(idx)), idx]) ** 2).sum() / len(y)
        loss.backward()
        ref_regularise_and_clip(self.q, c.l2, c.grad_threshold)
        self.opt.step()
        ref_soft_update(self.q_t, self.q, c.tau)
        return loss.item()


def _batches(n, discrete, seed=0):
    g = torch.Generator().manual_seed(seed)
    for _ in range(n):
        if discrete:
            actions = torch.randint(-1, 2, (K,), generator=g)
        else:
            actions = (torch.rand(K, 4, generator=g) * 2 - 1) * torch.from_numpy(BOX.high)
        # Large rewards so the clipping binds on some parameters and not on others.
        yield Batch(torch.rand(K, 25, generator=g) * 2 - 1, actions, torch.randn(K, generator=g) * 5,
                    torch.rand(K, 25, generator=g) * 2 - 1, (torch.rand(K, generator=g) < 0.1).float())


def _assert_modules_close(a, b):
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=ATOL, msg=lambda m, n=name: f"{n}: {m}")


def test_ddpg_update_matches_reference():
    agent = DDPG(OBS, BOX, DDPGConfig(), seed=3)
    ref = RefDDPG(agent)
    clipped = 0
    for b in _batches(N_UPDATES, discrete=False):
        out = agent.update(b)
        critic_loss, actor_loss = ref.update(b)
        assert out["critic_loss"] == pytest.approx(critic_loss, rel=1e-5)
        assert out["actor_loss"] == pytest.approx(actor_loss, rel=1e-5, abs=1e-6)
        clipped += sum(bool(torch.linalg.vector_norm(p.grad) >= 1 - 1e-6) for p in ref.critic.parameters())
    assert clipped > 0  # the clipping path was exercised
    for mine, theirs in ((agent.actor, ref.actor), (agent.critic, ref.critic),
                         (agent.actor_target, ref.actor_t), (agent.critic_target, ref.critic_t)):
        _assert_modules_close(mine, theirs)
    assert agent.n_updates == N_UPDATES
    assert all(p.grad is None for p in agent.actor.parameters())


@pytest.mark.parametrize("double", [True, False])
def test_dqn_update_matches_reference(double):
    agent = DQN(OBS, MASTER, DQNConfig(double=double), seed=4)
    ref = RefDQN(agent)
    for b in _batches(N_UPDATES, discrete=True, seed=1):
        assert agent.update(b)["q_loss"] == pytest.approx(ref.update(b), rel=1e-5)
    _assert_modules_close(agent.qnet, ref.q)
    _assert_modules_close(agent.qnet_target, ref.q_t)


def test_optimiser_state_is_a_torch_adam_state():
    """The checkpoint layout is torch.optim.Adam's: a plain Adam resumes from it to the same step."""
    agent = DDPG(OBS, BOX, DDPGConfig(), seed=5)
    batches = list(_batches(6, discrete=False, seed=2))
    for b in batches[:5]:
        agent.update(b)
    sd = agent.critic_opt.state_dict()
    assert sorted(sd["state"]) == list(range(len(list(agent.critic.parameters()))))
    assert all(set(s) == {"step", "exp_avg", "exp_avg_sq"} and float(s["step"]) == 5 for s in sd["state"].values())
    critic = copy.deepcopy(agent.critic)
    plain = torch.optim.Adam(critic.parameters(), lr=agent.config.critic_lr)
    plain.load_state_dict(copy.deepcopy(sd))
    # One plain critic step on the same gradients as the fast path's next critic step.
    b = batches[5]
    with torch.no_grad():
        y = agent.critic_targets(b)
    loss = torch.mean((y - critic(b.obs, b.actions)) ** 2)
    loss.backward()
    ref_regularise_and_clip(critic, agent.config.l2, agent.config.grad_threshold)
    plain.step()
    agent.update(b)
    _assert_modules_close(agent.critic, critic)


def test_load_state_dict_keeps_fast_path_bound():
    a, b = DDPG(OBS, BOX, DDPGConfig(), seed=6), DDPG(OBS, BOX, DDPGConfig(), seed=7)
    batches = list(_batches(8, discrete=False, seed=3))
    for x in batches[:4]:
        a.update(x)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    for x in batches[4:]:
        assert a.update(x) == b.update(x)
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for p, q in zip(getattr(a, name).parameters(), getattr(b, name).parameters()):
            torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_dqn_rejects_actions_outside_the_space():
    agent = DQN(OBS, MASTER, DQNConfig(), seed=0)
    b = next(_batches(1, discrete=True))
    with pytest.raises(ValueError, match="outside"):
        agent.update(b._replace(actions=b.actions + 3))

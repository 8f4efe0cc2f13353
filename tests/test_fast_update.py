"""The fast DDPG/DQN updates (agents.fused, agents.manual_grad) against plain references.

Two references, both on deep copies of the agent's initial networks and fed the same batches:

* written from the equations: the modules' own forwards, ``backward()``, explicit L2 on weights,
  explicit per-parameter clipping and a hand-written Adam (PyTorch/MATLAB defaults); after 50 updates
  every parameter (online and target) must agree;
* plain autograd with ``torch.optim.Adam`` itself: after every one of a few updates the hand-written
  gradients (after L2 and clipping) must equal autograd's, and the parameters, the optimiser moments and
  the targets must agree, with and without the input normalisation (A14) and the critic warm-up (A16).
"""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.base import Batch
from agents.clipping import clip_grad_per_parameter_, clip_grads_where_needed_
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


# ---- the hand-written gradients against plain autograd + torch.optim.Adam ------------------------------
RTOL, ATOL_AG, N_AG = 1e-5, 1e-6, 5


def _close(a, b, what):
    torch.testing.assert_close(a, b, rtol=RTOL, atol=ATOL_AG, msg=lambda m: f"{what}: {m}")


class AutogradDDPG:
    """The DDPG update as plain PyTorch: module forwards, ``backward()``, L2 on weights, per-parameter clip,
    ``torch.optim.Adam``, per-parameter soft update."""

    def __init__(self, agent: DDPG):
        self.c = agent.config
        self.actor, self.critic = copy.deepcopy(agent.actor), copy.deepcopy(agent.critic)
        self.actor_t, self.critic_t = copy.deepcopy(agent.actor_target), copy.deepcopy(agent.critic_target)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.c.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.c.critic_lr)
        self.n = 0
        self.bc_data = agent.bc_data  # TD3+BC (A17): the same expert samples, drawn from a copy of the agent's rng
        self.bc_gen = torch.Generator().set_state(agent._bc_gen.get_state())

    def update(self, b: Batch):
        c = self.c
        with torch.no_grad():
            y = b.rewards + c.gamma * (1 - b.terminated) * self.critic_t(b.next_obs, self.actor_t(b.next_obs))
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss = torch.nn.functional.mse_loss(self.critic(b.obs, b.actions), y)
        critic_loss.backward()
        ref_regularise_and_clip(self.critic, c.l2, c.grad_threshold)
        self.critic_opt.step()
        self.actor_opt.zero_grad(set_to_none=True)
        stepped = self.n >= c.actor_warmup_updates
        q_pi = self.critic(b.obs, self.actor(b.obs))
        actor_loss = -q_pi.mean()
        if stepped and c.bc_alpha > 0 and self.bc_data is not None:
            obs_d, y_d = self.bc_data
            idx = torch.randint(0, len(obs_d), (c.batch_size,), generator=self.bc_gen)
            pred = (self.actor(obs_d[idx]) - self.actor.action_bias) / self.actor.action_scale
            actor_loss = (-(c.bc_alpha / q_pi.detach().abs().mean().clamp_min(1e-6)) * q_pi.mean()
                          + torch.mean(torch.sum((pred - y_d[idx]) ** 2, dim=1)))
        if stepped:
            actor_loss.backward(inputs=list(self.actor.parameters()))
            ref_regularise_and_clip(self.actor, c.l2, c.grad_threshold)
            self.actor_opt.step()
        ref_soft_update(self.critic_t, self.critic, c.tau)
        ref_soft_update(self.actor_t, self.actor, c.tau)
        self.n += 1
        return critic_loss.item(), actor_loss.item(), stepped


def _assert_adam_close(fast: torch.optim.Adam, plain: torch.optim.Adam, what: str):
    fs, ps = fast.state_dict()["state"], plain.state_dict()["state"]
    assert sorted(fs) == sorted(ps)
    for i in ps:
        assert float(fs[i]["step"]) == float(ps[i]["step"])
        _close(fs[i]["exp_avg"], ps[i]["exp_avg"], f"{what}[{i}].exp_avg")
        _close(fs[i]["exp_avg_sq"], ps[i]["exp_avg_sq"], f"{what}[{i}].exp_avg_sq")


def _assert_close_modules(a, b, what):
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=True):
        _close(p, q, f"{what}.{name}")


@pytest.mark.parametrize("obs_norm", ["none", "indicators"])
@pytest.mark.parametrize("warmup", [0, 2])
def test_ddpg_manual_gradients_match_autograd(obs_norm, warmup):
    g = torch.Generator().manual_seed(9)
    norm = (torch.randn(25, generator=g).numpy() * 0.3, (torch.rand(25, generator=g) * 2 + 0.2).numpy())
    agent = DDPG(OBS, BOX, DDPGConfig(obs_norm=obs_norm, actor_warmup_updates=warmup), seed=8,
                 obs_norm=norm if obs_norm != "none" else None)
    assert agent.actor.normalises_obs == (obs_norm != "none")
    ref = AutogradDDPG(agent)
    for b in _batches(N_AG, discrete=False, seed=4):
        out = agent.update(b)
        critic_loss, actor_loss, stepped = ref.update(b)
        assert out["critic_loss"] == pytest.approx(critic_loss, rel=RTOL)
        assert out["actor_loss"] == pytest.approx(actor_loss, rel=RTOL, abs=ATOL_AG)
        # The gradients actually applied (L2 added, clipped): the fast path's buffers against .grad.
        for view, p in zip(agent._critic_grads.views, ref.critic.parameters(), strict=True):
            _close(view, p.grad, "critic grad")
        if stepped:
            for view, p in zip(agent._actor_grads.views, ref.actor.parameters(), strict=True):
                _close(view, p.grad, "actor grad")
        for mine, theirs, what in ((agent.actor, ref.actor, "actor"), (agent.critic, ref.critic, "critic"),
                                   (agent.actor_target, ref.actor_t, "actor_target"),
                                   (agent.critic_target, ref.critic_t, "critic_target")):
            _assert_close_modules(mine, theirs, what)
        _assert_adam_close(agent.critic_opt, ref.critic_opt, "critic_opt")
        if stepped:
            _assert_adam_close(agent.actor_opt, ref.actor_opt, "actor_opt")
    assert ref.n == N_AG and agent.n_updates == N_AG
    assert all(p.grad is None for net in (agent.actor, agent.critic) for p in net.parameters())


def test_ddpg_bc_alpha_path_matches_autograd():
    """The TD3+BC actor loss (A17) keeps autograd for the actor; the critic step is the hand-written one."""
    agent = DDPG(OBS, BOX, DDPGConfig(bc_alpha=2.5), seed=11)
    g = torch.Generator().manual_seed(3)
    agent.set_bc_data((torch.rand(200, 25, generator=g) * 2 - 1).numpy(),
                      ((torch.rand(200, 4, generator=g) * 2 - 1) * torch.from_numpy(BOX.high)).numpy())
    ref = AutogradDDPG(agent)
    for b in _batches(N_AG, discrete=False, seed=5):
        out = agent.update(b)
        _, actor_loss, _ = ref.update(b)
        assert out["actor_loss"] == pytest.approx(actor_loss, rel=RTOL, abs=ATOL_AG)
    for mine, theirs, what in ((agent.actor, ref.actor, "actor"), (agent.critic, ref.critic, "critic")):
        _assert_close_modules(mine, theirs, what)
    _assert_adam_close(agent.actor_opt, ref.actor_opt, "actor_opt")


def test_ddpg_manual_gradients_match_autograd_with_unequal_bounds():
    """The actor-to-critic action map (gain, offset) and its gradient are general: bounds that differ
    between actor and critic (never so in the project) still give autograd's gradients."""
    agent = DDPG(OBS, BOX, DDPGConfig(), seed=10)
    with torch.no_grad():
        for net in (agent.critic, agent.critic_target):
            net.action_scale.mul_(torch.tensor([0.5, 2.0, 1.5, 0.8]))
            net.action_bias.add_(torch.tensor([1.0, -2.0, 0.5, 0.0]))
    agent.load_state_dict(copy.deepcopy(agent.state_dict()))  # re-reads the buffers
    ref = AutogradDDPG(agent)
    for b in _batches(3, discrete=False, seed=6):
        agent.update(b)
        ref.update(b)
        for view, p in zip(agent._actor_grads.views, ref.actor.parameters(), strict=True):
            _close(view, p.grad, "actor grad")
    _assert_close_modules(agent.actor, ref.actor, "actor")


class AutogradDQN:
    def __init__(self, agent: DQN):
        self.c, self.start = agent.config, agent.start
        self.q, self.q_t = copy.deepcopy(agent.qnet), copy.deepcopy(agent.qnet_target)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=self.c.lr)

    def update(self, b: Batch):
        c = self.c
        idx = b.actions.long() - self.start
        with torch.no_grad():
            q_t_next = self.q_t(b.next_obs)
            q_next = (q_t_next.gather(1, self.q(b.next_obs).argmax(1, keepdim=True)).squeeze(1) if c.double
                      else q_t_next.max(1).values)
            y = b.rewards + c.gamma * (1 - b.terminated) * q_next
        self.opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(self.q(b.obs).gather(1, idx.unsqueeze(1)).squeeze(1), y)
        loss.backward()
        ref_regularise_and_clip(self.q, c.l2, c.grad_threshold)
        self.opt.step()
        ref_soft_update(self.q_t, self.q, c.tau)
        return loss.item()


@pytest.mark.parametrize("double", [True, False])
def test_dqn_manual_gradients_match_autograd(double):
    agent = DQN(OBS, MASTER, DQNConfig(double=double), seed=12)
    ref = AutogradDQN(agent)
    for b in _batches(N_AG, discrete=True, seed=7):
        assert agent.update(b)["q_loss"] == pytest.approx(ref.update(b), rel=RTOL)
        for view, p in zip(agent._grads.views, ref.q.parameters(), strict=True):
            _close(view, p.grad, "q grad")
        _assert_close_modules(agent.qnet, ref.q, "qnet")
        _assert_close_modules(agent.qnet_target, ref.q_t, "qnet_target")
        _assert_adam_close(agent.opt, ref.opt, "opt")


def test_clip_where_needed_is_per_parameter_l2norm():
    g = torch.Generator().manual_seed(0)
    grads = [torch.randn(30, 7, generator=g) * 3, torch.randn(5, generator=g) * 0.01, torch.full((4,), float("nan")),
             torch.tensor([0.6, 0.8])]  # norms ~ 40, ~0.02, NaN, exactly 1
    params = [torch.nn.Parameter(torch.zeros_like(t)) for t in grads]
    for p, t in zip(params, grads):
        p.grad = t.clone()
    mine = [t.clone() for t in grads]
    n_mine = clip_grads_where_needed_(mine, 1.0)
    n_ref = clip_grad_per_parameter_(params, 1.0)
    torch.testing.assert_close(n_mine, n_ref, equal_nan=True)
    for a, p in zip(mine, params):
        torch.testing.assert_close(a, p.grad, rtol=1e-6, atol=0, equal_nan=True)
    assert torch.linalg.vector_norm(mine[0]) == pytest.approx(1.0, rel=1e-6)
    assert torch.equal(mine[1], grads[1]) and torch.equal(mine[3], grads[3])

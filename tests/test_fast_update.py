"""The fast DDPG/DQN updates (agents.fused, agents.manual_grad) against the package's reference update.

The reference (:mod:`agents.reference_update`, ``update = "reference"``) is plain autograd with
``torch.optim.Adam``. Two agents built from the same seed, one per mode, are fed the same batches: after
every one of a few updates the fast path's hand-written gradients (after L2 and clipping) must equal the
reference's ``.grad``, and the parameters, the optimiser moments and the targets must agree, with and without
the input normalisation (A14), the critic warm-up (A16), TD3+BC (A17) and the reward scale (A24); after 50
updates every parameter must still agree. ``torch.optim.Adam`` itself is checked against Adam written from
its equations, so the chain fast == reference == equations holds.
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
from agents.reference_update import gradient_step
from agents.run_config import ConfigError, config_to_toml, make_config

OBS = gym.spaces.Box(-1.0, 1.0, (25,), np.float32)
BOX = gym.spaces.Box(np.array([-40.0, -20.0, -5.0, -1.0], np.float32), np.array([40.0, 20.0, 5.0, 1.0], np.float32))
MASTER = gym.spaces.Discrete(3, start=-1)
K = 64
N_UPDATES, ATOL_PARAMS = 50, 1e-6  # parameters (absolute tolerance) after many updates
N_STEP, RTOL, ATOL = 5, 1e-5, 1e-6  # losses, gradients and moments after every update


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _pair(cls, space, config, seed, **kwargs):
    """(fast, reference) agents of the same seed, hence the same initial networks."""
    fast = cls(OBS, space, config, seed=seed, **kwargs)
    ref = cls(OBS, space, config.model_copy(update={"update": "reference"}), seed=seed, **kwargs)
    for (name, p), q in zip(fast.state_dict().items(), ref.state_dict().values()):
        if isinstance(p, dict) and name not in ("actor_opt", "critic_opt", "opt"):
            assert all(torch.equal(p[k], q[k]) for k in p)
    return fast, ref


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


def _close(a, b, what, atol=ATOL, rtol=RTOL):
    torch.testing.assert_close(a, b, rtol=rtol, atol=atol, msg=lambda m: f"{what}: {m}")


def _assert_modules_close(a, b, what="module"):
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=True):
        _close(p, q, f"{what}.{name}")


def _assert_adam_close(fast: torch.optim.Adam, plain: torch.optim.Adam, what: str):
    fs, ps = fast.state_dict()["state"], plain.state_dict()["state"]
    assert sorted(fs) == sorted(ps)
    for i in ps:
        assert float(fs[i]["step"]) == float(ps[i]["step"])
        _close(fs[i]["exp_avg"], ps[i]["exp_avg"], f"{what}[{i}].exp_avg")
        _close(fs[i]["exp_avg_sq"], ps[i]["exp_avg_sq"], f"{what}[{i}].exp_avg_sq")


DDPG_NETS = ("actor", "critic", "actor_target", "critic_target")


class RefDDPG:
    """The package reference on copies of ``agent``'s networks and optimiser state, for a test that keeps
    its fast agent (tests/test_obsnorm.py): ``update`` returns (critic loss, actor loss)."""

    def __init__(self, agent: DDPG):
        self.agent = DDPG(agent.obs_space, agent.action_space, agent.config.model_copy(update={"update": "reference"}),
                          agent.seed)
        self.agent.load_state_dict(copy.deepcopy(agent.state_dict()))  # also the input normalisation (A14)
        a = self.agent
        self.actor, self.critic, self.actor_t, self.critic_t = a.actor, a.critic, a.actor_target, a.critic_target

    def update(self, b: Batch) -> tuple[float, float]:
        out = self.agent.update(b)
        return out["critic_loss"], out["actor_loss"]


# ---- DDPG -----------------------------------------------------------------------------------------------
def test_ddpg_fast_equals_reference_over_many_updates():
    fast, ref = _pair(DDPG, BOX, DDPGConfig(), seed=3)
    clipped = 0
    for b in _batches(N_UPDATES, discrete=False):
        out, want = fast.update(b), ref.update(b)
        assert out.keys() == want.keys()
        for key in out:
            assert out[key] == pytest.approx(want[key], rel=RTOL, abs=ATOL), key
        clipped += sum(bool(torch.linalg.vector_norm(p.grad) >= 1 - 1e-6) for p in ref.critic.parameters())
    assert clipped > 0  # the clipping path was exercised
    for name in DDPG_NETS:
        _assert_modules_close(getattr(fast, name), getattr(ref, name), name)
    assert fast.n_updates == ref.n_updates == N_UPDATES
    assert all(p.grad is None for net in (fast.actor, fast.critic) for p in net.parameters())


@pytest.mark.parametrize("obs_norm", ["none", "indicators"])
@pytest.mark.parametrize("warmup", [0, 2])
def test_ddpg_fast_gradients_equal_reference(obs_norm, warmup):
    g = torch.Generator().manual_seed(9)
    norm = (torch.randn(25, generator=g).numpy() * 0.3, (torch.rand(25, generator=g) * 2 + 0.2).numpy())
    fast, ref = _pair(DDPG, BOX, DDPGConfig(obs_norm=obs_norm, actor_warmup_updates=warmup), seed=8,
                      obs_norm=norm if obs_norm != "none" else None)
    assert fast.actor.normalises_obs == (obs_norm != "none")
    for i, b in enumerate(_batches(N_STEP, discrete=False, seed=4)):
        out, want = fast.update(b), ref.update(b)
        assert out["critic_loss"] == pytest.approx(want["critic_loss"], rel=RTOL)
        assert out["actor_loss"] == pytest.approx(want["actor_loss"], rel=RTOL, abs=ATOL)
        # The gradients actually applied (L2 added, clipped): the fast path's buffers against .grad.
        for view, p in zip(fast._critic_grads.views, ref.critic.parameters(), strict=True):
            _close(view, p.grad, "critic grad")
        stepped = i >= warmup
        assert all((p.grad is not None) == stepped for p in ref.actor.parameters())
        if stepped:
            for view, p in zip(fast._actor_grads.views, ref.actor.parameters(), strict=True):
                _close(view, p.grad, "actor grad")
            _assert_adam_close(fast.actor_opt, ref.actor_opt, "actor_opt")
        for name in DDPG_NETS:
            _assert_modules_close(getattr(fast, name), getattr(ref, name), name)
        _assert_adam_close(fast.critic_opt, ref.critic_opt, "critic_opt")


def test_ddpg_bc_alpha_path_equals_reference():
    """The TD3+BC actor loss (A17): both paths draw the same expert samples from the agent's generator."""
    fast, ref = _pair(DDPG, BOX, DDPGConfig(bc_alpha=2.5), seed=11)
    g = torch.Generator().manual_seed(3)
    obs_d = (torch.rand(200, 25, generator=g) * 2 - 1).numpy()
    act_d = ((torch.rand(200, 4, generator=g) * 2 - 1) * torch.from_numpy(BOX.high)).numpy()
    for agent in (fast, ref):
        agent.set_bc_data(obs_d, act_d)
    for b in _batches(N_STEP, discrete=False, seed=5):
        assert fast.update(b)["actor_loss"] == pytest.approx(ref.update(b)["actor_loss"], rel=RTOL, abs=ATOL)
    for name in ("actor", "critic"):
        _assert_modules_close(getattr(fast, name), getattr(ref, name), name)
    _assert_adam_close(fast.actor_opt, ref.actor_opt, "actor_opt")


def test_ddpg_reward_scale_equals_reference():
    fast, ref = _pair(DDPG, BOX, DDPGConfig(reward_scale=0.1), seed=13)
    for b in _batches(N_STEP, discrete=False, seed=8):
        assert fast.update(b)["critic_loss"] == pytest.approx(ref.update(b)["critic_loss"], rel=RTOL)
    for name in DDPG_NETS:
        _assert_modules_close(getattr(fast, name), getattr(ref, name), name)


def test_ddpg_fast_gradients_equal_reference_with_unequal_bounds():
    """The actor-to-critic action map (gain, offset) and its gradient are general: bounds that differ
    between actor and critic (never so in the project) still give the reference's gradients."""
    fast, ref = _pair(DDPG, BOX, DDPGConfig(), seed=10)
    for agent in (fast, ref):
        with torch.no_grad():
            for net in (agent.critic, agent.critic_target):
                net.action_scale.mul_(torch.tensor([0.5, 2.0, 1.5, 0.8]))
                net.action_bias.add_(torch.tensor([1.0, -2.0, 0.5, 0.0]))
        agent.load_state_dict(copy.deepcopy(agent.state_dict()))  # re-reads the buffers
    for b in _batches(3, discrete=False, seed=6):
        fast.update(b)
        ref.update(b)
        for view, p in zip(fast._actor_grads.views, ref.actor.parameters(), strict=True):
            _close(view, p.grad, "actor grad")
    _assert_modules_close(fast.actor, ref.actor, "actor")


def test_update_modes_share_the_checkpoint_layout():
    """A reference-mode agent's state loads into a fast one (and back) and both continue alike."""
    fast, ref = _pair(DDPG, BOX, DDPGConfig(), seed=14)
    batches = list(_batches(6, discrete=False, seed=9))
    for b in batches[:3]:
        ref.update(b)
    fast.load_state_dict(copy.deepcopy(ref.state_dict()))
    again = DDPG(OBS, BOX, ref.config, seed=99)
    again.load_state_dict(copy.deepcopy(ref.state_dict()))
    for b in batches[3:]:
        fast.update(b)
        ref.update(b)
        again.update(b)
    for name in DDPG_NETS:
        _assert_modules_close(getattr(fast, name), getattr(ref, name), name)
        for p, q in zip(getattr(again, name).parameters(), getattr(ref, name).parameters()):
            assert torch.equal(p, q)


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
    gradient_step(critic, plain, torch.mean((y - critic(b.obs, b.actions)) ** 2), agent.config.l2,
                  agent.config.grad_threshold)
    agent.update(b)
    _assert_modules_close(agent.critic, critic, "critic")


def test_load_state_dict_keeps_fast_path_bound():
    a, b = DDPG(OBS, BOX, DDPGConfig(), seed=6), DDPG(OBS, BOX, DDPGConfig(), seed=7)
    batches = list(_batches(8, discrete=False, seed=3))
    for x in batches[:4]:
        a.update(x)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    for x in batches[4:]:
        assert a.update(x) == b.update(x)
    for name in DDPG_NETS:
        for p, q in zip(getattr(a, name).parameters(), getattr(b, name).parameters()):
            torch.testing.assert_close(p, q, rtol=0, atol=0)


# ---- DQN / DDQN -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("double", [True, False])
def test_dqn_fast_equals_reference(double):
    fast, ref = _pair(DQN, MASTER, DQNConfig(double=double), seed=12)
    for i, b in enumerate(_batches(N_UPDATES, discrete=True, seed=7)):
        out, want = fast.update(b), ref.update(b)
        assert out["q_loss"] == pytest.approx(want["q_loss"], rel=RTOL)
        assert out["q_mean"] == pytest.approx(want["q_mean"], rel=RTOL, abs=ATOL)
        if i < N_STEP:
            for view, p in zip(fast._grads.views, ref.qnet.parameters(), strict=True):
                _close(view, p.grad, "q grad")
            _assert_modules_close(fast.qnet, ref.qnet, "qnet")
            _assert_modules_close(fast.qnet_target, ref.qnet_target, "qnet_target")
            _assert_adam_close(fast.opt, ref.opt, "opt")
    _assert_modules_close(fast.qnet, ref.qnet, "qnet")
    _assert_modules_close(fast.qnet_target, ref.qnet_target, "qnet_target")


@pytest.mark.parametrize("update", ["fast", "reference"])
def test_dqn_rejects_actions_outside_the_space(update):
    agent = DQN(OBS, MASTER, DQNConfig(update=update), seed=0)
    b = next(_batches(1, discrete=True))
    with pytest.raises(ValueError, match="outside"):
        agent.update(b._replace(actions=b.actions + 3))


# ---- the option itself ------------------------------------------------------------------------------------
class _DDPGWithNewTerm(DDPGConfig):
    entropy_bonus: float = 0.0  # a loss term written in the reference only


class _DQNWithNewTerm(DQNConfig):
    cql_alpha: float = 0.0


@pytest.mark.parametrize(("cls", "space", "config_cls", "field", "section"),
                         [(DDPG, BOX, _DDPGWithNewTerm, "entropy_bonus", "ddpg"),
                          (DQN, MASTER, _DQNWithNewTerm, "cql_alpha", "dqn")])
def test_fast_path_refuses_a_field_it_does_not_implement(cls, space, config_cls, field, section):
    cls(OBS, space, config_cls(), seed=0)  # off (default): accepted
    with pytest.raises(ValueError, match=rf"fast .* does not implement {section}\.{field} = 0\.5.*"
                                         rf"{section}\.update = \"reference\""):
        cls(OBS, space, config_cls(**{field: 0.5}), seed=0)
    cls(OBS, space, config_cls(**{field: 0.5, "update": "reference"}), seed=0)


def test_update_option_in_the_run_config():
    cfg = make_config(overrides={"policy": "approach", "ddpg": {"update": "reference"}})
    assert cfg.ddpg.update == "reference" and 'update = "reference"' in config_to_toml(cfg)
    # The default is not written: configs and hashes from before the option stay equal.
    assert "update" not in DDPGConfig().model_dump() and "update" not in DQNConfig().model_dump(mode="json")
    with pytest.raises(ConfigError, match=r"invalid value 'slow' for 'dqn.update'"):
        make_config(overrides={"policy": "master", "dqn": {"update": "slow"}})


# ---- building blocks --------------------------------------------------------------------------------------
def test_torch_adam_is_adam_from_its_equations():
    """m, v moving averages, bias correction, theta -= lr m_hat / (sqrt(v_hat) + eps) (PyTorch/MATLAB defaults)."""
    g = torch.Generator().manual_seed(1)
    p = torch.nn.Parameter(torch.randn(40, generator=g))
    theta, m, v = p.detach().clone(), torch.zeros(40), torch.zeros(40)
    opt, lr, b1, b2, eps = torch.optim.Adam([p], lr=1e-3), 1e-3, 0.9, 0.999, 1e-8
    for t in range(1, 21):
        grad = torch.randn(40, generator=g) * 3
        p.grad = grad.clone()
        opt.step()
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad * grad
        theta = theta - lr * (m / (1 - b1 ** t)) / ((v / (1 - b2 ** t)).sqrt() + eps)
    torch.testing.assert_close(p.detach(), theta, rtol=0, atol=1e-6)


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


@pytest.mark.parametrize("obs_norm", [False, True])
def test_acting_reads_the_module_forward_bit_for_bit_after_updates_and_loads(obs_norm):
    """``predict`` (the online actor) and the target actor's policy act through the update's functional parts;
    they must give the modules' own forward to the bit, on one observation and a batch, after updates (the
    parts are the parameters themselves, not copies) and after a load; the DQN's greedy action likewise."""
    norm = (np.full(25, 0.1, np.float32), np.full(25, 2.0, np.float32)) if obs_norm else None
    config = DDPGConfig(obs_norm="indicators" if obs_norm else "none")
    agent, other = (DDPG(OBS, BOX, config, seed=s, obs_norm=norm) for s in (3, 4))
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 25)).astype(np.float32)

    def module_act(actor, x):
        with torch.no_grad():
            return np.clip(actor(torch.from_numpy(x)).numpy(), BOX.low, BOX.high).astype(np.float32)

    for x in _batches(3, discrete=False, seed=1):
        agent.update(x)
    other.load_state_dict(copy.deepcopy(agent.state_dict()))
    for a in (agent, other):
        for policy, actor in ((a, a.actor), (a.target_policy(), a.actor_target)):
            assert policy.predict(obs).tobytes() == module_act(actor, obs).tobytes()
            assert policy.predict(obs[5]).tobytes() == module_act(actor, obs[5:6])[0].tobytes()
    dqn = DQN(OBS, MASTER, DQNConfig(), seed=2)
    for x in _batches(3, discrete=True, seed=2):
        dqn.update(x)
    with torch.no_grad():
        greedy = dqn.qnet(torch.from_numpy(obs)).argmax(dim=1).numpy() - 1
    assert dqn.predict(obs).tolist() == greedy.tolist() and dqn.predict(obs[7]) == int(greedy[7])

"""DDPG for the operation policies (Sect. 2.1 eq. 1–4, Sect. 2.2.2, hyperparameters of Sect. 4).

* Acting (eq. 1): A = mu(S | theta_mu) + N, N an Ornstein–Uhlenbeck process (:mod:`agents.noise`),
  the sum clipped to the action bounds. The noise lives in the worker-side :class:`DDPGExplorer`.
* Critic (eq. 2–3): minimise L = 1/K sum_i (y_i - Q(S_i, A_i))^2 with
  y_i = R_i + gamma * (1 - terminated_i) * Q'(S'_i, mu'(S'_i)); a time-limit truncation is stored with
  terminated = False, so it bootstraps.
* Actor (eq. 4): ascend (1/K) sum_i grad_A Q(S_i, mu(S_i)) grad_theta mu(S_i), i.e. minimise -mean Q.
* Every update: L2 (weights only) added to the gradients, per-parameter "l2norm" clipping at the gradient
  threshold, Adam step; critic first, then actor on the updated critic, then target smoothing with tau.

The update runs that math with as few ops as eager PyTorch allows (:mod:`agents.fused`,
:mod:`agents.manual_grad`): functional forwards on the modules' own parameters that keep their
activations, then hand-written backward passes (the chain rule of eq. 2 and eq. 4 as explicit matrix
products, no autograd graph) into one preallocated gradient buffer per network (never ``.grad``), with
MATLAB's L2 folded into the weight-gradient products; per-parameter clipping that only touches the
tensors above the threshold; one ``torch._fused_adam_`` call per network on flat moment buffers that are
the state of the (still ``torch.optim.Adam``) ``actor_opt``/``critic_opt``; one ``lerp_`` per network for
the soft update (each network's parameters live in one contiguous buffer). The
critic's state path of the actor step carries no gradient (it depends on no actor parameter); the actor
gradient flows through the just-updated critic's action path and head only. Results equal the autograd
formulation to float32 rounding (``tests/test_fast_update.py``), not bit for bit: the actions enter the
critic through a cached affine map, the identity for the actor's tanh output when actor and critic share
the bounds (always so), instead of scaling to the bounds and back. The rarely used TD3+BC actor loss
(``bc_alpha``, A17) keeps ``torch.autograd.grad`` for the actor. ``torch.compile`` is not used: on these
nets it costs more than it saves.

The same update as plain autograd, the readable spec, is :func:`agents.reference_update.ddpg_update`
(``update = "reference"``). The fast update refuses a config field it does not know (:data:`FAST_PATH_FIELDS`)
with a non-default value, e.g. a new loss term written in the reference first.
"""
from __future__ import annotations

import copy
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch.nn import functional as F

from agents.base import Batch, Explorer, OffPolicyAgent
from agents.config import DDPGConfig
from agents.fused import GradStep, flatten_parameters_, is_flat_in, linear_layers, linear_stack
from agents.losses import imitation_loss
from agents.manual_grad import (FlatGrads, linear_backward, mse_loss_backward, relu_backward, stack_backward,
                                stack_forward, tanh_backward)
from agents.networks import Actor, Critic, normalise, normalise_obs, obs_norm_of, obs_to_tensor
from agents.noise import OrnsteinUhlenbeckNoise
from agents.reference_update import ddpg_update, refuse_fields_unknown_to_fast_path

#: The DDPGConfig fields the fast update implements or that do not touch the update (exploration, sizes,
#: trainer-side schedules). A field outside this set with a non-default value is refused by the fast update.
FAST_PATH_FIELDS = frozenset({
    "gamma", "tau", "critic_lr", "actor_lr", "grad_threshold", "l2", "batch_size", "buffer_size", "learning_starts",
    "ou_std", "ou_std_decay", "ou_std_min", "ou_mean_attraction", "sample_time", "hidden", "action_hidden",
    "updates_per_step", "obs_norm", "actor_warmup_updates", "bc_alpha", "reward_scale", "actor_out_init", "update",
})


def ddpg_targets(rewards: torch.Tensor, terminated: torch.Tensor, q_target_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """Critic target of eq. 3 (DDPG row): y = R + gamma * (1 - terminated) * Q'(S', mu'(S')), shapes (B,)."""
    return torch.addcmul(rewards, 1.0 - terminated, q_target_next, value=gamma)


class _ActorParts(NamedTuple):
    """The tensors of an :class:`Actor` the update reads (the modules' own parameters and buffers)."""

    layers: list  # (weight, bias, relu_after) of the body
    norm: tuple[torch.Tensor, torch.Tensor] | None  # (obs_offset, obs_scale) with obs_norm (A14)
    scale: torch.Tensor  # action_scale
    bias: torch.Tensor  # action_bias

    @classmethod
    def of(cls, actor: Actor) -> _ActorParts:
        return cls(linear_layers(actor.body), obs_norm_of(actor), actor.action_scale, actor.action_bias)


class _CriticParts(NamedTuple):
    """The tensors of a :class:`Critic` the update reads, plus its action normalisation as one affine map."""

    state: list  # (weight, bias, relu_after) of the state path
    norm: tuple[torch.Tensor, torch.Tensor] | None
    a_scale: torch.Tensor  # action_scale
    a_bias: torch.Tensor  # action_bias
    a_inv: torch.Tensor  # 1 / action_scale
    a_shift: torch.Tensor  # -action_bias / action_scale: a = A * a_inv + a_shift = (A - bias) / scale
    wa: torch.Tensor  # action path
    ba: torch.Tensor
    wo: torch.Tensor  # output layer
    bo: torch.Tensor

    @classmethod
    def of(cls, critic: Critic) -> _CriticParts:
        inv = 1.0 / critic.action_scale
        return cls(linear_layers(critic.state_path), obs_norm_of(critic), critic.action_scale, critic.action_bias,
                   inv, -critic.action_bias * inv,
                   critic.action_path.weight, critic.action_path.bias, critic.out.weight, critic.out.bias)

    def joined(self, state: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """``z = relu(state + action_path(a))`` for a normalised action ``a`` (``state`` is consumed)."""
        return torch.relu_(state.add_(F.linear(a, self.wa, self.ba)))


def _actor_to_critic(actor: _ActorParts, critic: _CriticParts) -> tuple[torch.Tensor, torch.Tensor] | None:
    """(gain, offset) with critic-normalised action = tanh output * gain + offset, or None for the identity.

    mu = tanh(u) * scale_a + bias_a and a = (mu - bias_c) / scale_c, so gain = scale_a / scale_c and
    offset = (bias_a - bias_c) / scale_c: exactly 1 and 0 (None) when, as always here, actor and critic
    use the same bounds (the env's); then the critic sees the tanh output itself, which the module forward
    reaches up to float rounding by scaling to the bounds and back.
    """
    gain, offset = actor.scale * critic.a_inv, actor.bias * critic.a_inv + critic.a_shift
    if torch.equal(actor.scale, critic.a_scale) and torch.equal(actor.bias, critic.a_bias):
        return None
    return gain, offset


_ZERO = torch.zeros(1)  # the ignored input of an addmm with beta = 0


def _f32(t: torch.Tensor) -> torch.Tensor:
    return t if t.dtype == torch.float32 else t.float()


def _check_box(space: Any, what: str) -> None:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"DDPG needs a 1-D Box {what} space, got {space!r}")


class DDPGExplorer(Explorer):
    """Worker-side actor copy plus its own OU noise; act() = clip(mu(S) + scale * N, low, high)."""

    def __init__(self, actor: Actor, noise: OrnsteinUhlenbeckNoise, low: np.ndarray, high: np.ndarray) -> None:
        self.actor = actor
        self.noise = noise
        self.low = low
        self.high = high
        self._scale = ((high - low) / 2.0).astype(np.float32)
        self._layers = linear_layers(actor.body)  # load_state_dict copies into these same tensors

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        x, single = obs_to_tensor(obs, self.actor.body[0].in_features)
        if not single:
            raise ValueError("an explorer acts on one observation at a time (it owns one noise process)")
        mu = DDPG._actor_forward(self.actor, self._layers, x)[0].numpy()  # = self.actor(x), without module calls
        # The OU std is in normalised units (tanh output in [-1, 1]), hence the half-range scaling.
        return np.clip(mu + self._scale * self.noise.sample(), self.low, self.high).astype(np.float32)

    def reset(self) -> None:
        self.noise.reset()

    def load_actor_state(self, state: dict[str, torch.Tensor]) -> None:
        self.actor.load_state_dict(state)

    def state_dict(self) -> dict[str, Any]:
        """Actor and noise state (for exact resume of a worker; not part of the base contract)."""
        return {"actor": copy.deepcopy(self.actor.state_dict()), "noise": self.noise.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.noise.load_state_dict(state["noise"])


class DDPG(OffPolicyAgent):
    """The learner of a DDPG operation policy (global obstacle avoidance, local approach or tightening)."""

    algo = "ddpg"

    def __init__(self, obs_space: gym.spaces.Box, action_space: gym.spaces.Box, config: DDPGConfig, seed: int,
                 obs_norm: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """``obs_norm = (offset, scale)``: the fixed input normalisation of ``config.obs_norm = "indicators"``
        (:func:`agents.obsnorm.policy_obs_scale`); ``None`` with that option gives the identity as a
        placeholder, for an agent whose state (and so its buffers) is loaded next. Ignored with "none"."""
        _check_box(obs_space, "observation")
        _check_box(action_space, "action")
        refuse_fields_unknown_to_fast_path(config, FAST_PATH_FIELDS, "ddpg")
        self.obs_space = obs_space
        self.action_space = action_space
        self.config = config
        self.seed = int(seed)
        self.obs_dim = int(obs_space.shape[0])
        self.act_dim = int(action_space.shape[0])
        self.low = np.asarray(action_space.low, dtype=np.float32)
        self.high = np.asarray(action_space.high, dtype=np.float32)
        with torch.random.fork_rng(devices=[]):  # seeded init without disturbing the global torch RNG
            torch.manual_seed(self.seed)
            norm: dict[str, Any] = {}
            if config.obs_norm != "none":
                offset, scale = obs_norm if obs_norm is not None else (np.zeros(self.obs_dim), np.ones(self.obs_dim))
                norm = {"obs_offset": offset, "obs_scale": scale}
            self.actor = Actor(self.obs_dim, self.act_dim, self.low, self.high, config.hidden,
                               out_init=config.actor_out_init, **norm)
            self.critic = Critic(self.obs_dim, self.act_dim, self.low, self.high, config.hidden, config.action_hidden,
                                 **norm)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)
        self.n_updates = 0
        self.bc_data: tuple[torch.Tensor, torch.Tensor] | None = None  #: (S_D, u*_D) of set_bc_data
        self._bc_gen = torch.Generator().manual_seed(self.seed + 11)
        self._build_fast_path()

    def set_bc_data(self, obs: np.ndarray, targets: np.ndarray) -> None:
        """Expert states and actions for the ``bc_alpha`` term of the actor loss (A17); not checkpointed
        (an imitation run's trainer sets them again on resume from the cached dataset D)."""
        obs_t = torch.as_tensor(np.asarray(obs, np.float32))
        y = (torch.as_tensor(np.asarray(targets, np.float32)) - self.actor.action_bias) / self.actor.action_scale
        if obs_t.ndim != 2 or obs_t.shape[1] != self.obs_dim or y.shape != (len(obs_t), self.act_dim) or len(obs_t) == 0:
            raise ValueError(f"bc data must be (N, {self.obs_dim}) states and (N, {self.act_dim}) actions, "
                             f"got {tuple(obs_t.shape)} and {tuple(y.shape)}")
        self.bc_data = (obs_t, y.clamp(-1.0, 1.0))

    def bc_sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """n expert (state, normalised action) pairs of ``bc_data``, drawn with replacement from the agent's
        own generator (both update paths draw the same samples)."""
        obs, y = self.bc_data
        idx = torch.randint(0, len(obs), (n,), generator=self._bc_gen)
        return obs[idx], y[idx]

    def _build_fast_path(self) -> None:
        """Flat parameter buffers, functional layer lists and fused optimiser steps (see the module doc)."""
        c = self.config
        # One buffer per network (not one for actor + critic: a network's state_dict would then carry the
        # other's storage when saved on its own).
        self._flat = {name: flatten_parameters_(getattr(self, name))
                      for name in ("actor", "critic", "actor_target", "critic_target")}
        self._actor_layers = linear_layers(self.actor.body)
        self._critic_state = linear_layers(self.critic.state_path)
        self._refresh_constants()
        self._critic_step = GradStep(self.critic, self.critic_opt, c.l2, c.grad_threshold, self._flat["critic"])
        self._actor_step = GradStep(self.actor, self.actor_opt, c.l2, c.grad_threshold, self._flat["actor"])
        # Gradient buffers of the hand-written backward passes (agents.manual_grad), per-layer slots.
        self._critic_grads = FlatGrads(self.critic)
        self._actor_grads = FlatGrads(self.actor)
        self._critic_state_g = self._critic_grads.for_layers(self._critic_state)
        self._actor_g = self._actor_grads.for_layers(self._actor_layers)
        cg, cr = self._critic_grads, self.critic
        self._critic_head_g = (cg.of(cr.action_path.weight), cg.of(cr.action_path.bias), cg.of(cr.out.weight),
                               cg.of(cr.out.bias))

    def _refresh_constants(self) -> None:
        """Re-read the networks' tensors and the constants derived from their buffers (after a load)."""
        self._parts = {name: (_ActorParts if name.startswith("actor") else _CriticParts).of(getattr(self, name))
                       for name in ("actor", "critic", "actor_target", "critic_target")}
        p = self._parts
        self._a2c = {"online": _actor_to_critic(p["actor"], p["critic"]),
                     "target": _actor_to_critic(p["actor_target"], p["critic_target"])}
        self._actor_grad_gain: dict[int, torch.Tensor] = {}  # batch size K -> -gain / K (if a2c not None)
        # With obs_norm (A14) all four networks carry the same (offset, scale): normalise each batch once.
        norms = [part.norm for part in p.values()]
        self._shared_norm = all(n is None for n in norms) or all(
            n is not None and torch.equal(n[0], norms[0][0]) and torch.equal(n[1], norms[0][1]) for n in norms)

    @staticmethod
    def _actor_forward(actor: Actor, layers: list, obs: torch.Tensor) -> torch.Tensor:
        """``actor(obs)``, functionally (bit-identical)."""
        return torch.tanh(linear_stack(layers, normalise_obs(actor, obs))) * actor.action_scale + actor.action_bias

    @staticmethod
    def _critic_head(critic: Critic, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The rest of ``critic(obs, action)`` given ``state = critic.state_path(obs)`` (bit-identical)."""
        a = (action - critic.action_bias) / critic.action_scale
        joined = torch.relu_(state + F.linear(a, critic.action_path.weight, critic.action_path.bias))
        return F.linear(joined, critic.out.weight, critic.out.bias).squeeze(-1)

    # ---- acting -------------------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """mu(S) for one observation (-> (n_act,)) or a batch (-> (B, n_act)), float32 within bounds.

        DDPG's policy is deterministic; exploration noise belongs to the explorer, so ``deterministic``
        is accepted for the :class:`~agents.base.Policy` protocol and ignored.
        """
        return self._act("actor", obs)

    def _act(self, which: str, obs: np.ndarray) -> np.ndarray:
        """``which`` actor ("actor" or "actor_target") on ``obs``: its module forward, bit-identical, by
        :meth:`_actor_forward` on the layers the update keeps (:class:`_ActorParts`) without the per-module
        calls, so that acting on one observation costs about half as much (evaluation and hierarchy episodes
        act every step)."""
        x, single = obs_to_tensor(obs, self.obs_dim)
        mu = self._actor_forward(getattr(self, which), self._parts[which].layers, x)
        a = np.clip(mu.numpy(), self.low, self.high).astype(np.float32)
        return a[0] if single else a

    def target_policy(self) -> TargetActorPolicy:
        """The target actor mu'(S) as a policy (see :class:`TargetActorPolicy`)."""
        return TargetActorPolicy(self)

    def make_explorer(self, seed: int) -> DDPGExplorer:
        c = self.config
        noise = OrnsteinUhlenbeckNoise(
            self.act_dim, mean=0.0, std=c.ou_std, std_decay=c.ou_std_decay, std_min=c.ou_std_min,
            mean_attraction=c.ou_mean_attraction, sample_time=c.sample_time, seed=seed,
        )
        actor = copy.deepcopy(self.actor).requires_grad_(False)
        return DDPGExplorer(actor, noise, self.low.copy(), self.high.copy())

    def actor_state(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.actor.state_dict().items()}

    # ---- learning -----------------------------------------------------------------------------
    @torch.no_grad()
    def critic_targets(self, batch: Batch) -> torch.Tensor:
        """y of eq. 3 for a batch, from the target actor and target critic."""
        return self._targets(batch.next_obs, batch.rewards, batch.terminated)

    def _targets(self, next_obs: torch.Tensor, rewards: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        at, ct = self._parts["actor_target"], self._parts["critic_target"]
        a2c = self._a2c["target"]
        x_actor = normalise(next_obs, at.norm)
        x_critic = x_actor if self._shared_norm else normalise(next_obs, ct.norm)
        a_next = torch.tanh(linear_stack(at.layers, x_actor))
        if a2c is not None:
            a_next = torch.addcmul(a2c[1], a_next, a2c[0])
        z = ct.joined(linear_stack(ct.state, x_critic), a_next)
        q_next = F.linear(z, ct.wo, ct.bo).squeeze(-1)
        if self.config.reward_scale != 1.0:  # departure A24
            rewards = rewards * self.config.reward_scale
        return ddpg_targets(rewards, terminated, q_next, self.config.gamma)

    def update(self, batch: Batch) -> dict[str, float]:
        """One update of eq. 2–4 (see the module doc), by the fast path or the reference (``config.update``)."""
        if self.config.update == "reference":
            return ddpg_update(self, batch)
        return self._fast_update(batch)

    @torch.no_grad()
    def _fast_update(self, batch: Batch) -> dict[str, float]:
        c = self.config
        obs, actions = _f32(batch.obs), _f32(batch.actions)
        y = self._targets(batch.next_obs, batch.rewards, batch.terminated)
        critic_in = normalise(obs, self._parts["critic"].norm)  # the critic's input, shared by both steps
        dq, q = self._critic_update(critic_in, actions, y)  # eq. 2
        # Actor: eq. 4 on the just-updated critic. During the critic warm-up (actor_warmup_updates, A16)
        # the actor is only evaluated, not stepped.
        step_actor = self.n_updates >= c.actor_warmup_updates
        if step_actor and c.bc_alpha > 0 and self.bc_data is not None:  # TD3+BC form (A17), via autograd
            with torch.enable_grad():
                actor_term, actor_sign = self._actor_update_bc(obs, critic_in), 1.0
        else:
            actor_term, actor_sign = self._actor_update(obs, critic_in, step_actor), -1.0  # mean Q(S, mu(S))

        # Soft target updates (eq. of Sect. 4, tau): one lerp per network on its flat parameter buffer. The
        # buffers (action bounds, input normalisation) are constants, equal in online and target networks.
        flat = self._flat
        flat["critic_target"].lerp_(flat["critic"], c.tau)
        flat["actor_target"].lerp_(flat["actor"], c.tau)
        dq_sq, actor_l, q_mean = torch.stack([torch.dot(dq, dq), actor_term, q.mean()]).tolist()
        self.n_updates += 1
        # dq = 2 (q - y) / K, so the loss of eq. 2, mean((y - q)^2), is K / 4 * |dq|^2.
        return {"critic_loss": dq_sq * len(dq) / 4.0, "actor_loss": actor_sign * actor_l, "q_mean": q_mean}

    def _critic_update(self, critic_in: torch.Tensor, actions: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 2: L = mean((y - Q(S, A))^2), its gradient by hand, + L2 on weights, per-parameter clip, Adam.

        Returns (dL/dq = 2 (q - y) / K, q) of the critic before the step. Backward: the head
        ``q = z w_o^T + b_o`` with ``z = relu(state_path(S) + action_path(a))``; ``dL/dz`` feeds both the
        action path and the state path (joined by addition).
        """
        cr = self._parts["critic"]
        state, state_in = stack_forward(cr.state, critic_in)
        a = torch.addcmul(cr.a_shift, actions, cr.a_inv)  # (A - bias) / scale, the critic's action input
        z = cr.joined(state, a)
        q = F.linear(z, cr.wo, cr.bo).squeeze(-1)
        dq = mse_loss_backward(q, y)
        g_wa, g_ba, g_wo, g_bo = self._critic_head_g
        dq_col = dq.unsqueeze(1)  # (K, 1)
        l2 = self.config.l2  # MATLAB's L2 on the weights, folded into the weight-gradient products
        linear_backward(z, dq_col, g_wo, g_bo, cr.wo, l2)
        dz = relu_backward(dq_col * cr.wo, z)  # (K, 1) x (1, H) outer product, then the ReLU
        linear_backward(a, dz, g_wa, g_ba, cr.wa, l2)
        stack_backward(cr.state, state_in, dz, self._critic_state_g, l2)
        self._critic_step.apply_flat(self._critic_grads.flat, self._critic_grads.views)
        return dq, q

    def _actor_update(self, obs: torch.Tensor, critic_in: torch.Tensor, step: bool) -> torch.Tensor:
        """Eq. 4: L = -mean Q(S, mu(S)) w.r.t. the actor's parameters only; returns mean Q before the step.

        Backward: dL/dz = -(1/K) w_o on z > 0 (the critic head's ReLU); dL/da = dL/dz W_a (the action
        path); the critic sees a = (mu - bias_c) / scale_c with mu = tanh(u) scale_a + bias_a, so
        dL/dtanh = dL/da scale_a / scale_c; then tanh and the actor's Linear/ReLU stack.
        """
        ac, cr = self._parts["actor"], self._parts["critic"]
        a2c = self._a2c["online"]
        u, actor_in = stack_forward(ac.layers, critic_in if self._shared_norm else normalise(obs, ac.norm))
        t = torch.tanh(u)
        state = linear_stack(cr.state, critic_in)  # no actor parameter: no gradient needed
        z = cr.joined(state, t if a2c is None else torch.addcmul(a2c[1], t, a2c[0]))
        q_mean = F.linear(z, cr.wo, cr.bo).mean()
        if step:
            k = len(obs)
            dz = relu_backward(cr.wo, z)  # dL/dz up to the factor -1/K: w_o broadcast over the batch, ReLU
            if a2c is None:  # dL/dtanh = -(1/K) dz W_a, the factor as the product's alpha
                dt = torch.addmm(_ZERO, dz, cr.wa, beta=0.0, alpha=-1.0 / k)
            else:  # ... times the gain
                g = self._actor_grad_gain.get(k)
                if g is None:
                    g = self._actor_grad_gain[k] = a2c[0] * (-1.0 / k)
                dt = dz.mm(cr.wa).mul_(g)
            du = tanh_backward(dt, t)
            stack_backward(ac.layers, actor_in, du, self._actor_g, self.config.l2)
            self._actor_step.apply_flat(self._actor_grads.flat, self._actor_grads.views)
        return q_mean

    def _actor_update_bc(self, obs: torch.Tensor, critic_in: torch.Tensor) -> torch.Tensor:
        """The TD3+BC actor step (A17): -alpha Q / mean|Q| + eq. 5 on expert data, gradients by autograd."""
        c = self.config
        with torch.no_grad():
            state = linear_stack(self._critic_state, critic_in)
        q_pi = self._critic_head(self.critic, state, self._actor_forward(self.actor, self._actor_layers, obs))
        actor_loss = -(c.bc_alpha / q_pi.detach().abs().mean().clamp_min(1e-6)) * q_pi.mean() + self._bc_loss(c.batch_size)
        self._actor_step(actor_loss)
        return actor_loss.detach()

    def _bc_loss(self, n: int) -> torch.Tensor:
        """Eq. 5 on n expert samples, in the actor's normalised action units."""
        obs, y = self.bc_sample(n)
        pred = (self._actor_forward(self.actor, self._actor_layers, obs) - self.actor.action_bias) / self.actor.action_scale
        return imitation_loss(pred, y)

    # ---- persistence --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "critic" not in state:  # a policy checkpoint (agents.export): the actor alone, for evaluation
            self.actor.load_state_dict(state["actor"])
            self.actor_target.load_state_dict(state["actor"])
            self.n_updates = int(state.get("n_updates", 0))
            if all(is_flat_in(getattr(self, name), flat) for name, flat in self._flat.items()):
                self._refresh_constants()
            else:
                self._build_fast_path()
            return
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.n_updates = int(state["n_updates"])
        # Module.load_state_dict copies into the flat views in place (the layout survives); Adam's
        # load_state_dict replaces its state tensors, so the fused steps re-bind to them.
        if all(is_flat_in(getattr(self, name), flat) for name, flat in self._flat.items()):
            self._actor_step.adam.bind()
            self._critic_step.adam.bind()
            self._refresh_constants()  # loaded buffers (action bounds, normalisation) may differ
        else:
            self._build_fast_path()


class TargetActorPolicy:
    """A DDPG agent's target actor mu'(S) as a :class:`~agents.base.Policy` (departure A25).

    The target actor is the Polyak average of the actor's parameters, theta' <- tau theta + (1 - tau) theta'
    each update (eq. 3's target network, tau 1e-3: about the last 1,000 updates), so it does not carry the
    last few hundred updates' swings. ``plmr evaluate --actor target`` evaluates it.
    """

    def __init__(self, agent: DDPG) -> None:
        self.agent = agent

    @property
    def trained_env_kwargs(self) -> dict[str, Any] | None:
        """The agent's (set by ``agents.checkpoint.load_policy``): the target actor shares its interface."""
        return getattr(self.agent, "trained_env_kwargs", None)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return self.agent._act("actor_target", obs)

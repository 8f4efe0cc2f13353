"""DDPG for the operation policies (Sect. 2.1 eq. 1–4, Sect. 2.2.2, hyperparameters of Sect. 4).

* Acting (eq. 1): A = mu(S | theta_mu) + N, N an Ornstein–Uhlenbeck process (:mod:`agents.noise`),
  the sum clipped to the action bounds. The noise lives in the worker-side :class:`DDPGExplorer`.
* Critic (eq. 2–3): minimise L = 1/K sum_i (y_i - Q(S_i, A_i))^2 with
  y_i = R_i + gamma * (1 - terminated_i) * Q'(S'_i, mu'(S'_i)); a time-limit truncation is stored with
  terminated = False, so it bootstraps.
* Actor (eq. 4): ascend (1/K) sum_i grad_A Q(S_i, mu(S_i)) grad_theta mu(S_i), i.e. minimise -mean Q.
* Every update: L2 (weights only) added to the gradients, per-parameter "l2norm" clipping at the gradient
  threshold, Adam step; critic first, then actor on the updated critic, then target smoothing with tau.

The update runs that math with as few ops as eager PyTorch allows (:mod:`agents.fused`): functional
forwards on the modules' own parameters (bit-identical to the module forwards), the critic's state path
of the actor step without autograd (it depends on no actor parameter), gradients from
``torch.autograd.grad`` (never stored in ``.grad``), L2 and clipping as list-wide ``torch._foreach_*``
ops, one ``torch._fused_adam_`` call per network on the state held by the (still ``torch.optim.Adam``)
``actor_opt``/``critic_opt``, and one ``lerp_`` per network for the soft update (parameters live in one
contiguous buffer per network). ``torch.compile`` is not used: on these nets it costs more than it saves.
"""
from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch.nn import functional as F

from agents.base import Batch, Explorer, OffPolicyAgent
from agents.config import DDPGConfig
from agents.fused import GradStep, flatten_parameters_, is_flat_in, linear_layers, linear_stack
from agents.networks import Actor, Critic, normalise_obs, obs_to_tensor
from agents.noise import OrnsteinUhlenbeckNoise


def ddpg_targets(rewards: torch.Tensor, terminated: torch.Tensor, q_target_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """Critic target of eq. 3 (DDPG row): y = R + gamma * (1 - terminated) * Q'(S', mu'(S')), shapes (B,)."""
    return rewards + gamma * (1.0 - terminated) * q_target_next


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

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        x, single = obs_to_tensor(obs, self.actor.body[0].in_features)
        if not single:
            raise ValueError("an explorer acts on one observation at a time (it owns one noise process)")
        mu = self.actor(x)[0].numpy()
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

    def _build_fast_path(self) -> None:
        """Flat parameter buffers, functional layer lists and fused optimiser steps (see the module doc)."""
        c = self.config
        self._flat = {name: flatten_parameters_(getattr(self, name))
                      for name in ("actor", "critic", "actor_target", "critic_target")}
        self._actor_layers = linear_layers(self.actor.body)
        self._actor_target_layers = linear_layers(self.actor_target.body)
        self._critic_state = linear_layers(self.critic.state_path)
        self._critic_target_state = linear_layers(self.critic_target.state_path)
        self._critic_step = GradStep(self.critic, self.critic_opt, c.l2, c.grad_threshold)
        self._actor_step = GradStep(self.actor, self.actor_opt, c.l2, c.grad_threshold)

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
        x, single = obs_to_tensor(obs, self.obs_dim)
        a = np.clip(self.actor(x).numpy(), self.low, self.high).astype(np.float32)
        return a[0] if single else a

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
        next_obs = batch.next_obs
        mu_next = self._actor_forward(self.actor_target, self._actor_target_layers, next_obs)
        q_next = self._critic_head(self.critic_target,
                                   linear_stack(self._critic_target_state, normalise_obs(self.critic_target, next_obs)),
                                   mu_next)
        return ddpg_targets(batch.rewards, batch.terminated, q_next, self.config.gamma)

    def update(self, batch: Batch) -> dict[str, float]:
        c = self.config
        obs, actions = batch.obs.float(), batch.actions.float()
        y = self.critic_targets(batch)

        # Critic: eq. 2.
        critic = self.critic
        critic_in = normalise_obs(critic, obs)  # the critic's (fixed) input normalisation, shared by both steps
        q = self._critic_head(critic, linear_stack(self._critic_state, critic_in), actions)
        critic_loss = F.mse_loss(q, y)  # = mean((y - q)^2) of eq. 2, bit-identical, as one op each way
        self._critic_step(critic_loss)  # grads, + L2 on weights, per-parameter clip, Adam

        # Actor: eq. 4, gradient through the (just updated) critic w.r.t. actor parameters only. The
        # critic's state path does not depend on the actor, so it runs without autograd. During the
        # critic warm-up (actor_warmup_updates, A16) the actor is only evaluated, not stepped.
        with torch.no_grad():
            state = linear_stack(self._critic_state, critic_in)
        step_actor = self.n_updates >= c.actor_warmup_updates
        with torch.set_grad_enabled(step_actor):
            q_pi = self._critic_head(critic, state, self._actor_forward(self.actor, self._actor_layers, obs))
            if step_actor and c.bc_alpha > 0 and self.bc_data is not None:  # TD3+BC form (A17)
                actor_loss = -(c.bc_alpha / q_pi.detach().abs().mean().clamp_min(1e-6)) * q_pi.mean() + self._bc_loss(c.batch_size)
            else:
                actor_loss = -q_pi.mean()
        if step_actor:
            self._actor_step(actor_loss)

        # Soft target updates (eq. of Sect. 4, tau): one lerp per network on its flat parameter buffer. The
        # buffers (action bounds, input normalisation) are constants, equal in online and target networks.
        with torch.no_grad():
            flat = self._flat
            flat["critic_target"].lerp_(flat["critic"], c.tau)
            flat["actor_target"].lerp_(flat["actor"], c.tau)
        self.n_updates += 1
        critic_l, actor_l, q_mean = torch.stack([critic_loss.detach(), actor_loss.detach(), q.detach().mean()]).tolist()
        return {"critic_loss": critic_l, "actor_loss": actor_l, "q_mean": q_mean}

    def _bc_loss(self, n: int) -> torch.Tensor:
        """Eq. 5 on n expert samples, in the actor's normalised action units."""
        obs, y = self.bc_data
        idx = torch.randint(0, len(obs), (n,), generator=self._bc_gen)
        pred = (self._actor_forward(self.actor, self._actor_layers, obs[idx]) - self.actor.action_bias) / self.actor.action_scale
        return torch.mean(torch.sum((pred - y[idx]) ** 2, dim=1))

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
        else:
            self._build_fast_path()

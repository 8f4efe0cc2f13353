"""DDPG for the operation policies (Sect. 2.1 eq. 1–4, Sect. 2.2.2, hyperparameters of Sect. 4).

* Acting (eq. 1): A = mu(S | theta_mu) + N, N an Ornstein–Uhlenbeck process (:mod:`agents.noise`),
  the sum clipped to the action bounds. The noise lives in the worker-side :class:`DDPGExplorer`.
* Critic (eq. 2–3): minimise L = 1/K sum_i (y_i - Q(S_i, A_i))^2 with
  y_i = R_i + gamma * (1 - terminated_i) * Q'(S'_i, mu'(S'_i)); a time-limit truncation is stored with
  terminated = False, so it bootstraps.
* Actor (eq. 4): ascend (1/K) sum_i grad_A Q(S_i, mu(S_i)) grad_theta mu(S_i), i.e. minimise -mean Q.
* Every update: L2 (weights only) added to the gradients, per-parameter "l2norm" clipping at the gradient
  threshold, Adam step; critic first, then actor on the updated critic, then target smoothing with tau.
"""
from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.base import Batch, Explorer, OffPolicyAgent
from agents.clipping import add_l2_to_grads_, clip_grad_per_parameter_
from agents.config import DDPGConfig
from agents.networks import Actor, Critic, obs_to_tensor, soft_update_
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

    def __init__(self, obs_space: gym.spaces.Box, action_space: gym.spaces.Box, config: DDPGConfig, seed: int) -> None:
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
            self.actor = Actor(self.obs_dim, self.act_dim, self.low, self.high, config.hidden)
            self.critic = Critic(self.obs_dim, self.act_dim, self.low, self.high, config.hidden, config.action_hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)
        self.n_updates = 0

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
        q_next = self.critic_target(batch.next_obs, self.actor_target(batch.next_obs))
        return ddpg_targets(batch.rewards, batch.terminated, q_next, self.config.gamma)

    def update(self, batch: Batch) -> dict[str, float]:
        c = self.config
        obs, actions = batch.obs.float(), batch.actions.float()
        y = self.critic_targets(batch)

        # Critic: eq. 2.
        q = self.critic(obs, actions)
        critic_loss = torch.mean((y - q) ** 2)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        add_l2_to_grads_(self.critic, c.l2)
        clip_grad_per_parameter_(self.critic.parameters(), c.grad_threshold)
        self.critic_opt.step()

        # Actor: eq. 4, gradient through the (just updated) critic w.r.t. actor parameters only.
        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=list(self.actor.parameters()))
        add_l2_to_grads_(self.actor, c.l2)
        clip_grad_per_parameter_(self.actor.parameters(), c.grad_threshold)
        self.actor_opt.step()

        soft_update_(self.critic_target, self.critic, c.tau)
        soft_update_(self.actor_target, self.actor, c.tau)
        self.n_updates += 1
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "q_mean": q.detach().mean().item()}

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

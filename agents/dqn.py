"""DQN and DDQN for the master policy (Sect. 2.1 eq. 1–3, Sect. 2.2.2, hyperparameters of Sect. 4).

* Acting (eq. 1): A = argmax_A Q(S, A | theta_Q); exploration is epsilon-greedy in the worker-side
  :class:`EpsilonGreedyExplorer` (MATLAB ``EpsilonGreedyExploration`` semantics).
* Loss (eq. 2): L = 1/K sum_i (y_i - Q(S_i, A_i))^2, with (eq. 3)

  - DDQN: y = R + gamma * (1 - terminated) * Q'(S', argmax_A' Q(S', A'))  (online picks, target scores)
  - DQN:  y = R + gamma * (1 - terminated) * max_A' Q'(S', A')

* Every update: L2 (weights only), per-parameter "l2norm" clipping, Adam step, target smoothing with tau.

As in :mod:`agents.ddpg`, the update runs with few ops (:mod:`agents.fused`, :mod:`agents.manual_grad`):
a functional forward that keeps its activations, a hand-written backward of eq. 2 (no autograd graph)
into one preallocated gradient buffer with MATLAB's L2 folded into the weight-gradient products,
per-parameter clipping, one fused Adam call on the state of the (still ``torch.optim.Adam``) ``opt``, one
``lerp_`` for the soft update. The same update as plain autograd, the readable spec, is
:func:`agents.reference_update.dqn_update` (``update = "reference"``); the fast update refuses a config field
it does not know (:data:`FAST_PATH_FIELDS`) with a non-default value.

Discrete spaces with ``start != 0`` (the master's Discrete(3, start=-1) for {-1, 0, 1}) are handled:
network output i is env action ``start + i``; replay and explorers hold env actions.
"""
from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.base import Batch, Explorer, OffPolicyAgent
from agents.config import DQNConfig
from agents.fused import GradStep, flatten_parameters_, is_flat_in, linear_layers, linear_stack
from agents.manual_grad import FlatGrads, mse_loss_backward, stack_backward, stack_forward
from agents.networks import QNetwork, obs_to_tensor
from agents.reference_update import dqn_update, refuse_fields_unknown_to_fast_path

#: The DQNConfig fields the fast update implements or that do not touch the update (exploration, sizes,
#: trainer-side schedules). A field outside this set with a non-default value is refused by the fast update.
FAST_PATH_FIELDS = frozenset({
    "gamma", "tau", "lr", "grad_threshold", "l2", "batch_size", "buffer_size", "learning_starts", "epsilon",
    "epsilon_min", "epsilon_decay", "double", "hidden", "updates_per_step", "update",
})


def td_targets(q_online_next: torch.Tensor, q_target_next: torch.Tensor, rewards: torch.Tensor,
               terminated: torch.Tensor, gamma: float, double: bool) -> torch.Tensor:
    """TD targets of eq. 3, shape (B,), from next-state Q values of shape (B, n_actions).

    ``double=True`` (DDQN): the online network selects a* = argmax Q(S', .), the target network scores
    Q'(S', a*). ``double=False`` (DQN): max_a Q'(S', a); ``q_online_next`` is then unused.
    ``terminated`` (1.0 = true termination) stops the bootstrap; truncations must be passed as 0.
    """
    if double:
        a_star = q_online_next.argmax(dim=1, keepdim=True)
        q_next = q_target_next.gather(1, a_star).squeeze(1)
    else:
        q_next = q_target_next.max(dim=1).values
    return rewards + gamma * (1.0 - terminated) * q_next


def _check_spaces(obs_space: Any, action_space: Any) -> None:
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"DQN needs a 1-D Box observation space, got {obs_space!r}")
    if not isinstance(action_space, gym.spaces.Discrete):
        raise ValueError(f"DQN needs a Discrete action space, got {action_space!r}")


class EpsilonGreedyExplorer(Explorer):
    """Worker-side Q-network copy with epsilon-greedy exploration and its own rng.

    After every ``act`` (a training step), if epsilon > epsilon_min: epsilon <- epsilon * (1 - decay)
    (MATLAB semantics; epsilon is not reset between episodes).
    """

    def __init__(self, qnet: QNetwork, n: int, start: int, epsilon: float, epsilon_min: float,
                 epsilon_decay: float, seed: int) -> None:
        self.qnet = qnet
        self.n = int(n)
        self.start = int(start)
        self.epsilon = float(epsilon)
        self.epsilon_min = float(epsilon_min)
        self.epsilon_decay = float(epsilon_decay)
        self.rng = np.random.default_rng(seed)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> int:
        x, single = obs_to_tensor(obs, self.qnet.body[0].in_features)
        if not single:
            raise ValueError("an explorer acts on one observation at a time")
        if self.rng.random() < self.epsilon:
            idx = int(self.rng.integers(self.n))
        else:
            idx = int(self.qnet(x)[0].argmax())
        if self.epsilon > self.epsilon_min:
            self.epsilon = max(self.epsilon * (1.0 - self.epsilon_decay), self.epsilon_min)
        return self.start + idx

    def reset(self) -> None:
        """Nothing per episode: epsilon keeps decaying across episodes."""

    def load_actor_state(self, state: dict[str, torch.Tensor]) -> None:
        self.qnet.load_state_dict(state)

    def state_dict(self) -> dict[str, Any]:
        """Q-network, epsilon and rng state (exact resume of a worker; not part of the base contract)."""
        return {"qnet": copy.deepcopy(self.qnet.state_dict()), "epsilon": self.epsilon, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.qnet.load_state_dict(state["qnet"])
        self.epsilon = float(state["epsilon"])
        self.rng.bit_generator.state = state["rng"]


class DQN(OffPolicyAgent):
    """The learner of the master policy; ``algo`` is "ddqn" when ``config.double`` else "dqn"."""

    def __init__(self, obs_space: gym.spaces.Box, action_space: gym.spaces.Discrete, config: DQNConfig, seed: int) -> None:
        _check_spaces(obs_space, action_space)
        refuse_fields_unknown_to_fast_path(config, FAST_PATH_FIELDS, "dqn")
        self.obs_space = obs_space
        self.action_space = action_space
        self.config = config
        self.seed = int(seed)
        self.obs_dim = int(obs_space.shape[0])
        self.n_actions = int(action_space.n)
        self.start = int(action_space.start)
        with torch.random.fork_rng(devices=[]):  # seeded init without disturbing the global torch RNG
            torch.manual_seed(self.seed)
            self.qnet = QNetwork(self.obs_dim, self.n_actions, config.hidden)
        self.qnet_target = copy.deepcopy(self.qnet).requires_grad_(False)
        self.opt = torch.optim.Adam(self.qnet.parameters(), lr=config.lr)
        self.n_updates = 0
        self._build_fast_path()

    def _build_fast_path(self) -> None:
        """Flat parameter buffers, functional layer lists and the fused optimiser step."""
        self._flat = {name: flatten_parameters_(getattr(self, name)) for name in ("qnet", "qnet_target")}
        self._layers = linear_layers(self.qnet.body)
        self._target_layers = linear_layers(self.qnet_target.body)
        self._step = GradStep(self.qnet, self.opt, self.config.l2, self.config.grad_threshold, self._flat["qnet"])
        self._grads = FlatGrads(self.qnet)  # gradient buffer of the hand-written backward (agents.manual_grad)
        self._layer_grads = self._grads.for_layers(self._layers)

    @property
    def algo(self) -> str:  # type: ignore[override]
        return "ddqn" if self.config.double else "dqn"

    @torch.no_grad()
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> int | np.ndarray:
        """Greedy env action (``start + argmax Q``): an int for one observation, int64 array for a batch.

        ``deterministic`` is accepted for the :class:`~agents.base.Policy` protocol and ignored;
        exploration belongs to the explorer.
        """
        x, single = obs_to_tensor(obs, self.obs_dim)
        a = linear_stack(self._layers, x).argmax(dim=1).numpy().astype(np.int64) + self.start  # = self.qnet(x)
        return int(a[0]) if single else a

    def make_explorer(self, seed: int) -> EpsilonGreedyExplorer:
        c = self.config
        qnet = copy.deepcopy(self.qnet).requires_grad_(False)
        return EpsilonGreedyExplorer(qnet, self.n_actions, self.start, c.epsilon, c.epsilon_min, c.epsilon_decay, seed)

    def actor_state(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.qnet.state_dict().items()}

    @torch.no_grad()
    def targets(self, batch: Batch) -> torch.Tensor:
        """y of eq. 3 for a batch (DDQN or DQN according to ``config.double``)."""
        return self._targets(batch)

    def _targets(self, batch: Batch) -> torch.Tensor:
        next_obs = batch.next_obs
        q_target_next = linear_stack(self._target_layers, next_obs)
        q_online_next = linear_stack(self._layers, next_obs) if self.config.double else q_target_next
        return td_targets(q_online_next, q_target_next, batch.rewards, batch.terminated, self.config.gamma,
                          self.config.double)

    def update(self, batch: Batch) -> dict[str, float]:
        """One update of eq. 2–3 (see the module doc), by the fast path or the reference (``config.update``)."""
        idx = batch.actions.long().reshape(-1) - self.start
        lo, hi = torch.aminmax(idx)
        if int(lo) < 0 or int(hi) >= self.n_actions:
            raise ValueError(f"batch holds actions outside {self.action_space!r}")
        if self.config.update == "reference":
            return dqn_update(self, batch)
        return self._fast_update(batch, idx)

    @torch.no_grad()
    def _fast_update(self, batch: Batch, idx: torch.Tensor) -> dict[str, float]:
        y = self._targets(batch)
        q_all, inputs = stack_forward(self._layers, batch.obs)
        idx_col = idx.unsqueeze(1)
        q = q_all.gather(1, idx_col).squeeze(1)
        # Eq. 2 by hand: dL/dq = 2 (q - y) / K on the taken action's output, 0 on the others; then the
        # Linear/ReLU stack with MATLAB's L2 folded into the weight gradients; clip; Adam.
        dq = mse_loss_backward(q, y)
        g = torch.zeros_like(q_all).scatter_(1, idx_col, dq.unsqueeze(1))
        stack_backward(self._layers, inputs, g, self._layer_grads, self.config.l2)
        self._step.apply_flat(self._grads.flat, self._grads.views)
        self._flat["qnet_target"].lerp_(self._flat["qnet"], self.config.tau)
        dq_sq, q_mean = torch.stack([torch.dot(dq, dq), q.mean()]).tolist()
        self.n_updates += 1
        # dq = 2 (q - y) / K, so the loss of eq. 2, mean((y - q)^2), is K / 4 * |dq|^2.
        return {"q_loss": dq_sq * len(dq) / 4.0, "q_mean": q_mean}

    def state_dict(self) -> dict[str, Any]:
        return {
            "qnet": self.qnet.state_dict(),
            "qnet_target": self.qnet_target.state_dict(),
            "opt": self.opt.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "opt" not in state:  # a policy checkpoint (agents.export): the Q-network alone, for evaluation
            self.qnet.load_state_dict(state["qnet"])
            self.qnet_target.load_state_dict(state["qnet"])
            self.n_updates = int(state.get("n_updates", 0))
            if not all(is_flat_in(getattr(self, name), flat) for name, flat in self._flat.items()):
                self._build_fast_path()
            return
        self.qnet.load_state_dict(state["qnet"])
        self.qnet_target.load_state_dict(state["qnet_target"])
        self.opt.load_state_dict(state["opt"])
        self.n_updates = int(state["n_updates"])
        # Module.load_state_dict copies into the flat views in place; Adam's replaces its state tensors.
        if all(is_flat_in(getattr(self, name), flat) for name, flat in self._flat.items()):
            self._step.adam.bind()
        else:
            self._build_fast_path()

"""Uniform experience replay: a numpy ring buffer of transitions (S, A, R, S', terminated)."""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.base import Batch, Transition


class ReplayBuffer:
    """A fixed-capacity ring buffer; the oldest transitions are overwritten first.

    Actions are stored as given by the worker, i.e. in env units: float32 vectors for a Box action
    space, integer codes (including a non-zero ``start``) for a Discrete one. ``sample`` draws K distinct
    indices uniformly (without replacement within a batch, like MATLAB) from its own seeded generator.
    """

    def __init__(self, obs_dim: int, act_shape: tuple[int, ...], capacity: int, seed: int,
                 act_dtype: Any = np.float32) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be > 0, got {capacity!r}")
        if obs_dim <= 0:
            raise ValueError(f"obs_dim must be > 0, got {obs_dim!r}")
        self.obs_dim = int(obs_dim)
        self.act_shape = tuple(int(s) for s in act_shape)
        self.act_dtype = np.dtype(act_dtype)
        self.discrete = np.issubdtype(self.act_dtype, np.integer)
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, *self.act_shape), dtype=np.int64 if self.discrete else np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_spaces(cls, obs_space: gym.spaces.Box, action_space: gym.Space, capacity: int, seed: int) -> ReplayBuffer:
        """A buffer shaped for an env's spaces (Box obs; Box or Discrete actions)."""
        if isinstance(action_space, gym.spaces.Discrete):
            return cls(int(np.prod(obs_space.shape)), (), capacity, seed, act_dtype=np.int64)
        return cls(int(np.prod(obs_space.shape)), tuple(action_space.shape), capacity, seed, act_dtype=np.float32)

    def __len__(self) -> int:
        return self.size

    def add(self, t: Transition) -> None:
        i = self.pos
        self.obs[i] = t.obs
        self.actions[i] = t.action
        self.rewards[i] = t.reward
        self.next_obs[i] = t.next_obs
        self.terminated[i] = float(bool(t.terminated))
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_many(self, transitions: Iterable[Transition]) -> None:
        for t in transitions:
            self.add(t)

    def sample(self, batch_size: int) -> Batch:
        """K transitions drawn uniformly without replacement; float32 tensors (actions int64 if discrete)."""
        if batch_size > self.size:
            raise ValueError(f"cannot sample {batch_size} transitions from a buffer holding {self.size}")
        idx = self.rng.choice(self.size, size=batch_size, replace=False)
        return Batch(
            obs=torch.from_numpy(self.obs[idx]),
            actions=torch.from_numpy(self.actions[idx]),
            rewards=torch.from_numpy(self.rewards[idx]),
            next_obs=torch.from_numpy(self.next_obs[idx]),
            terminated=torch.from_numpy(self.terminated[idx]),
        )

    def state_dict(self) -> dict[str, Any]:
        """Filled part of the buffer as tensors plus counters and rng state (``torch.load(weights_only=True)``-safe)."""
        n = self.size
        return {
            "obs": torch.from_numpy(self.obs[:n].copy()),
            "actions": torch.from_numpy(self.actions[:n].copy()),
            "rewards": torch.from_numpy(self.rewards[:n].copy()),
            "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
            "terminated": torch.from_numpy(self.terminated[:n].copy()),
            "pos": self.pos,
            "size": self.size,
            "capacity": self.capacity,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay state has capacity {state['capacity']}, this buffer {self.capacity}")
        n = int(state["size"])
        self.obs[:n] = np.asarray(state["obs"])
        self.actions[:n] = np.asarray(state["actions"])
        self.rewards[:n] = np.asarray(state["rewards"])
        self.next_obs[:n] = np.asarray(state["next_obs"])
        self.terminated[:n] = np.asarray(state["terminated"])
        self.size = n
        self.pos = int(state["pos"])
        self.rng.bit_generator.state = state["rng"]

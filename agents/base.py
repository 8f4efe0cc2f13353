"""The contracts every learning component is written against.

* :class:`Policy` — the one acting protocol (Stable-Baselines3 style) shared by DDPG and DQN/DDQN
  agents, the random-forest expert, the scripted controller and the hierarchical agent, so one
  evaluator produces every table row.
* :class:`Batch` — a sampled mini-batch of transitions (Sect. 2.1, the tuples (S, A, R, S')).
* :class:`OffPolicyAgent` — the small shared base the trainer drives: act with exploration,
  update from a batch, hand actor parameters to workers, save and restore.
* :class:`Explorer` — what a parallel worker owns: a copy of the actor plus its own exploration
  noise (Sect. 2.2.2, "the algorithm sends copies of the agent and the environment to each worker").
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to an action."""

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Return the action for ``obs`` (an array of the env's action space)."""
        ...


def predict_action(policy: Any, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
    """Call ``policy.predict`` and accept both our bare-array and SB3's ``(action, state)`` returns."""
    out = policy.predict(obs, deterministic=deterministic)
    if isinstance(out, tuple):
        out = out[0]
    return np.asarray(out)


class Batch(NamedTuple):
    """A mini-batch of K transitions, as float32 tensors (``terminated`` 1.0 where bootstrapping stops)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor


class Transition(NamedTuple):
    """One step of experience as produced by a worker (numpy, not torch, so it pickles cheaply).

    ``terminated`` is true only for a real termination (collision, completion); a time-limit
    truncation keeps ``terminated=False`` so the target bootstraps from ``next_obs``.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool


class Explorer(ABC):
    """A worker-side actor copy with its own exploration process."""

    @abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action with exploration (OU noise for DDPG, epsilon-greedy for DQN)."""

    @abstractmethod
    def reset(self) -> None:
        """Called at the start of every episode."""

    @abstractmethod
    def load_actor_state(self, state: dict[str, torch.Tensor]) -> None:
        """Take fresh actor (or Q-network) parameters from the learner."""


class OffPolicyAgent(ABC):
    """The learner side of an off-policy algorithm."""

    #: short name written into checkpoints, e.g. "ddpg", "dqn", "ddqn"
    algo: str

    @abstractmethod
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray: ...

    @abstractmethod
    def make_explorer(self, seed: int) -> Explorer:
        """A fresh worker-side actor copy with exploration seeded by ``seed``."""

    @abstractmethod
    def actor_state(self) -> dict[str, torch.Tensor]:
        """The parameters a worker needs to act (a CPU state_dict copy)."""

    @abstractmethod
    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step (critic/Q and, for DDPG, actor; then target smoothing). Returns losses."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly: networks, targets, optimisers, counters."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...

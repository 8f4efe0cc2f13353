"""Ornstein–Uhlenbeck exploration noise with MATLAB ``rlOrnsteinUhlenbeckActionNoise`` semantics.

Each sample (Sect. 4: std 0.2, decay rate 1e-4, mean attraction 0.15; Ts the agent sample time)::

    x   <- x + MeanAttractionConstant * (Mean - x) * Ts + Std * sqrt(Ts) * N(0, 1)
    Std <- max(Std * (1 - StdDecayRate), StdMin)        # after every sample

``reset()`` (start of an episode) returns the state to the initial value ``mean`` but keeps the decayed
standard deviation, so the decay runs across episodes as in MATLAB.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


class OrnsteinUhlenbeckNoise:
    """A vector OU process with its own seeded ``numpy.random.Generator``."""

    def __init__(
        self,
        size: int,
        *,
        mean: float = 0.0,
        std: float = 0.2,
        std_decay: float = 1e-4,
        std_min: float = 0.0,
        mean_attraction: float = 0.15,
        sample_time: float = 0.1,
        seed: int = 0,
    ) -> None:
        if size <= 0:
            raise ValueError(f"noise size must be > 0, got {size!r}")
        if sample_time <= 0:
            raise ValueError(f"sample_time must be > 0, got {sample_time!r}")
        if not 0.0 <= std_decay < 1.0:
            raise ValueError(f"std_decay must be in [0, 1), got {std_decay!r}")
        self.size = int(size)
        self.mean = float(mean)
        self.std = float(std)
        self.std_decay = float(std_decay)
        self.std_min = float(std_min)
        self.mean_attraction = float(mean_attraction)
        self.sample_time = float(sample_time)
        self.rng = np.random.default_rng(seed)
        self.x = np.full(self.size, self.mean, dtype=np.float64)

    def reset(self) -> None:
        """Return the state to the mean (episode start); the decayed std is kept."""
        self.x = np.full(self.size, self.mean, dtype=np.float64)

    def sample(self) -> np.ndarray:
        """Advance the process one step and return the new state (float32 copy)."""
        ts = self.sample_time
        self.x = (
            self.x
            + self.mean_attraction * (self.mean - self.x) * ts
            + self.std * math.sqrt(ts) * self.rng.standard_normal(self.size)
        )
        self.std = max(self.std * (1.0 - self.std_decay), self.std_min)
        return self.x.astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        """State for exact resume (plain Python types only)."""
        return {"x": self.x.tolist(), "std": self.std, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        x = np.asarray(state["x"], dtype=np.float64)
        if x.shape != (self.size,):
            raise ValueError(f"OU state has shape {x.shape}, expected ({self.size},)")
        self.x = x
        self.std = float(state["std"])
        self.rng.bit_generator.state = state["rng"]

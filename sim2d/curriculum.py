"""An adaptive reverse curriculum of the local approach's start distance (departure A23).

Florensa et al. (2017, "Reverse curriculum generation") start training episodes near the goal and move
the starts out as the policy succeeds from them. Here each training episode of
``LocalApproachEnv(start_distance="adaptive")`` starts at a distance drawn uniformly from
[``lo``, ``d_max``] in front of the bolt head (A20's start distribution), and ``d_max`` follows the
env's own recent success rate: it starts at ``d_start``, grows by ``factor`` when at least ``grow_at`` of
the last ``window`` episodes succeeded, shrinks by it at or below ``shrink_at`` (the window then starts
over), and stays within [``d_start``, ``d_cap``]; ``d_cap`` is the global sub-goal's stand-off, where
evaluation episodes start. An episode that ends without a termination (time limit, physics fault, or
abandoned) counts as a failure. Deterministic: the draws come from the env's seeded generator, the
schedule only from outcomes.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class AdaptiveStartDistance:
    """``d_max`` of the approach's start distance, adapted to the success rate (see the module doc)."""

    lo: float = 0.005  #: m, nearest start
    d_start: float = 0.01  #: m, first and smallest d_max
    d_cap: float = 0.10  #: m, largest d_max (the stand-off, TaskThresholds.standoff)
    window: int = 20  #: episodes per success-rate estimate
    grow_at: float = 0.6
    shrink_at: float = 0.2
    factor: float = 1.2
    d_max: float = field(init=False)
    outcomes: deque = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.d_max = self.d_start
        self.outcomes = deque(maxlen=self.window)

    def draw(self, rng: np.random.Generator) -> float:
        """This episode's start distance (m)."""
        return float(rng.uniform(self.lo, self.d_max))

    def record(self, success: bool) -> None:
        """Count one finished episode; adapt ``d_max`` once the window is full."""
        self.outcomes.append(bool(success))
        if len(self.outcomes) < self.window:
            return
        rate = sum(self.outcomes) / self.window
        if rate >= self.grow_at or rate <= self.shrink_at:
            grown = self.d_max * self.factor if rate >= self.grow_at else self.d_max / self.factor
            self.d_max = min(self.d_cap, max(self.d_start, grown))
            self.outcomes.clear()

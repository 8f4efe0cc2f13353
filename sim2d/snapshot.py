"""A drawing-ready, physics-free picture of the scene at one instant (world frame, metres)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SceneSnapshot:
    """Everything a renderer needs; produced by ``PlanarLineEnv.snapshot()``.

    Coordinates are world-frame metres: x horizontal, y up, bundle centre at the origin.
    """

    time_s: float
    conductors: np.ndarray  #: (4, 2) current sub-conductor centres
    conductors_rest: np.ndarray  #: (4, 2) rest (windless) centres, to show the sway
    conductor_radius: float  #: m
    damper_polygon: np.ndarray  #: (k, 2) clamp outline of the target damper
    bolt_axis: np.ndarray  #: (2, 2) bolt head point, bolt tip point (the axis of eq. 11)
    bolt_radius: float  #: m
    bolt_progress: float  #: 0 (loose) .. 1 (screwed to the bottom)
    platform_polygon: np.ndarray  #: (k, 2) platform outline
    wheels: np.ndarray  #: (2, 2) walking-wheel centres (on the upper conductors)
    arm_points: np.ndarray  #: (n, 2) base, shoulder, elbow, wrist, tool-centre chain points
    link_radius: float  #: half-width of the drawn links, m
    tool_keypoints: np.ndarray  #: (2, 2) left and right key points of the socket-wrench tool
    target_tool: np.ndarray  #: (2,) desired tool position r_t*
    wind_velocity: np.ndarray  #: (2,) instantaneous mean wind vector at the work point, m/s
    active_policy: str | None = None  #: "global" | "approach" | "tighten" | None
    collided: bool = False
    extra_dampers: list[np.ndarray] = field(default_factory=list)  #: other damper outlines

"""Model constants and the data-driven parts of the scene (damper models, difficulty levels).

All quantities are SI (m, kg, s, N, rad). Values marked *representative* have no public source for
this robot; they are chosen to be physically plausible and are listed in ``docs/departures.md``.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

GRAVITY = 9.81  # m/s^2
AIR_DENSITY = 1.225  # kg/m^3 (Sect. 2.2.4, rho in eq. 6)
CONTROL_DT = 0.1  # s, the 10 Hz control frequency of Sect. 3.1
PHYSICS_SUBSTEPS = 2  # pymunk sub-steps per control step (fixed physics step 50 ms)
MASTER_PERIOD_STEPS = 10  # control steps per master decision (1 s sampling period, Sect. 4)
#: m, length of each node's lateral and vertical springs (:class:`sim2d.world.World`); the vertical one is
#: pre-tensioned by the weight it carries, which makes it a pendulum of this length as well
NODE_SPRING_LENGTH = 1.0


@dataclass(frozen=True)
class BundleParams:
    """Quad bundle of LGJ-400/35 sub-conductors at the corners of a square (Sect. 3.1)."""

    spacing: float = 0.45  # m, side of the square (range 0.40-0.50)
    conductor_diameter: float = 0.02682  # m, LGJ-400/35
    mass_per_length: float = 1.349  # kg/m, LGJ-400/35
    effective_length: float = 5.0  # m of conductor lumped into one mesh node (representative)
    #: Hz, of a node's lateral spring alone, k_x = m (2 pi f)^2 (representative). Not the sway frequency: the
    #: pre-tensioned vertical spring adds a pendulum term and the bundle carries the robot, so the loaded
    #: bundle sways at 0.70 Hz (:func:`bundle_sway_frequency`)
    lateral_frequency: float = 0.6
    vertical_frequency: float = 3.0  # Hz, vertical mode of a node (tension and spacer frame: stiffer)
    spacer_stiffness: float = 2000.0  # N/m, spacer coupling between neighbouring nodes
    damping_ratio: float = 0.05  # structural damping of each node mode
    drag_coefficient: float = 1.0  # stranded conductor C_d
    lift_amplitude: float = 0.08  # |C_l| <= this (small for a near-circular section)

    @property
    def node_mass(self) -> float:
        return self.mass_per_length * self.effective_length

    @property
    def radius(self) -> float:
        return 0.5 * self.conductor_diameter

    def stiffness(self, frequency: float) -> float:
        return self.node_mass * (2 * math.pi * frequency) ** 2

    def rest_positions(self) -> list[tuple[float, float]]:
        """Sub-conductor centres: 0 upper-left, 1 upper-right, 2 lower-right, 3 lower-left."""
        h = 0.5 * self.spacing
        return [(-h, h), (h, h), (h, -h), (-h, -h)]


@dataclass(frozen=True)
class RobotParams:
    """Platform on walking wheels plus a planar arm: base, shoulder, elbow, wrist (Sect. 2.2.4, 3.2).

    All four joints are revolute (a revolute base carrying a short base link, then the three arm
    joints). Joint order everywhere: base, shoulder, elbow, wrist. Each actuator is a geared motor
    whose viscous damping ``joint_damping`` dominates the link inertia, so a torque u produces the
    joint rate u / b (the quasi-static limit; see ``World`` and docs/departures.md).
    """

    platform_size: tuple[float, float] = (0.30, 0.05)  # m (width, height)
    platform_mass: float = 8.0  # kg
    platform_drop: float = 0.105  # m, platform centre below the wheel axles
    base_mount: float = -0.03  # m, base joint below the platform centre (platform frame)
    link_lengths: tuple[float, float, float, float] = (0.12, 0.30, 0.28, 0.16)  # m; last: wrist to tool tip
    link_masses: tuple[float, float, float, float] = (1.0, 1.6, 1.2, 0.6)  # kg
    link_radius: float = 0.018  # m, collision half-width of the links
    link_depth: float = 0.05  # m, depth out of the plane (for wind area)
    tool_length: float = 0.08  # m, socket-wrench length at the end of the last link
    tool_radius: float = 0.014  # m
    torque_limits: tuple[float, float, float, float] = (40.0, 40.0, 20.0, 5.0)  # N*m
    joint_damping: tuple[float, float, float, float] = (60.0, 40.0, 20.0, 5.0)  # N*m*s/rad
    joint_lower: tuple[float, float, float, float] = (-2.85, -2.8, -2.7, -2.7)  # rad
    joint_upper: tuple[float, float, float, float] = (-0.30, 2.8, 2.7, 2.7)  # rad
    wind_nodes_per_link: int = 3  # mesh nodes per link for eq. 6

    @property
    def n_joints(self) -> int:
        return 4

    @property
    def max_rates(self) -> tuple[float, ...]:
        """Joint rate at full torque, rad/s."""
        return tuple(u / b for u, b in zip(self.torque_limits, self.joint_damping))


@dataclass(frozen=True)
class DamperModel:
    """One damper model's cross-section geometry (representative values, see data/dampers.toml)."""

    name: str
    description: str
    clamp_width: float
    clamp_depth: float
    bolt_y: float
    bolt_radius: float
    head_protrusion: float
    bolt_travel: float
    weight_width: float
    weight_height: float
    weight_gap: float


@dataclass(frozen=True)
class Difficulty:
    """One difficulty level (see data/difficulty.toml)."""

    name: str
    description: str
    target_heads: tuple[str, ...]
    wind_speed_max: float
    turbulence_intensity: float
    gust_probability: float
    start_spread: float


@dataclass(frozen=True)
class TaskThresholds:
    """Sub-goal thresholds and error-metric scales (Sect. 3.3; the paper gives no values)."""

    standoff: float = 0.10  # m, pre-approach point in front of the bolt head, along its axis
    global_tool_tol: float = 0.04  # m, eq. 13 sub-goal: |r_t* - r_t|
    global_wrist_tol: float = 0.06  # m, eq. 13 sub-goal: |r_w* - r_w|
    global_near: float = 0.15  # m, "sub-goal approach" branch of eq. 13
    approach_pos_tol: float = 0.008  # m, eq. 14 sub-goal
    approach_ang_tol: float = 0.08  # rad, eq. 14 sub-goal
    engage_coax_tol: float = 0.006  # m, coaxiality that lets the socket slide over the head (eq. 11)
    engage_ang_tol: float = 0.15  # rad
    tighten_tol: float = 0.002  # m, "screwed to the bottom"
    metric_scale_wp: float = 0.10  # m, metr() scale of eps_wp
    metric_scale_tp_global: float = 0.10  # m
    metric_scale_tp_local: float = 0.03  # m
    metric_scale_ta: float = 0.30  # rad
    metric_scale_tc: float = 0.01  # m


@dataclass(frozen=True)
class RewardWeights:
    """Weights of eq. 12-15 (the paper names them but gives no values)."""

    a_m: float = 0.25
    b_m: float = 0.25
    c_m: float = 0.05
    a_g: float = 0.25
    b_g: float = 0.25
    a_a: float = 0.25
    b_a: float = 0.25
    a_t: float = 0.25
    b_t: float = 0.25
    completion: float = 100.0
    collision: float = -200.0
    milestone: float = 10.0  # single-policy baseline: bonus when a sub-goal is passed


@dataclass(frozen=True)
class SocketParams:
    """The socket wrench's spin actuator of ``tightening="spin"`` (departure A26; representative values).

    The plane cannot show the wrench turning (its axis, the bolt axis, lies in the plane), so the spin is a
    scalar degree of freedom beside the planar dynamics. While the socket is engaged (coaxial and aligned
    within eq. 11's engagement tolerance) and pressed (its tip at most ``press_gap`` in front of the head),
    a spin torque ``tau`` above the bolt's resisting torque turns the bolt at ``(tau - tau_r) / spin_damping``
    rad/s, and the bolt advances by ``thread_pitch`` per turn. ``tau_r`` rises from ``running_torque`` (loose)
    to ``seating_torque`` (screwed to the bottom) with the square of the progress: seating needs a rising
    torque. The socket is a ratchet: a negative torque does not loosen the bolt. The spin's reaction on the
    arm (about an in-plane axis) is not modelled.
    """

    spin_torque_limit: float = 2.0  # N*m, |tau| <= this
    spin_damping: float = 0.02  # N*m*s/rad
    running_torque: float = 0.2  # N*m, resisting torque of the loose bolt
    seating_torque: float = 1.5  # N*m, resisting torque at the bottom of travel
    thread_pitch: float = 0.00175  # m per turn (M12 coarse thread)
    press_gap: float = 0.001  # m, the tip may be this far in front of the head and still turn it

    def resisting_torque(self, progress: float) -> float:
        """tau_r(progress) in N*m."""
        return self.running_torque + (self.seating_torque - self.running_torque) * progress * progress


@dataclass(frozen=True)
class SceneParams:
    bundle: BundleParams = field(default_factory=BundleParams)
    robot: RobotParams = field(default_factory=RobotParams)
    thresholds: TaskThresholds = field(default_factory=TaskThresholds)
    rewards: RewardWeights = field(default_factory=RewardWeights)
    socket: SocketParams = field(default_factory=SocketParams)
    obs_noise_at_max_wind: float = 0.004  # relative std of the wind-driven observation disturbance at 5.4 m/s
    max_body_speed: float = 20.0  # m/s, beyond this the physics is declared faulty


def _load_toml(name: str) -> dict:
    with resources.files("sim2d.data").joinpath(name).open("rb") as fh:
        return tomllib.load(fh)


@cache
def damper_models() -> dict[str, DamperModel]:
    """All damper models from ``data/dampers.toml``."""
    return {name: DamperModel(name=name, **vals) for name, vals in _load_toml("dampers.toml").items()}


@cache
def difficulty_levels() -> dict[str, Difficulty]:
    """All difficulty levels from ``data/difficulty.toml``."""
    out = {}
    for name, vals in _load_toml("difficulty.toml").items():
        vals = dict(vals, target_heads=tuple(vals["target_heads"]))
        out[name] = Difficulty(name=name, **vals)
    return out


def get_damper(name: str) -> DamperModel:
    models = damper_models()
    if name not in models:
        raise ValueError(f"unknown damper {name!r}: allowed {', '.join(models)}")
    return models[name]


def get_difficulty(name: str) -> Difficulty:
    levels = difficulty_levels()
    if name not in levels:
        raise ValueError(f"unknown difficulty {name!r}: allowed {', '.join(levels)}")
    return levels[name]


def bundle_sway_frequency(params: SceneParams | None = None) -> float:
    """Hz, the free lateral sway of the bundle carrying the robot (the model's first sway mode).

    Each of the four nodes (mass m) has its lateral spring k_x and, from its vertical spring of length L
    pre-tensioned by the weight T it carries, a pendulum stiffness T / L; the tensions add up to the weight
    of the nodes and of the robot (mass m_r, hung from the upper two), which sway together (stiff spacers):
    ``f = sqrt(4 k_x / (4 m + m_r) + g / L) / (2 pi)`` = 0.70 Hz with the defaults (0.50 Hz from k_x alone).
    ``tests/test_physics.py`` measures it from a free oscillation of the bundle.
    """
    p = params or SceneParams()
    b, r = p.bundle, p.robot
    m, m_r = b.node_mass, r.platform_mass + sum(r.link_masses)
    kx = b.stiffness(b.lateral_frequency)
    return math.sqrt(4.0 * kx / (4.0 * m + m_r) + GRAVITY / NODE_SPRING_LENGTH) / (2.0 * math.pi)

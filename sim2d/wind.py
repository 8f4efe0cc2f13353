"""Stochastic wind field and the aerodynamic forces of eq. 6 (Sect. 2.2.4).

The wind at the work point is a mean vector (speed U, attack angle alpha, Beaufort 0-3) plus
turbulence: first-order Gauss–Markov (Ornstein–Uhlenbeck, the Dryden low-order form) fluctuations
of the speed (std = I*U) and of the direction, with integral time scale ``time_scale``. An optional
gust front ramps the mean speed up by ``gust_factor`` for a few seconds. The field is uniform over
the ~1 m cross-section (no spatial coherence model; see docs/departures.md).

Forces follow eq. 6 at every mesh node: ``F = 0.5*rho*A*|v_r|^2 * (C_d(sigma)*e_d + C_l(sigma)*e_l)``
with the relative velocity ``v_r = wind - node velocity``, e_d along v_r and e_l = e_d rotated by
+90 deg. Applying each nodal force at its world point is the generalised force J^T F of eq. 8.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim2d.params import AIR_DENSITY

BEAUFORT_UPPER = (0.2, 1.5, 3.3, 5.4)  # m/s, upper bound of Beaufort 0, 1, 2, 3


def beaufort_speed(level: int) -> float:
    """A representative mean speed for Beaufort ``level`` (mid-band; 0 means calm)."""
    if level not in (0, 1, 2, 3):
        raise ValueError(f"Beaufort level {level!r}: allowed 0, 1, 2, 3")
    lower = 0.0 if level == 0 else BEAUFORT_UPPER[level - 1]
    return 0.0 if level == 0 else 0.5 * (lower + BEAUFORT_UPPER[level])


@dataclass(frozen=True)
class WindSpec:
    """Parameters of one episode's wind (drawn at reset)."""

    mean_speed: float  # m/s
    attack_angle: float  # rad, direction the wind blows towards, from +x
    turbulence_intensity: float = 0.2  # std(u')/U
    direction_std: float = 0.15  # rad, std of the direction fluctuation
    time_scale: float = 2.0  # s, integral time scale of the fluctuations
    gust_start: float = -1.0  # s (negative: no gust)
    gust_duration: float = 4.0  # s
    gust_factor: float = 1.4  # peak gust / mean

    def __post_init__(self) -> None:
        if not (0.0 <= self.mean_speed <= 30.0) or not math.isfinite(self.mean_speed):
            raise ValueError(f"wind mean_speed {self.mean_speed!r}: allowed 0..30 m/s")


class WindField:
    """Time-stepped wind vector at the work point (ZOH over one control step)."""

    def __init__(self, spec: WindSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self._rng = rng
        self.time = 0.0
        std_u = spec.turbulence_intensity * spec.mean_speed
        # start the OU processes in their stationary distribution
        self._du = float(rng.normal(0.0, std_u)) if std_u > 0 else 0.0
        self._dtheta = float(rng.normal(0.0, spec.direction_std)) if spec.mean_speed > 0 else 0.0
        self._coef: tuple | None = None

    def _gust(self, t: float) -> float:
        s = self.spec
        if s.gust_start < 0 or not (s.gust_start <= t <= s.gust_start + s.gust_duration):
            return 1.0
        phase = (t - s.gust_start) / s.gust_duration  # 1 - cos gust shape
        return 1.0 + (s.gust_factor - 1.0) * 0.5 * (1.0 - math.cos(2.0 * math.pi * phase))

    def _coefficients(self, dt: float) -> tuple[float, float, float, float]:
        """The OU step's a, b, std(u') and direction std for a step of ``dt`` (computed once per dt)."""
        c = getattr(self, "_coef", None)  # (absent from a WindField pickled before it)
        if c is None or c[0] != dt:
            s = self.spec
            a = math.exp(-dt / s.time_scale)
            b = math.sqrt(1.0 - a * a)
            c = self._coef = (dt, a, b, s.turbulence_intensity * s.mean_speed,
                              s.direction_std if s.mean_speed > 0 else 0.0)
        return c[1:]

    def step(self, dt: float) -> np.ndarray:
        """Advance the turbulence by ``dt`` (exact OU discretisation) and return the wind vector."""
        a, b, std_u, std_theta = self._coefficients(dt)
        n0, n1 = self._rng.standard_normal(2).tolist()
        self._du = a * self._du + b * std_u * n0
        self._dtheta = a * self._dtheta + b * std_theta * n1
        self.time += dt
        return np.array(self._velocity_f())

    def advance(self, dt: float, n: int) -> list[float]:
        """``n`` calls of :meth:`step` at once (one draw of the 2n normals: the same numbers), returning the
        wind vectors' components flattened (x0, y0, x1, y1, ...)."""
        a, b, std_u, std_theta = self._coefficients(dt)
        z = self._rng.standard_normal(2 * n).tolist()
        out = []
        for j in range(0, 2 * n, 2):
            self._du = a * self._du + b * std_u * z[j]
            self._dtheta = a * self._dtheta + b * std_theta * z[j + 1]
            self.time += dt
            out += self._velocity_f()
        return out

    def velocity(self) -> np.ndarray:
        return np.array(self._velocity_f())

    def _velocity_f(self) -> tuple[float, float]:
        s = self.spec
        t = self.time
        gust = 1.0 if s.gust_start < 0 or not (s.gust_start <= t <= s.gust_start + s.gust_duration) else self._gust(t)
        speed = max(0.0, s.mean_speed * gust + self._du)
        ang = s.attack_angle + self._dtheta
        return (speed * math.cos(ang), speed * math.sin(ang))

    def speed(self) -> float:
        return float(np.hypot(*self.velocity()))

    def state(self) -> tuple[float, float, float]:
        return (self.time, self._du, self._dtheta)


def conductor_coefficients(sigma: np.ndarray, cd: float, cl_amp: float) -> tuple[np.ndarray, np.ndarray]:
    """C_d, C_l of a stranded conductor against the attack angle sigma (near-circular: C_d const)."""
    return np.full_like(sigma, cd), cl_amp * np.sin(2.0 * sigma)


PLATE_CD_MIN = 0.1  #: C_d of a link with the flow along its axis (flat-plate-like, representative, M5)
PLATE_CD_RISE = 1.1  #: C_d rises by this to broadside flow: C_d = PLATE_CD_MIN + PLATE_CD_RISE sin^2(sigma)
PLATE_CL_AMP = 0.55  #: C_l = PLATE_CL_AMP sin(2 sigma)
PLATFORM_CD = 1.05  #: C_d of the platform box (no lift)


def plate_coefficients(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C_d, C_l of a rectangular link (flat-plate-like) against the angle sigma between flow and link axis."""
    s = np.sin(sigma)
    return PLATE_CD_MIN + PLATE_CD_RISE * s * s, PLATE_CL_AMP * np.sin(2.0 * sigma)


def aero_forces(v_rel: np.ndarray, area: np.ndarray, cd: np.ndarray, cl: np.ndarray, rho: float = AIR_DENSITY) -> np.ndarray:
    """Eq. 6 for N nodes: ``v_rel`` (N, 2) relative velocity, ``area`` (N,), coefficients (N,) -> (N, 2) force."""
    speed = np.hypot(v_rel[:, 0], v_rel[:, 1])
    q = 0.5 * rho * area * speed  # times |v_r| * e_d = v_r below
    fd = (q * cd)[:, None] * v_rel
    e_l = np.stack([-v_rel[:, 1], v_rel[:, 0]], axis=1)  # e_d rotated +90 deg, times |v_r|
    fl = (q * cl)[:, None] * e_l
    return fd + fl

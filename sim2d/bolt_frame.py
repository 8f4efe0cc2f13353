"""The local approach in the bolt's frame (departure A22): what the policy sees and what it commands.

The paper's local approach policy observes world-frame errors and outputs joint torques (Sect. 2.2.2,
3.3.3). With that interface our DDPG does not learn the approach (results/learning/README.md): near the
head the socket must be on the bolt axis within the engagement tolerance, a boundary that in world
coordinates is a product of two inputs (the tool error vector and the axis direction) and that four
joint torques reach only in a coordinated, pose-dependent mix. ``LocalApproachEnv(frame="bolt")``
expresses both sides in the frame of the target bolt:

* **observation**: the tool error to the head r_t* - r_t (the vector of Table 1's M_tp indicator) as
  (along the outward bolt axis, across it), the across-axis part and the signed posture error e_ta of
  M_ta observed :data:`BOLT_FRAME_GAIN` times larger, so that the engagement funnel (±6 mm,
  ±0.075 rad near the head) spans about one normalised input unit instead of a fifth of one;
* **action**: a tool twist in [-1, 1]^3, the tip's velocity along the bolt axis (positive: towards the
  head) and across it, times :data:`TOOL_SPEED` m/s, and the tool's turn rate times :data:`TOOL_TURN_RATE`
  rad/s. A resolved-rate layer (the planar arm's Jacobian, base joint held) turns it into shoulder,
  elbow and wrist rates, and the damped joints (u = b * rate, :class:`sim2d.params.RobotParams`) into
  torques, scaled down together when one would exceed the approach's half-scale limits.

Everything else (Table 1's other indicators, the wind disturbance, eq. 14's reward, the collision rule,
the torque limits) is unchanged.
"""
from __future__ import annotations

import numpy as np

from sim2d.params import RobotParams
from sim2d.tasks import INDICATOR_SLICES

BOLT_FRAME_GAIN = 5.0  #: across-axis offset and posture error observed this many times larger
TOOL_SPEED = 0.1  #: m/s, tip speed along or across the bolt axis at action 1
TOOL_TURN_RATE = 0.5  #: rad/s, tool turn rate at action 1

_TOOL_ERROR = INDICATOR_SLICES["M_tp_a"].start + 1  #: first element of r_t* - r_t in the full state vector
_POSTURE_ERROR = INDICATOR_SLICES["M_ta"].start + 1  #: the signed e_t* - e_t


def to_bolt_frame(full_state: np.ndarray, axis_out: np.ndarray, gain: float = BOLT_FRAME_GAIN) -> np.ndarray:
    """Rotate the full Table 1 vector's tool error into the bolt's frame, in place (see the module doc).

    ``full_state`` is the float64 vector of :meth:`sim2d.episode.Episode.full_state` (disturbance
    included); ``axis_out`` the unit outward bolt axis. Returns ``full_state``.
    """
    i = _TOOL_ERROR
    vx, vy = float(full_state[i]), float(full_state[i + 1])
    ax, ay = float(axis_out[0]), float(axis_out[1])
    full_state[i], full_state[i + 1] = vx * ax + vy * ay, gain * (vx * ay - vy * ax)
    full_state[_POSTURE_ERROR] *= gain
    return full_state


def observe_in_bolt_frame(episode, rng, index: np.ndarray) -> np.ndarray:
    """``episode.observation(rng, index)`` with the tool error in the target bolt's frame (:func:`to_bolt_frame`)."""
    axis = episode.targets().axis_out
    return episode.observation(rng, index, lambda x: to_bolt_frame(x, axis))


def episode_twist_torques(episode, action: np.ndarray, torque_bounds: np.ndarray, speed: float = TOOL_SPEED,
                          turn_rate: float = TOOL_TURN_RATE) -> np.ndarray:
    """:func:`tool_twist_torques` at the episode's current arm pose, about the target bolt's current axis."""
    state = episode.state
    axis = episode.world.damper_now(episode.world.target).axis_out
    return tool_twist_torques(action, state.q, float(state.platform[2]), axis, episode.params.robot, torque_bounds,
                              speed, turn_rate)


def tool_twist_torques(action: np.ndarray, q: np.ndarray, platform_angle: float, axis_out: np.ndarray,
                       robot: RobotParams, torque_bounds: np.ndarray, speed: float = TOOL_SPEED,
                       turn_rate: float = TOOL_TURN_RATE) -> np.ndarray:
    """Joint torques for the tool twist ``action`` (see the module doc) at joint angles ``q``.

    ``action`` is clipped to [-1, 1] (NaN -> 0) and scaled by ``speed`` (m/s) and ``turn_rate`` (rad/s).
    The shoulder, elbow and wrist rates are the least-squares solution of J(q) rates = (v_x, v_y, omega)
    for the planar chain, the base joint is held; torques ``b * rate`` are scaled by one common factor if
    any exceeds ``torque_bounds``.
    """
    axis = np.asarray(axis_out, dtype=float)
    across = np.array([-axis[1], axis[0]])
    a = np.clip(np.nan_to_num(np.asarray(action, dtype=float)), -1.0, 1.0)
    want = np.array([*(speed * (-a[0] * axis + a[1] * across)), turn_rate * a[2]])
    theta = float(platform_angle) + np.cumsum(q)  # absolute link angles of the planar chain
    lengths = np.array(robot.link_lengths)
    jac = np.zeros((3, 3))
    for col, j in enumerate((1, 2, 3)):
        jac[0, col] = -np.sum(lengths[j:] * np.sin(theta[j:]))
        jac[1, col] = np.sum(lengths[j:] * np.cos(theta[j:]))
        jac[2, col] = 1.0
    rates = np.concatenate([[0.0], np.linalg.lstsq(jac, want, rcond=None)[0]])
    torque = rates * np.array(robot.joint_damping)
    over = float(np.max(np.abs(torque) / torque_bounds))
    return torque / over if over > 1.0 else torque

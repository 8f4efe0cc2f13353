"""Targets, errors (eq. 10-11), error metrics, rewards (eq. 12-15) and the state indicators of Table 1.

The three operation sub-tasks share one scene and differ in their sub-goal:

* ``global`` (eq. 13): bring the wrist and the tool tip to a stand-off pose in front of the bolt
  head, on its axis, ``standoff`` metres out, without collision;
* ``approach`` (eq. 14): bring the tool tip onto the bolt head with the tool axis on the bolt axis;
* ``tighten`` (eq. 15): feed the socket along the bolt axis, coaxially, until the bolt is screwed
  to the bottom.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sim2d.geometry import ArmPose, DamperGeometry, _coax_err, _frozen, _wrap, coaxiality_error, wrap_angle
from sim2d.params import RewardWeights, RobotParams, TaskThresholds

SUBTASKS = ("global", "approach", "tighten")  #: the one definition of the sub-policies, in eq. 9's order -1, 0, 1


@dataclass(frozen=True)
class Targets:
    """Desired poses r_w*, r_t*, e_t* of eq. 10 for every sub-task at one instant."""

    standoff_tip: np.ndarray
    standoff_wrist: np.ndarray
    head: np.ndarray  #: current bolt head point
    bottom: np.ndarray  #: where the head is when screwed to the bottom
    tool_angle: float  #: e_t*: the tool points into the bolt, along -axis_out
    axis_l: np.ndarray  #: r_tl*: desired left key point (defines the bolt axis line with r_tr*)
    axis_r: np.ndarray  #: r_tr*: desired right key point (= head)
    axis_out: np.ndarray


def targets(damper: DamperGeometry, progress: float, robot: RobotParams, th: TaskThresholds) -> Targets:
    head = damper.head_at(progress)
    axis = damper.axis_out
    standoff_tip = damper.bolt_head + th.standoff * axis
    return Targets(
        standoff_tip=standoff_tip,
        standoff_wrist=standoff_tip + robot.link_lengths[3] * axis,
        head=head,
        bottom=damper.head_at(1.0),
        tool_angle=math.atan2(-axis[1], -axis[0]),
        axis_l=head + robot.tool_length * axis,
        axis_r=head,
        axis_out=axis,
    )


@dataclass(frozen=True)
class Errors:
    """Eq. 10-11 for the current pose (vectors point from the tool to its target)."""

    e_wp: np.ndarray  #: r_w* - r_w (stand-off wrist)
    e_tp_standoff: np.ndarray
    e_tp_head: np.ndarray
    e_tp_bottom: np.ndarray
    e_ta: float  #: signed e_t* - e_t, wrapped
    eps_tc: float  #: eq. 11

    @cached_property
    def eps_wp(self) -> float:
        return float(math.hypot(*self.e_wp))

    @cached_property
    def eps_tp_standoff(self) -> float:
        return float(math.hypot(*self.e_tp_standoff))

    @cached_property
    def eps_tp_head(self) -> float:
        return float(math.hypot(*self.e_tp_head))

    @cached_property
    def eps_tp_bottom(self) -> float:
        return float(math.hypot(*self.e_tp_bottom))

    @property
    def eps_ta(self) -> float:
        return abs(self.e_ta)


def errors(pose: ArmPose, t: Targets, seated: bool = False) -> Errors:
    """Eq. 10-11 (the readable reference of :func:`_evaluate`, tested equal to it). ``seated``
    (``tightening="spin"``, A26): eq. 15's tip error to the screwed-down head is measured from the tip moved
    back onto the current head when it lies beyond it."""
    tip_for_bottom = pose.tool_tip
    past = float((t.head - pose.tool_tip) @ t.axis_out)
    if seated and past > 0.0:
        tip_for_bottom = pose.tool_tip + past * t.axis_out
    return Errors(
        e_wp=t.standoff_wrist - pose.wrist,
        e_tp_standoff=t.standoff_tip - pose.tool_tip,
        e_tp_head=t.head - pose.tool_tip,
        e_tp_bottom=t.bottom - tip_for_bottom,
        e_ta=float(wrap_angle(t.tool_angle - pose.tool_angle)),
        eps_tc=coaxiality_error(pose.tool_left, pose.tool_tip, t.axis_l, t.axis_r),
    )


def metr(eps: float, scale: float) -> float:
    """Error metric M = metr(eps) of Sect. 3.3: exp(-eps/scale), bounded in (0, 1], decreasing."""
    return math.exp(-eps / scale)


@dataclass(frozen=True)
class Metrics:
    m_wp: float
    m_tp_global: float
    m_tp_local: float  #: to the bolt head
    m_tp_bottom: float
    m_ta: float
    m_tc: float


def metrics(e: Errors, th: TaskThresholds) -> Metrics:
    return Metrics(
        m_wp=metr(e.eps_wp, th.metric_scale_wp),
        m_tp_global=metr(e.eps_tp_standoff, th.metric_scale_tp_global),
        m_tp_local=metr(e.eps_tp_head, th.metric_scale_tp_local),
        m_tp_bottom=metr(e.eps_tp_bottom, th.metric_scale_tp_local),
        m_ta=metr(e.eps_ta, th.metric_scale_ta),
        m_tc=metr(e.eps_tc, th.metric_scale_tc),
    )


def _xy(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(v[0]), float(v[1])]


def evaluate(pose: ArmPose, damper: DamperGeometry, progress: float, robot: RobotParams,
             th: TaskThresholds) -> tuple[Targets, Errors, Metrics, list[float]]:
    """``targets``, ``errors`` and ``metrics`` in one pass on plain floats (the same operations in the
    same order as those functions, so the same numbers), plus the Table 1 entries from ``D`` on
    (see :data:`INDICATORS`) as floats, for :func:`full_state`-style vectors."""
    bhx, bhy = _xy(damper.bolt_head)
    bx, by = _xy(pose.base)
    wx, wy = _xy(pose.wrist)
    px, py = _xy(pose.tool_tip)
    lx, ly = _xy(pose.tool_left)
    return _evaluate(bx, by, wx, wy, px, py, lx, ly, pose.tool_angle, bhx, bhy, damper.axis_out, damper.travel,
                     progress, robot, th)


def _evaluate(bx: float, by: float, wx: float, wy: float, px: float, py: float, lx: float, ly: float,
              pose_angle: float, bhx: float, bhy: float, axis: np.ndarray, travel: float, progress: float,
              robot: RobotParams, th: TaskThresholds, seated: bool = False) -> tuple[Targets, Errors, Metrics, list[float]]:
    """:func:`evaluate` on floats: arm base, wrist, tool tip and tool-left points, tool angle, and the
    target's bolt head (loose), axis and travel.

    ``seated`` (``tightening="spin"``, A26): the socket cannot pass the head it sits on, so eq. 15's tip
    error to the screwed-down head is measured from the tip moved back onto the current head when it lies
    beyond it (the scene's shapes are sensors and let it pass): pushing does not look like tightening."""
    ax, ay = _xy(axis)
    advance = progress * travel
    hx, hy = bhx - advance * ax, bhy - advance * ay
    stx, sty = bhx + th.standoff * ax, bhy + th.standoff * ay
    l3, tl = robot.link_lengths[3], robot.tool_length
    swx, swy = stx + l3 * ax, sty + l3 * ay
    btx, bty = bhx - (1.0 * travel) * ax, bhy - (1.0 * travel) * ay
    tool_angle = math.atan2(-ay, -ax)
    alx, aly = hx + tl * ax, hy + tl * ay
    t = _frozen(_FloatTargets, tool_angle=tool_angle, axis_out=axis,
                _xy={"standoff_tip": (stx, sty), "standoff_wrist": (swx, swy), "head": (hx, hy),
                     "bottom": (btx, bty), "axis_l": (alx, aly)})
    e_wp = (swx - wx, swy - wy)
    e_st = (stx - px, sty - py)
    e_hd = (hx - px, hy - py)
    e_bt = (btx - px, bty - py)
    if seated:
        past = (hx - px) * ax + (hy - py) * ay  # how far the tip lies beyond the current head
        if past > 0.0:
            e_bt = (btx - (px + past * ax), bty - (py + past * ay))
    e_ta = _wrap(tool_angle - pose_angle)
    eps_tc = _coax_err(lx, ly, px, py, alx, aly, hx, hy)
    eps_wp, eps_st, eps_hd, eps_bt = math.hypot(*e_wp), math.hypot(*e_st), math.hypot(*e_hd), math.hypot(*e_bt)
    # the cached norms are pre-filled (math.hypot of the same doubles as the properties)
    e = _frozen(_FloatErrors, e_ta=e_ta, eps_tc=eps_tc, eps_wp=eps_wp, eps_tp_standoff=eps_st,
                eps_tp_head=eps_hd, eps_tp_bottom=eps_bt,
                _xy={"e_wp": e_wp, "e_tp_standoff": e_st, "e_tp_head": e_hd, "e_tp_bottom": e_bt})
    m = _frozen(Metrics, 
        m_wp=metr(eps_wp, th.metric_scale_wp),
        m_tp_global=metr(eps_st, th.metric_scale_tp_global),
        m_tp_local=metr(eps_hd, th.metric_scale_tp_local),
        m_tp_bottom=metr(eps_bt, th.metric_scale_tp_local),
        m_ta=metr(abs(e_ta), th.metric_scale_ta),
        m_tc=metr(eps_tc, th.metric_scale_tc),
    )
    tail = [hx - bx, hy - by, ax, ay, m.m_wp, *e_wp, m.m_tp_global, *e_st, m.m_tp_local, *e_hd,
            m.m_ta, e_ta, m.m_tc, m.m_tp_bottom, progress]
    return t, e, m, tail


class _FloatTargets(Targets):
    """The :class:`Targets` of :func:`_evaluate`: its points are kept as float pairs and become arrays when
    first read (a step reads few of them); ``axis_r`` is ``head``, as in :func:`targets`."""

    def __getattr__(self, name: str):
        xy = self.__dict__.get("_xy")
        if xy is None or (name not in xy and name != "axis_r"):
            raise AttributeError(name)
        value = self.head if name == "axis_r" else np.array(xy[name])
        self.__dict__[name] = value
        return value


class _FloatErrors(Errors):
    """The :class:`Errors` of :func:`_evaluate`: its vectors are kept as float pairs and become arrays when
    first read."""

    def __getattr__(self, name: str):
        xy = self.__dict__.get("_xy")
        if xy is None or name not in xy:
            raise AttributeError(name)
        value = self.__dict__[name] = np.array(xy[name])
        return value


def subgoal_reached(task: str, e: Errors, progress: float, th: TaskThresholds) -> bool:
    if task == "global":
        return e.eps_tp_standoff < th.global_tool_tol and e.eps_wp < th.global_wrist_tol
    if task == "approach":
        return e.eps_tp_head < th.approach_pos_tol and e.eps_ta < th.approach_ang_tol
    if task == "tighten":
        return progress >= 1.0 - 1e-9
    raise ValueError(f"unknown sub-task {task!r}: allowed {SUBTASKS}")


def dense_reward(task: str, e: Errors, m: Metrics, th: TaskThresholds, w: RewardWeights) -> float:
    """The 'exploration and trial' / 'sub-goal approach' branches of eq. 13-15."""
    if task == "global":  # eq. 13: full weight near the sub-goal, half further away
        r = w.a_g * m.m_wp + w.b_g * m.m_tp_global
        return r if e.eps_tp_standoff < th.global_near else 0.5 * r
    if task == "approach":  # eq. 14
        return w.a_a * m.m_tp_local + w.b_a * m.m_ta
    if task == "tighten":  # eq. 15
        return w.a_t * m.m_tp_bottom + w.b_t * m.m_tc
    raise ValueError(f"unknown sub-task {task!r}: allowed {SUBTASKS}")


def terminal_reward(outcome: str, w: RewardWeights) -> float:
    """The terminal branches of eq. 12-15: ``w.completion`` (+100) when the (sub-)goal is reached
    (``outcome="completion"``), ``w.collision`` (-200) on a collision (``outcome="collision"``)."""
    if outcome == "completion":
        return w.completion
    if outcome == "collision":
        return w.collision
    raise ValueError(f"unknown terminal outcome {outcome!r}: allowed 'completion', 'collision'")


JOINTS = 4  #: the arm's joints (base, shoulder, elbow, wrist), the size of eq. 12's u


def mean_normalised_effort(effort: float) -> float:
    """Eq. 12's u^T u per joint for one control step: ``effort`` is the sum over the joints of
    (u_i / u_limit_i)^2 (:attr:`sim2d.episode.StepReport.effort`), so the result lies in [0, 1]."""
    return effort / JOINTS  # a power of two, so c * (e / 4) == (c * e) / 4 bit for bit


def effort_penalty(effort: float, w: RewardWeights) -> float:
    """Eq. 12's ``c_m u^T u`` term for one control step's summed normalised effort ``effort``."""
    return w.c_m * mean_normalised_effort(effort)


def master_reward(e: Errors, m: Metrics, effort: float, th: TaskThresholds, w: RewardWeights) -> float:
    """Eq. 12 (no terminal branches, see :func:`terminal_reward`): 'final goal approach' near the bolt,
    else 'exploration'.

    ``effort`` is :func:`mean_normalised_effort` averaged over the decision period.
    """
    m_tp = metr(e.eps_tp_head, th.metric_scale_tp_global)
    if e.eps_tp_head < th.global_near:
        return w.a_m * m_tp + w.b_m * m.m_tc - w.c_m * effort
    return w.a_m * m_tp + w.b_m * m.m_ta - w.c_m * effort


# --------------------------------------------------------------------------- Table 1 indicators

#: (name, size, meaning) of every observed indicator, in the order of the full state vector.
INDICATORS: tuple[tuple[str, int, str], ...] = (
    ("P_m", 3, "platform pose offset from rest: x, y (m), angle (rad)"),
    ("V_m", 3, "platform velocity: vx, vy (m/s), omega (rad/s)"),
    ("P_j", 4, "joint positions P_b, P_s, P_e, P_w (rad)"),
    ("V_j", 4, "joint velocities V_b, V_s, V_e, V_w (rad/s)"),
    ("C", 8, "sub-conductor mesh node offsets from rest C_x#, C_y# (m), nodes 0-3"),
    ("D", 4, "target bolt head relative to the arm base (m) and bolt axis direction"),
    ("M_wp", 3, "M_wp and the wrist error vector r_w* - r_w (m) (global stand-off)"),
    ("M_tp_g", 3, "M_tp and r_t* - r_t (m) to the stand-off point (global)"),
    ("M_tp_a", 3, "M_tp and r_t* - r_t (m) to the bolt head (approach)"),
    ("M_ta", 2, "M_ta and the signed posture error e_t* - e_t (rad)"),
    ("M_tc", 1, "M_tc, the coaxiality metric of eq. 11"),
    ("M_tp_t", 2, "M_tp to the screwed-down head, and the tightening progress (0-1)"),
)

#: which indicators each policy observes (Table 1; C_z# has no meaning in the plane and is dropped)
POLICY_INDICATORS: dict[str, tuple[str, ...]] = {
    "global": ("P_m", "P_j", "C", "D", "M_wp", "M_tp_g"),
    "approach": ("P_m", "V_m", "P_j", "V_j", "C", "D", "M_tp_a", "M_ta"),
    "tighten": ("P_m", "V_m", "P_j", "V_j", "C", "D", "M_tp_a", "M_tc", "M_tp_t"),
    "master": tuple(name for name, _, _ in INDICATORS),
    "single": tuple(name for name, _, _ in INDICATORS),
}


def _slices() -> dict[str, slice]:
    out, i = {}, 0
    for name, size, _ in INDICATORS:
        out[name] = slice(i, i + size)
        i += size
    return out


INDICATOR_SLICES = _slices()
FULL_SIZE = sum(size for _, size, _ in INDICATORS)


#: indicators a policy observes beyond Table 1 in the bolt-frame interface (A22, A26): the tightening policy
#: commands a turn rate, so it sees the signed posture error the approach policy sees
BOLT_FRAME_EXTRA: dict[str, tuple[str, ...]] = {"tighten": ("M_ta",)}


def policy_index(policy: str, extra: tuple[str, ...] = ()) -> np.ndarray:
    """Indices into the full state vector for ``policy``'s observation (Table 1), then ``extra`` indicators."""
    names = POLICY_INDICATORS[policy] + tuple(extra)
    return np.concatenate([np.arange(INDICATOR_SLICES[n].start, INDICATOR_SLICES[n].stop) for n in names])


def full_state(platform_off: np.ndarray, platform_vel: np.ndarray, q: np.ndarray, qd: np.ndarray,
               cond_off: np.ndarray, base: np.ndarray, t: Targets, e: Errors, m: Metrics,
               progress: float) -> np.ndarray:
    """All 17 indicator groups of Table 1 as one float vector (see :data:`INDICATORS`)."""
    return np.concatenate([
        platform_off, platform_vel, q, qd, cond_off.ravel(),
        t.head - base, t.axis_out,
        [m.m_wp], e.e_wp, [m.m_tp_global], e.e_tp_standoff, [m.m_tp_local], e.e_tp_head,
        [m.m_ta, e.e_ta], [m.m_tc], [m.m_tp_bottom, progress],
    ])

"""Planar kinematics and geometric collision tests of the robot / bundle / damper scene.

This module is pure numpy and knows nothing of pymunk: the planners (scripted controller, RRT
expert) use it to check configurations before the simulator ever moves, and the tests check that it
agrees with the simulator's own contact detection.

Joint vector ``q = (base, shoulder, elbow, wrist)``, all revolute and relative: each link's absolute
angle is the platform angle plus the joint angles up to it (0 rad points along the platform's +x).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim2d.params import BundleParams, DamperModel, RobotParams

HEADS = ("inward", "outward")


def _frozen(cls, **fields):
    """An instance of the frozen dataclass ``cls`` with ``fields`` set, without the per-field
    ``object.__setattr__`` of the generated ``__init__`` (hot path; no ``__post_init__`` here)."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


@dataclass(frozen=True)
class ArmPose:
    """World-frame points of the arm for one configuration (eq. 10-11 use wrist, tool and key points)."""

    base: np.ndarray
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    tool_left: np.ndarray  #: key point at the back of the socket wrench ("left" end, eq. 11)
    tool_tip: np.ndarray  #: key point at the socket mouth ("right" end); r_t of eq. 10
    tool_angle: float  #: absolute orientation e_t of the tool axis (rad)

    def chain(self) -> np.ndarray:
        return np.stack([self.base, self.shoulder, self.elbow, self.wrist, self.tool_tip])


def base_point(platform: np.ndarray, robot: RobotParams) -> np.ndarray:
    px, py, pa = float(platform[0]), float(platform[1]), float(platform[2])
    return np.array([px - math.sin(pa) * robot.base_mount, py + math.cos(pa) * robot.base_mount])


def arm_chain(q, platform, robot: RobotParams) -> tuple[list[tuple[float, float]], tuple[float, float], float]:
    """:func:`forward_kinematics` on floats: the points base..tool tip, the tool-left point and
    the tool angle."""
    px, py, angle = float(platform[0]), float(platform[1]), float(platform[2])
    bm = robot.base_mount
    x, y = px - math.sin(angle) * bm, py + math.cos(angle) * bm  # base_point
    points = [(x, y)]
    for k in range(4):
        angle += float(q[k])
        length = robot.link_lengths[k]
        x, y = x + length * math.cos(angle), y + length * math.sin(angle)
        points.append((x, y))
    l3, tl = robot.link_lengths[3], robot.tool_length
    (wx, wy), (tx, ty) = points[3], points[4]
    dx, dy = (tx - wx) / l3, (ty - wy) / l3
    return points, (tx - tl * dx, ty - tl * dy), angle


def forward_kinematics(q: np.ndarray, platform: np.ndarray, robot: RobotParams) -> ArmPose:
    """Arm points for joints ``q`` and platform pose ``(x, y, angle)``."""
    points, tool_left, angle = arm_chain(q, platform, robot)
    base, shoulder, elbow, wrist, tip = (np.array(p) for p in points)
    return _frozen(ArmPose, base=base, shoulder=shoulder, elbow=elbow, wrist=wrist,
                   tool_left=np.array(tool_left), tool_tip=tip, tool_angle=angle)


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def inverse_kinematics(
    tip: np.ndarray, tool_angle: float, platform: np.ndarray, robot: RobotParams, base_angle: float
) -> list[np.ndarray]:
    """Joint solutions (0, 1 or 2 elbow branches) putting the tool tip at ``tip`` along ``tool_angle``,
    for a given relative base angle."""
    l0, l1, l2, l3 = robot.link_lengths
    px, py, pa = float(platform[0]), float(platform[1]), float(platform[2])
    base_angle = float(base_angle)
    tool_angle = float(tool_angle)
    wx, wy = float(tip[0]) - l3 * math.cos(tool_angle), float(tip[1]) - l3 * math.sin(tool_angle)
    a0 = pa + base_angle
    bm = robot.base_mount
    sx, sy = (px - math.sin(pa) * bm) + l0 * math.cos(a0), (py + math.cos(pa) * bm) + l0 * math.sin(a0)
    d = np.array((wx - sx, wy - sy))
    r2 = float(d @ d)  # numpy's dot (its rounding differs from x*x + y*y)
    cos_e = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if abs(cos_e) > 1.0:
        return []
    dx, dy = d.tolist()
    lo0, lo1, lo2, lo3 = robot.joint_lower
    hi0, hi1, hi2, hi3 = robot.joint_upper
    if not (base_angle >= lo0 - 1e-9 and base_angle <= hi0 + 1e-9):  # the same for both branches
        return []
    heading = math.atan2(dy, dx)
    acos_e = math.acos(cos_e)
    sols = []
    for sign in (1.0, -1.0):
        q2 = sign * acos_e
        a1 = heading - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
        q1 = _wrap(a1 - a0)
        q3 = _wrap(tool_angle - a1 - q2)
        if (q1 >= lo1 - 1e-9 and q2 >= lo2 - 1e-9 and q3 >= lo3 - 1e-9
                and q1 <= hi1 + 1e-9 and q2 <= hi2 + 1e-9 and q3 <= hi3 + 1e-9):
            sols.append(np.array((base_angle, q1, q2, q3)))
    return sols


def trace_path(prev: dict[int, int], end: int, nodes: list[np.ndarray]) -> list[np.ndarray]:
    """Joint-space waypoints from a shortest-path search's root to node ``end``, by the search's predecessor
    map ``prev`` (the planners of :mod:`sim2d.scripted` and :mod:`agents.expert.planner`)."""
    path = [nodes[end]]
    while end in prev:
        end = prev[end]
        path.append(nodes[end])
    return path[::-1]


def within_limits(q: np.ndarray, robot: RobotParams) -> bool:
    return bool(np.all(q >= np.asarray(robot.joint_lower) - 1e-9) and np.all(q <= np.asarray(robot.joint_upper) + 1e-9))


# --------------------------------------------------------------------------- scene geometry


@dataclass(frozen=True)
class DamperGeometry:
    """One damper in world coordinates (follows its sub-conductor; it does not rotate)."""

    conductor: int
    head: str  #: "inward" | "outward"
    clamp: np.ndarray  #: (4, 2) polygon
    weight: np.ndarray  #: (4, 2) polygon
    bolt_root: np.ndarray  #: bolt axis point at the clamp face
    bolt_head: np.ndarray  #: initial bolt head point (loose bolt)
    axis_out: np.ndarray  #: unit vector from the clamp towards the head
    bolt_radius: float
    travel: float

    def head_at(self, progress: float) -> np.ndarray:
        """Head point after ``progress`` (0..1) of the tightening travel."""
        return self.bolt_head - progress * self.travel * self.axis_out


def _box(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def damper_geometry(conductor: int, centre: np.ndarray, head: str, model: DamperModel) -> DamperGeometry:
    """Clamp, hammer weight and bolt of ``model`` hanging under the conductor at ``centre``."""
    if head not in HEADS:
        raise ValueError(f"head {head!r}: allowed {HEADS}")
    cx, cy = float(centre[0]), float(centre[1])
    side = 1.0 if cx >= 0 else -1.0  # which side of the bundle the conductor is on
    sign = -side if head == "inward" else side
    w = 0.5 * model.clamp_width
    clamp = _box(cx - w, cx + w, cy - model.clamp_depth, cy)
    ww = 0.5 * model.weight_width
    top = cy - model.clamp_depth - model.weight_gap
    weight = _box(cx - ww, cx + ww, top - model.weight_height, top)
    axis = np.array([sign, 0.0])
    root = np.array([cx + sign * w, cy - model.bolt_y])
    head_pt = root + model.head_protrusion * axis
    return DamperGeometry(conductor, head, clamp, weight, root, head_pt, axis, model.bolt_radius, model.bolt_travel)


@dataclass(frozen=True)
class SceneGeometry:
    """The obstacles at one instant: conductor circles, damper polygons, bolt capsules, platform."""

    conductors: np.ndarray  #: (4, 2)
    conductor_radius: float
    dampers: tuple[DamperGeometry, ...]
    target: int  #: index into ``dampers``
    platform: np.ndarray  #: (x, y, angle)
    bolt_progress: float = 0.0

    def target_damper(self) -> DamperGeometry:
        return self.dampers[self.target]


def platform_polygon(platform: np.ndarray, robot: RobotParams) -> np.ndarray:
    w, h = 0.5 * robot.platform_size[0], 0.5 * robot.platform_size[1]
    local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    c, s = math.cos(platform[2]), math.sin(platform[2])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + platform[:2]


# The primitives below work on plain floats: for 2-D points, scalar Python is ~20x faster than
# numpy's per-call overhead, and the planners call them hundreds of thousands of times.


def _point_seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = bx - ax, by - ay
    denom = dx * dx + dy * dy
    t = 0.0 if denom <= 1e-18 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / denom))
    ex, ey = px - (ax + t * dx), py - (ay + t * dy)
    return math.sqrt(ex * ex + ey * ey)


def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


def _seg_dist(ax, ay, bx, by, cx, cy, dx, dy) -> float:
    # the crossing test and the four point-segment distances of _cross / _point_seg_dist, inlined
    # (same operations; the square root is taken once, of the smallest square: sqrt is monotonic)
    abx, aby = bx - ax, by - ay
    cdx, cdy = dx - cx, dy - cy
    acx, acy = cx - ax, cy - ay
    adx, ady = dx - ax, dy - ay
    cax, cay = ax - cx, ay - cy
    cbx, cby = bx - cx, by - cy
    if ((abx * acy - aby * acx) * (abx * ady - aby * adx) < 0
            and (cdx * cay - cdy * cax) * (cdx * cby - cdy * cbx) < 0):
        return 0.0
    den = abx * abx + aby * aby
    if den <= 1e-18:
        t1 = t2 = 0.0
    else:
        t1 = (acx * abx + acy * aby) / den
        t1 = t1 if t1 < 1.0 else 1.0  # max(0, min(1, t)), NaN included
        t1 = t1 if t1 > 0.0 else 0.0
        t2 = (adx * abx + ady * aby) / den
        t2 = t2 if t2 < 1.0 else 1.0  # max(0, min(1, t)), NaN included
        t2 = t2 if t2 > 0.0 else 0.0
    ex, ey = cx - (ax + t1 * abx), cy - (ay + t1 * aby)
    best = ex * ex + ey * ey
    ex, ey = dx - (ax + t2 * abx), dy - (ay + t2 * aby)
    d2 = ex * ex + ey * ey
    if d2 < best:
        best = d2
    den = cdx * cdx + cdy * cdy
    if den <= 1e-18:
        t1 = t2 = 0.0
    else:
        t1 = (cax * cdx + cay * cdy) / den
        t1 = t1 if t1 < 1.0 else 1.0  # max(0, min(1, t)), NaN included
        t1 = t1 if t1 > 0.0 else 0.0
        t2 = (cbx * cdx + cby * cdy) / den
        t2 = t2 if t2 < 1.0 else 1.0  # max(0, min(1, t)), NaN included
        t2 = t2 if t2 > 0.0 else 0.0
    ex, ey = ax - (cx + t1 * cdx), ay - (cy + t1 * cdy)
    d2 = ex * ex + ey * ey
    if d2 < best:
        best = d2
    ex, ey = bx - (cx + t2 * cdx), by - (cy + t2 * cdy)
    d2 = ex * ex + ey * ey
    if d2 < best:
        best = d2
    return math.sqrt(best)


def segment_distance(a, b, c, d) -> float:
    """Distance between segments a-b and c-d (0 when they cross)."""
    return _seg_dist(float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                     float(c[0]), float(c[1]), float(d[0]), float(d[1]))


def _point_in_poly(x: float, y: float, poly: list[tuple[float, float]]) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < (x1 - x0) * (y - y0) / (y1 - y0) + x0:
            inside = not inside
    return inside


def _capsule_poly_dist(ax, ay, bx, by, poly: list[tuple[float, float]]) -> float:
    if _point_in_poly(ax, ay, poly) or _point_in_poly(bx, by, poly):
        return 0.0
    n = len(poly)
    return min(_seg_dist(ax, ay, bx, by, *poly[i], *poly[(i + 1) % n]) for i in range(n))


def capsule_polygon_dist(a, b, poly) -> float:
    """Distance between segment a-b and a convex polygon (0 when they overlap)."""
    return _capsule_poly_dist(float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                              [(float(x), float(y)) for x, y in poly])


def robot_capsules(pose: ArmPose, robot: RobotParams) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    r = robot.link_radius
    return {
        "base_link": (pose.base, pose.shoulder, r),
        "upper_arm": (pose.shoulder, pose.elbow, r),
        "forearm": (pose.elbow, pose.wrist, r),
        "wrist_link": (pose.wrist, pose.tool_left, r),
        "tool": (pose.tool_left, pose.tool_tip, robot.tool_radius),
    }


def _wrap(a: float) -> float:
    """:func:`wrap_angle` of one float (Python's float % rounds exactly as numpy's)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def socket_engaged(tlx: float, tly: float, tipx: float, tipy: float, tool_angle: float, bhx: float, bhy: float,
                   ax: float, ay: float, advance: float, tool_length: float, coax_tol: float, ang_tol: float) -> bool:
    """True when the socket (tool-left point, tip, angle) is coaxial with the bolt (eq. 11) and aligned, so
    it may slide over the head; on plain floats, with the bolt head, its axis and ``advance`` = progress * travel."""
    hx, hy = bhx - advance * ax, bhy - advance * ay  # DamperGeometry.head_at
    eps_tc = _coax_err(tlx, tly, tipx, tipy, hx + tool_length * ax, hy + tool_length * ay, hx, hy)
    if not eps_tc < coax_tol:
        return False
    return abs(_wrap(tool_angle - math.atan2(-ay, -ax))) < ang_tol


def collisions(pose: ArmPose, scene: SceneGeometry, robot: RobotParams, *, margin: float = 0.0,
               coax_tol: float = 0.006, ang_tol: float = 0.15) -> list[str]:
    """Names of all contacts of the arm with the scene and itself (empty list: collision-free).

    Checked pairs: every link against conductors, damper clamps and weights, and bolts (the tool
    against the target bolt only when it is not engaged, i.e. not coaxial); the upper arm, forearm,
    wrist link and tool against the platform; every pair of non-adjacent links.
    """
    return _collisions(_float_capsules(pose, robot), float(pose.tool_angle), scene, robot, margin, coax_tol, ang_tol,
                       False)


def collides(pose: ArmPose, scene: SceneGeometry, robot: RobotParams, *, margin: float = 0.0,
             coax_tol: float = 0.006, ang_tol: float = 0.15) -> bool:
    """``bool(collisions(...))``, stopping at the first contact."""
    return bool(_collisions(_float_capsules(pose, robot), float(pose.tool_angle), scene, robot, margin, coax_tol,
                            ang_tol, True))


def _float_capsules(pose: ArmPose, robot: RobotParams) -> dict[str, tuple[float, float, float, float, float]]:
    """:func:`robot_capsules` as (ax, ay, bx, by, radius) floats, the form :func:`_collisions` reads."""
    return {name: (float(a[0]), float(a[1]), float(b[0]), float(b[1]), r)
            for name, (a, b, r) in robot_capsules(pose, robot).items()}


def chain_collides(points: list[tuple[float, float]], tool_left: tuple[float, float], tool_angle: float,
                   scene: SceneGeometry, robot: RobotParams, *, margin: float = 0.0, coax_tol: float = 0.006,
                   ang_tol: float = 0.15) -> bool:
    """:func:`collides` for the float chain of :func:`arm_chain` (no ArmPose built)."""
    return bool(_collisions(chain_capsules(points, tool_left, robot), tool_angle, scene, robot, margin, coax_tol,
                            ang_tol, True))


def chain_capsules(points: list[tuple[float, float]], tool_left: tuple[float, float],
                   robot: RobotParams) -> dict[str, tuple[float, float, float, float, float]]:
    """The arm's capsules (ax, ay, bx, by, radius) from the float chain of :func:`arm_chain`, the form
    :func:`_collisions` reads."""
    (bx, by), (sx, sy), (ex, ey), (wx, wy), (tx, ty) = points
    lx, ly = tool_left
    r = robot.link_radius
    return {"base_link": (bx, by, sx, sy, r), "upper_arm": (sx, sy, ex, ey, r), "forearm": (ex, ey, wx, wy, r),
            "wrist_link": (wx, wy, lx, ly, r), "tool": (lx, ly, tx, ty, robot.tool_radius)}


def _collisions(caps: dict[str, tuple[float, float, float, float, float]], tool_angle: float,
                scene: SceneGeometry, robot: RobotParams, margin: float, coax_tol: float, ang_tol: float,
                first: bool) -> list[str]:
    """:func:`collisions` on the float capsules of :func:`robot_capsules`; ``first``: stop at the first hit."""
    hits: list[str] = []
    obstacles = _scene_obstacles_cached(scene, robot)
    dmp = scene.target_damper()
    tlx, tly, tipx, tipy, _ = caps["tool"]
    bh, axis = dmp.bolt_head, dmp.axis_out
    engaged = socket_engaged(tlx, tly, tipx, tipy, tool_angle, float(bh[0]), float(bh[1]), float(axis[0]),
                             float(axis[1]), scene.bolt_progress * dmp.travel, robot.tool_length, coax_tol, ang_tol)
    target_bolt = f"bolt{dmp.conductor}"
    for name, (ax, ay, bx, by, r) in caps.items():
        lo_x, hi_x = min(ax, bx) - r - margin, max(ax, bx) + r + margin
        lo_y, hi_y = min(ay, by) - r - margin, max(ay, by) + r + margin
        for oname, kind, data, box in obstacles:
            if box[0] > hi_x or box[2] < lo_x or box[1] > hi_y or box[3] < lo_y:
                continue  # bounding boxes apart
            if kind == "circle":
                cx, cy, rc = data
                hit = _point_seg_dist(cx, cy, ax, ay, bx, by) < r + rc + margin
            elif kind == "poly":
                if name == "base_link" and oname == "platform":
                    continue
                hit = _capsule_poly_dist(ax, ay, bx, by, data) < r + margin
            else:  # bolt capsule
                if name == "tool" and oname == target_bolt and engaged:
                    continue
                x0, y0, x1, y1, rb = data
                hit = _seg_dist(ax, ay, bx, by, x0, y0, x1, y1) < r + rb + margin
            if hit:
                hits.append(f"{name}-{oname}")
                if first:
                    return hits
    for one, other in NON_ADJACENT:
        a0, a1 = caps[one], caps[other]
        if _seg_dist(*a0[:4], *a1[:4]) < a0[4] + a1[4] + margin:
            hits.append(f"{one}-{other}")
            if first:
                return hits
    return hits


_OBSTACLES_CACHE: list = [None, None, None]  # scene, robot, obstacles (one entry: the planners and
# the start sampler test many poses against one scene)


def _scene_obstacles_cached(scene: SceneGeometry, robot: RobotParams) -> list[tuple[str, str, object, tuple]]:
    c = _OBSTACLES_CACHE
    if c[0] is scene and c[1] is robot:
        return c[2]
    out = _scene_obstacles(scene, robot)
    c[0], c[1], c[2] = scene, robot, out
    return out


def _scene_obstacles(scene: SceneGeometry, robot: RobotParams) -> list[tuple[str, str, object, tuple]]:
    """(name, kind, data, bounding box) of every obstacle, as plain floats."""
    out = []
    rc = scene.conductor_radius
    for i, (cx, cy) in enumerate(scene.conductors.tolist()):
        out.append((f"conductor{i}", "circle", (cx, cy, rc), (cx - rc, cy - rc, cx + rc, cy + rc)))
    for k, dmp in enumerate(scene.dampers):
        for part, poly in (("clamp", dmp.clamp), ("weight", dmp.weight)):
            pts = [tuple(p) for p in poly.tolist()]
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            out.append((f"{part}{dmp.conductor}", "poly", pts, (min(xs), min(ys), max(xs), max(ys))))
        head = dmp.head_at(scene.bolt_progress) if k == scene.target else dmp.bolt_head
        x0, y0 = float(dmp.bolt_root[0]), float(dmp.bolt_root[1])
        x1, y1 = float(head[0]), float(head[1])
        rb = dmp.bolt_radius
        out.append((f"bolt{dmp.conductor}", "bolt", (x0, y0, x1, y1, rb),
                    (min(x0, x1) - rb, min(y0, y1) - rb, max(x0, x1) + rb, max(y0, y1) + rb)))
    pts = [tuple(p) for p in platform_polygon(scene.platform, robot).tolist()]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    out.append(("platform", "poly", pts, (min(xs), min(ys), max(xs), max(ys))))
    return out


NON_ADJACENT = (
    ("base_link", "forearm"), ("base_link", "wrist_link"), ("base_link", "tool"),
    ("upper_arm", "wrist_link"), ("upper_arm", "tool"),
)


# --------------------------------------------------------------------------- errors (eq. 10-11)


def _hypot_np(x: float, y: float) -> float:
    """``float(np.hypot(x, y))``, without numpy's call overhead when one component is zero
    (exact there: hypot(x, 0) = |x|), which is always the case for the in-plane bolt axes."""
    if y == 0.0:
        return abs(x)
    if x == 0.0:
        return abs(y)
    return float(np.hypot(x, y))


def _coax_err(tlx: float, tly: float, trx: float, try_: float, alx: float, aly: float,
              arx: float, ary: float) -> float:
    """:func:`coaxiality_error` on plain floats (same operations, same order)."""
    ux, uy = alx - arx, aly - ary
    norm = _hypot_np(ux, uy)
    d_l = abs(ux * (tly - aly) - uy * (tlx - alx)) / norm
    d_r = abs(ux * (try_ - aly) - uy * (trx - alx)) / norm
    return max(d_l, d_r)


def coaxiality_error(tool_left: np.ndarray, tool_right: np.ndarray, axis_l: np.ndarray, axis_r: np.ndarray) -> float:
    """Eq. 11: max distance of the two tool key points from the bolt axis line through r_tl*, r_tr*."""
    return _coax_err(float(tool_left[0]), float(tool_left[1]), float(tool_right[0]), float(tool_right[1]),
                     float(axis_l[0]), float(axis_l[1]), float(axis_r[0]), float(axis_r[1]))


def default_bundle_targets(bundle: BundleParams) -> list[int]:
    """Indices of sub-conductors that may carry a target damper (the two lower ones)."""
    return [2, 3]

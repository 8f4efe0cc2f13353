"""Batched collision checking of many arm configurations against one scene (numpy, vectorised).

:func:`sim2d.geometry.collisions` checks one configuration at a time in plain-float Python (about
0.4 ms each). A planner checks hundreds of configurations per edge, so this module compiles a
:class:`~sim2d.geometry.SceneGeometry` once into obstacle arrays and tests a whole batch of joint
vectors with a few dozen numpy operations. The tests are the *same* as ``geometry.collisions``
(same capsules, obstacles, exclusions, engagement rule and margin semantics; strict ``<``), and
``tests/test_expert.py`` checks that the two agree on random configurations; ``geometry.collisions``
stays the reference the paths are finally judged by.

Edge resolution: :func:`edge_samples` spaces the configurations along a joint-space segment so that
no point of the arm moves more than ``resolution`` metres between two samples (a bound from the
lever arms of the chain). If every sample has clearance ``margin >= resolution``, the whole swept
segment is collision-free at margin 0 (each arm point is within ``resolution / 2`` of a sampled
position, and two links move at most ``resolution`` relative to each other).
"""
from __future__ import annotations

import math

import numpy as np

from sim2d import geometry
from sim2d.params import RobotParams

_TINY = 1e-18
COARSE_STRIDE = 8  #: samples skipped by the first, coarse pass of :meth:`SceneChecker.edge_free`


def _point_seg(px, py, ax, ay, bx, by):
    """Distance of points p to segments a-b (all arrays, broadcast)."""
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    degenerate = den <= _TINY
    t = ((px - ax) * dx + (py - ay) * dy) / np.where(degenerate, 1.0, den)
    t = np.where(degenerate, 0.0, np.minimum(np.maximum(t, 0.0), 1.0))
    ex, ey = px - (ax + t * dx), py - (ay + t * dy)
    return np.sqrt(ex * ex + ey * ey)


def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


def _seg_seg(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between segments a-b and c-d (0 where they cross), broadcast like geometry._seg_dist."""
    o1 = _cross(ax, ay, bx, by, cx, cy)
    o2 = _cross(ax, ay, bx, by, dx, dy)
    o3 = _cross(cx, cy, dx, dy, ax, ay)
    o4 = _cross(cx, cy, dx, dy, bx, by)
    crossing = (o1 * o2 < 0) & (o3 * o4 < 0)
    d = np.minimum(np.minimum(_point_seg(cx, cy, ax, ay, bx, by), _point_seg(dx, dy, ax, ay, bx, by)),
                   np.minimum(_point_seg(ax, ay, cx, cy, dx, dy), _point_seg(bx, by, cx, cy, dx, dy)))
    return np.where(crossing, 0.0, d)


#: capsule order of the arm (as geometry.robot_capsules): base_link, upper_arm, forearm, wrist_link, tool
CAPSULES = ("base_link", "upper_arm", "forearm", "wrist_link", "tool")
_SELF_PAIRS = tuple((CAPSULES.index(a), CAPSULES.index(b)) for a, b in geometry.NON_ADJACENT)


def arm_points(q: np.ndarray, platform: np.ndarray, robot: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Batched forward kinematics: ``q`` (N, 4) -> capsule end points (N, 6, 2) and tool angle (N,).

    Points: base, shoulder, elbow, wrist, tool_left, tool_tip (as :func:`geometry.forward_kinematics`).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    base = geometry.base_point(platform, robot)
    ang = float(platform[2]) + np.cumsum(q, axis=1)  # (N, 4) absolute link angles
    lengths = np.asarray(robot.link_lengths, dtype=float)
    steps = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * lengths[None, :, None]  # (N, 4, 2)
    chain = base[None, None, :] + np.concatenate([np.zeros((q.shape[0], 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    tip = chain[:, 4]
    d3 = steps[:, 3] / lengths[3]
    tool_left = tip - robot.tool_length * d3
    pts = np.concatenate([chain[:, :4], tool_left[:, None], tip[:, None]], axis=1)
    return pts, ang[:, 3]


class SceneChecker:
    """One scene compiled for batched checks; ``hits(q, margin)`` -> boolean per configuration.

    Every obstacle is a *primitive* segment with a radius: conductors are degenerate segments (circles),
    bolts are capsules, and each edge of a damper clamp, hammer weight or the platform is a segment of
    radius 0 (plus a point-in-polygon test for end points, as in ``geometry.collisions``). Axis-aligned
    bounding boxes prune the capsule-primitive pairs before the exact distances are computed.
    """

    def __init__(self, scene: geometry.SceneGeometry, robot: RobotParams, *, coax_tol: float = 0.006,
                 ang_tol: float = 0.15) -> None:
        self.scene, self.robot = scene, robot
        self.platform = np.asarray(scene.platform, dtype=float)
        self.coax_tol, self.ang_tol = coax_tol, ang_tol
        self.radii = np.array([robot.link_radius] * 4 + [robot.tool_radius])
        prims: list[list[float]] = []  # x0, y0, x1, y1, radius
        excluded: list[int] = []  # primitive indices the base link may touch (its platform)
        rc = float(scene.conductor_radius)
        for cx, cy in np.asarray(scene.conductors, dtype=float).tolist():
            prims.append([cx, cy, cx, cy, rc])
        self.target_prim = -1
        for k, dmp in enumerate(scene.dampers):
            head = dmp.head_at(scene.bolt_progress) if k == scene.target else dmp.bolt_head
            if k == scene.target:
                self.target_prim = len(prims)
            prims.append([float(dmp.bolt_root[0]), float(dmp.bolt_root[1]), float(head[0]), float(head[1]),
                          float(dmp.bolt_radius)])
        polys = []
        for dmp in scene.dampers:
            polys += [np.asarray(dmp.clamp, float), np.asarray(dmp.weight, float)]
        polys.append(geometry.platform_polygon(self.platform, robot))
        for p_i, poly in enumerate(polys):
            for v in range(len(poly)):
                x0, y0 = poly[v]
                x1, y1 = poly[(v + 1) % len(poly)]
                if p_i == len(polys) - 1:
                    excluded.append(len(prims))
                prims.append([x0, y0, x1, y1, 0.0])
        self.prims = np.array(prims)
        p = self.prims
        self.box_lo = np.stack([np.minimum(p[:, 0], p[:, 2]) - p[:, 4], np.minimum(p[:, 1], p[:, 3]) - p[:, 4]], 1)
        self.box_hi = np.stack([np.maximum(p[:, 0], p[:, 2]) + p[:, 4], np.maximum(p[:, 1], p[:, 3]) + p[:, 4]], 1)
        self.allowed = np.ones((5, len(prims)), dtype=bool)
        self.allowed[0, excluded] = False
        # polygons for the end-point-inside test (crossing number, as geometry._point_in_poly)
        self.polys = [np.asarray(pl, float) for pl in polys]
        self.poly_arr = np.stack(self.polys)  # (P, 4, 2): all obstacle polygons are quadrilaterals
        self.poly_lo = np.array([pl.min(axis=0) for pl in self.polys])
        self.poly_hi = np.array([pl.max(axis=0) for pl in self.polys])
        # point 0 (base) belongs only to the base link, which may touch the platform (last polygon)
        self.point_allowed = np.ones((6, len(polys)), dtype=bool)
        self.point_allowed[0, -1] = False
        self._self_i = np.array([i for i, _ in _SELF_PAIRS])
        self._self_j = np.array([j for _, j in _SELF_PAIRS])
        self._self_r = self.radii[self._self_i] + self.radii[self._self_j]
        d = scene.target_damper()
        head = d.head_at(scene.bolt_progress)
        self._axis_r = np.asarray(head, float)
        self._axis_l = self._axis_r + robot.tool_length * np.asarray(d.axis_out, float)
        self._desired = math.atan2(-d.axis_out[1], -d.axis_out[0])
        self.n_checked = 0

    # ------------------------------------------------------------------ clearance
    def _engaged(self, pts: np.ndarray, tool_angle: np.ndarray) -> np.ndarray:
        u = self._axis_l - self._axis_r
        norm = float(np.hypot(*u))
        w_l = pts[:, 4] - self._axis_l
        w_r = pts[:, 5] - self._axis_l
        d_l = np.abs(u[0] * w_l[:, 1] - u[1] * w_l[:, 0]) / norm
        d_r = np.abs(u[0] * w_r[:, 1] - u[1] * w_r[:, 0]) / norm
        return (np.maximum(d_l, d_r) < self.coax_tol) & (np.abs(geometry.wrap_angle(tool_angle - self._desired)) < self.ang_tol)

    def hits(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean (N,): True where configuration ``q[i]`` touches the scene or itself within ``margin``.

        Same rule as ``geometry.collisions``: a pair is in contact when its distance minus the radii
        is ``< margin``; an arm end point inside an obstacle polygon is always a contact.
        """
        return self.clearance(q, margin) < margin

    def clearance(self, q: np.ndarray, cap: float = 0.05) -> np.ndarray:
        """(N,) smallest distance (m) between the arm capsules and the scene or each other, capped at ``cap``.

        Negative or zero means contact (``-inf`` for an end point inside a polygon).
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_cfg = q.shape[0]
        self.n_checked += n_cfg
        pts, tool_angle = arm_points(q, self.platform, self.robot)
        a, b = pts[:, :5], pts[:, 1:]  # (N, 5, 2) capsule ends
        grow = (self.radii + cap)[None, :, None]
        lo, hi = np.minimum(a, b) - grow, np.maximum(a, b) + grow
        ov = ((lo[..., 0, None] <= self.box_hi[:, 0]) & (hi[..., 0, None] >= self.box_lo[:, 0])
              & (lo[..., 1, None] <= self.box_hi[:, 1]) & (hi[..., 1, None] >= self.box_lo[:, 1]))
        ov &= self.allowed
        out = np.full(n_cfg, float(cap))
        n, c, m = np.nonzero(ov)
        if n.size:
            pa, pb, pr = a[n, c], b[n, c], self.prims[m]
            d = _seg_seg(pa[:, 0], pa[:, 1], pb[:, 0], pb[:, 1], pr[:, 0], pr[:, 1], pr[:, 2], pr[:, 3])
            d = d - self.radii[c] - pr[:, 4]
            tb = (c == 4) & (m == self.target_prim)  # tool on the target bolt: allowed when engaged
            if tb.any():
                k = n[tb]
                d[tb] = np.where(self._engaged(pts[k], tool_angle[k]), np.inf, d[tb])
            np.minimum.at(out, n, d)
        # chain points inside an obstacle polygon
        inside_box = ((pts[..., 0, None] >= self.poly_lo[:, 0]) & (pts[..., 0, None] <= self.poly_hi[:, 0])
                      & (pts[..., 1, None] >= self.poly_lo[:, 1]) & (pts[..., 1, None] <= self.poly_hi[:, 1]))
        inside_box &= self.point_allowed
        n, k, pi = np.nonzero(inside_box)
        if n.size:
            p = pts[n, k]  # (K, 2) points, crossing-number test against their polygon's edges
            x, y = p[:, 0:1], p[:, 1:2]
            e0, e1 = self.poly_arr[pi], np.roll(self.poly_arr[pi], -1, axis=1)  # (K, V, 2)
            x0, y0, x1, y1 = e0[..., 0], e0[..., 1], e1[..., 0], e1[..., 1]
            straddle = (y0 > y) != (y1 > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xc = (x1 - x0) * (y - y0) / (y1 - y0) + x0
            inside = (np.sum(straddle & (x < xc), axis=1) % 2) == 1
            out[n[inside]] = -np.inf
        # self collisions of non-adjacent links
        ai, bi, aj, bj = a[:, self._self_i], b[:, self._self_i], a[:, self._self_j], b[:, self._self_j]
        d = _seg_seg(ai[..., 0], ai[..., 1], bi[..., 0], bi[..., 1], aj[..., 0], aj[..., 1], bj[..., 0], bj[..., 1])
        return np.minimum(out, np.min(d - self._self_r, axis=1))

    def free(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return ~self.hits(q, margin)

    def edge_free(self, q0: np.ndarray, q1: np.ndarray, margin: float, resolution: float,
                  chunk: int = 96) -> bool:
        """True when every sample of the segment q0 -> q1 (see :func:`edge_samples`) is free.

        Checks every ``COARSE_STRIDE``-th sample first, then the rest in chunks, so a blocked edge is
        usually rejected for a fraction of its samples.
        """
        samples = edge_samples(q0, q1, self.robot, resolution)
        if len(samples) > 4 * COARSE_STRIDE:  # coarse pass first: a blocked stretch is usually found at 1/8 cost
            if np.any(self.hits(samples[::COARSE_STRIDE], margin)):
                return False
            keep = np.ones(len(samples), dtype=bool)
            keep[::COARSE_STRIDE] = False
            samples = samples[keep]
        for k in range(0, len(samples), chunk):
            if np.any(self.hits(samples[k:k + chunk], margin)):
                return False
        return True

    def free_fraction(self, q0: np.ndarray, q1: np.ndarray, margin: float, resolution: float) -> float:
        """Fraction (0..1) of the segment q0 -> q1 before its first blocked sample (1.0: all free)."""
        samples, ts = edge_samples(q0, q1, self.robot, resolution, with_t=True)
        bad = np.nonzero(self.hits(samples, margin))[0]
        return 1.0 if bad.size == 0 else float(ts[max(bad[0] - 1, 0)])


def lever_arms(robot: RobotParams) -> np.ndarray:
    """Upper bound on the distance from each joint to any arm point beyond it (m)."""
    lengths = np.asarray(robot.link_lengths, dtype=float)
    return np.cumsum(lengths[::-1])[::-1]


def workspace_distance(q0: np.ndarray, q1: np.ndarray, robot: RobotParams) -> float:
    """Upper bound on how far any arm point moves along the joint-space segment q0 -> q1 (m)."""
    return float(np.abs(np.asarray(q1, float) - np.asarray(q0, float)) @ lever_arms(robot))


def edge_samples(q0: np.ndarray, q1: np.ndarray, robot: RobotParams, resolution: float,
                 with_t: bool = False):
    """Configurations along q0 -> q1 (both ends included) at most ``resolution`` m of arm motion apart."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    n = max(1, int(math.ceil(workspace_distance(q0, q1, robot) / resolution)))
    t = np.linspace(0.0, 1.0, n + 1)
    out = q0[None, :] + t[:, None] * (q1 - q0)[None, :]
    return (out, t) if with_t else out

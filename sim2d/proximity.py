"""Proximity sensing of the global policy, and of the local approach and the single policy (``proximity=True``, A32).

The global policy's Table 1 state (P_m, P_j, C, D, M_wp, M_tp) tells it where the obstacles are only
through the joint angles and the mesh offsets, so a network must learn the geometry of four conductors,
four dampers and their bolts from them. With ``proximity=True`` the global env appends
:data:`PROXIMITY_SIZE` numbers, what a potential-field planner (Khatib 1986) reads:

* the clearance of each of the 5 arm capsules (base link, upper arm, forearm, wrist link, tool) to the
  nearest obstacle (conductor, clamp, weight, bolt, the platform) or non-adjacent link, in metres clipped to
  ``0..CLIP`` and divided by ``CLIP`` (1 = at least ``CLIP`` clear);
* the gradient of the smallest clearance with respect to the 4 joint angles (m/rad, central differences
  of the closest pair's distance with a step of ``STEP`` rad, clipped to +-1; 0 when everything is at least
  ``CLIP`` clear).

They are read from the true state, without the observation disturbance of Table 1 (an arm-mounted
range sensor). The collision test itself (:mod:`sim2d.geometry`) is unchanged.
"""
from __future__ import annotations

import numpy as np

from sim2d import geometry as g

CLIP = 0.10  #: m: clearances beyond it read as "far"
STEP = 1e-3  #: rad: the finite-difference step of the gradient
PROXIMITY_SIZE = 9  #: 5 clearances + 4 gradient components
CULL_SLACK = 1e-9  #: m: margin of the bounding-box cull in :func:`clearances` over the rounding of its bound
#: the policies whose envs may sense proximity: the global policy, the local approach (whose arm links pass the
#: damper's clamp and bolt) and the single policy that stands in for them
PROXIMITY_POLICIES = ("global", "approach", "single")
_LINKS = ("base_link", "upper_arm", "forearm", "wrist_link", "tool")


def _pair_distance(cap, other) -> float:
    """Distance between capsule ``cap`` = (ax, ay, bx, by, r) and ``other``: an obstacle (name, kind, data, box)
    of :func:`sim2d.geometry._scene_obstacles` or another capsule (a 5-tuple)."""
    ax, ay, bx, by, r = cap
    if len(other) == 5:
        return g._seg_dist(ax, ay, bx, by, *other[:4]) - r - other[4]
    _name, kind, data, _box = other
    if kind == "circle":
        cx, cy, rc = data
        return g._point_seg_dist(cx, cy, ax, ay, bx, by) - r - rc
    if kind == "poly":
        return g._capsule_poly_dist(ax, ay, bx, by, data) - r
    x0, y0, x1, y1, rb = data
    return g._seg_dist(ax, ay, bx, by, x0, y0, x1, y1) - r - rb


def clearances(points, tool_left, scene, robot, kernel=None) -> tuple[np.ndarray, tuple[str, object] | None]:
    """Per arm capsule, the distance to the nearest obstacle or non-adjacent link (m, at most :data:`CLIP`),
    and the closest pair overall (link name, obstacle or other link name), None when all are ``CLIP`` clear.
    With ``kernel`` (:func:`sim2d.kernel.load`) it is computed by ``plmr_clearances``: the same operations."""
    caps = g.chain_capsules(points, tool_left, robot)
    obstacles = g._scene_obstacles_cached(scene, robot)
    packed = None
    if kernel is not None:
        from sim2d.kernel import pack_scene

        packed = pack_scene(kernel, scene, robot)  # the records of ``obstacles``, in their order
    if packed is not None:
        ffi = kernel.ffi
        flat = ffi.new("double[]", [v for name in _LINKS for v in caps[name]])
        out5 = ffi.new("double[5]")
        code = kernel.clearances(flat, packed[0], packed[1], CLIP, CULL_SLACK, out5)
        pair = None
        if code >= 0:
            pair = (_LINKS[code // 64], obstacles[code % 64])
        elif code <= -2:
            pair = g.NON_ADJACENT[-2 - code]
        return np.clip(np.array(ffi.unpack(out5, 5)), 0.0, CLIP), pair
    out = dict.fromkeys(_LINKS, CLIP)
    best, pair = CLIP, None
    for name in _LINKS:
        cap = caps[name]
        ax, ay, bx, by, r = cap
        lo_x, hi_x, lo_y, hi_y = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
        for obstacle in obstacles:
            # The gap between the capsule's and the obstacle's bounding boxes bounds their distance from below:
            # an obstacle at least out[name] away cannot lower out[name] (<= CLIP) or ``best`` (<= out[name]),
            # so skipping it gives the same result as testing it (CULL_SLACK covers the bound's rounding).
            box = obstacle[3]
            gap_x = max(box[0] - hi_x, lo_x - box[2], 0.0)
            gap_y = max(box[1] - hi_y, lo_y - box[3], 0.0)
            reach = out[name] + r + CULL_SLACK
            if gap_x * gap_x + gap_y * gap_y >= reach * reach:
                continue
            if name == "base_link" and obstacle[0] == "platform":
                continue
            d = _pair_distance(cap, obstacle)
            if d < out[name]:
                out[name] = d
                if d < best:
                    best, pair = d, (name, obstacle)
    for one, other in g.NON_ADJACENT:
        d = _pair_distance(caps[one], caps[other])
        for name in (one, other):
            out[name] = min(out[name], d)
        if d < best:
            best, pair = d, (one, other)
    return np.clip(np.array([out[n] for n in _LINKS]), 0.0, CLIP), pair


def _pair_at(q: np.ndarray, platform, robot, pair) -> float:
    pts, tl, _ = g.arm_chain(q, platform, robot)
    caps = g.chain_capsules(pts, tl, robot)
    name, other = pair
    return _pair_distance(caps[name], caps[other] if isinstance(other, str) else other)


def proximity_features(episode) -> np.ndarray:
    """The :data:`PROXIMITY_SIZE` proximity numbers of ``episode``'s current state (module doc), float32."""
    st = episode.state
    robot = episode.params.robot
    q = np.asarray(st.q, float)
    k = episode._kernel
    packed = None
    if k is not None:  # the obstacle records packed from the world's numbers (None: this scene in Python)
        from sim2d.kernel import pack_numbers

        raw = episode.world.scene_numbers(st, episode.progress)
        if raw is not None:
            packed = pack_numbers(k, raw, len(st.conductors), len(episode.world.dampers),
                                  float(episode.params.bundle.radius))
    if packed is not None:  # plmr_proximity: the same operations in C
        ffi = k.ffi
        geo = ffi.new("double[]", [*st.platform.tolist(), robot.base_mount, *robot.link_lengths, robot.tool_length,
                                   robot.link_radius, robot.tool_radius])
        out = ffi.new("double[9]")
        k.proximity(ffi.new("double[]", q.tolist()), geo, packed[0], packed[1], CLIP, CULL_SLACK, STEP, out)
        values = ffi.unpack(out, 9)
        return _scaled(values[:5], values[5:])
    scene = episode.world.scene_geometry(st, episode.progress)
    platform = tuple(st.platform.tolist())
    pts, tl, _ = g.arm_chain(q, platform, robot)
    clear, pair = clearances(pts, tl, scene, robot)
    grad = np.zeros(4)
    if pair is not None:
        for i in range(4):
            dq = np.zeros(4)
            dq[i] = STEP
            grad[i] = (_pair_at(q + dq, platform, robot, pair) - _pair_at(q - dq, platform, robot, pair)) / (2 * STEP)
    return _scaled(clear.tolist(), grad.tolist())


def _scaled(clear: list[float], grad: list[float]) -> np.ndarray:
    """The sensor's numbers from the 5 clearances (clipped to [0, CLIP], over CLIP) and the 4 gradient entries
    (clipped to [-1, 1]), float32; on floats, as np.clip's per-call cost would be most of a step's sensing."""
    return np.array([min(max(v, 0.0), CLIP) / CLIP for v in clear] + [min(max(v, -1.0), 1.0) for v in grad],
                    dtype=np.float32)

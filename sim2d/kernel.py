"""A compiled :meth:`sim2d.world.World.step`: the same numbers as the Python step, several times faster.

The control step's arithmetic (joint update, link rates, the nodal wind loads of eq. 6, the platform's
moment) and its Chipmunk calls (forces, torques, sub-steps, read-out, link placement) run in one small C
function, compiled on first use with the system C compiler into a per-user cache (``$PLMR_KERNEL_DIR``,
else ``plmr/kernel`` under ``$XDG_CACHE_HOME`` or ``~/.cache``; never the results cache ``$PLMR_CACHE_DIR``) and loaded through cffi (a dependency of
pymunk). The C code performs the Python code's floating-point operations one for one, in the same order,
on IEEE doubles (``-ffp-contract=off``, no fast-math), with the same libm ``sin``/``cos``, ``atan2`` and
``hypot``. The relative wind's angle and speed are libm's ``atan2`` and ``hypot`` in every path (the Python step
calls ``math.atan2``): numpy's own ``arctan2`` is a SIMD version on some CPUs (AVX-512 builds) that differs from
libm's in the last bit, which would make the physics depend on the machine. The results are bit-identical to the
Python step (``tests/test_env_speed_kernel.py`` compares the two, and the stored reference rollouts pin both).

The same library also decides, after each step, the self-collision pairs and the inputs of the physics
fault check (:meth:`sim2d.world.World.self_collisions`, ``World._faulty_now``), and the start sampler's
collision test (``plmr_collides``: ``geometry._collisions`` with ``first=True``, on packed obstacles), and the
proximity sensor (``plmr_clearances``: :func:`sim2d.proximity.clearances` on the same obstacles;
``plmr_proximity``: those and the gradient of :func:`sim2d.proximity.proximity_features`).

Chipmunk is called through the function pointers of pymunk's own compiled module (``cpSpaceStep`` etc.),
so it is the very same library. What pymunk's ``Space.step`` adds around ``cpSpaceStep`` is not needed
here: the World's bodies are valid Chipmunk bodies by construction, and its collision callbacks only
record contacts (they never add or remove objects, which ``Space.step`` would defer to after the step).

Without a C compiler, or with ``PLMR_PURE_PYTHON=1`` set, :func:`load` returns None (with a warning if
the build failed) and everything runs in Python, with the same numbers.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

#: doubles of the shared buffer, by name: (offset, length). Constants are written once per rig; the
#: inputs before every step; the outputs are read back in one ``ffi.unpack``.
MAX_NODES_PER_LINK = 16
OBST_SIZE = 15  #: doubles per obstacle of :func:`pack_obstacles` (kind, box, skip, up to 4 polygon vertices)


def _layout() -> dict[str, tuple[int, int]]:
    fields = [
        # constants
        ("K_SCAL", 16), ("K_DAMP", 4), ("K_LO", 4), ("K_HI", 4), ("K_LEN", 4), ("K_MASS", 4), ("K_INER", 4),
        ("K_OFF", 4 * MAX_NODES_PER_LINK), ("K_AREA", 4 * MAX_NODES_PER_LINK + 5),
        # inputs
        ("I_U", 4), ("I_QOLD", 4), ("I_WIND", 2), ("I_ROWS", 30), ("I_ANG", 4), ("I_CS", 4), ("I_SN", 4),
        ("I_COM", 8),
        # between the two halves: relative wind of every node, lever arms of the link nodes, numpy's results
        ("VX", 4 * MAX_NODES_PER_LINK + 5), ("VY", 4 * MAX_NODES_PER_LINK + 5), ("LX", 4 * MAX_NODES_PER_LINK),
        ("LY", 4 * MAX_NODES_PER_LINK), ("SIG", 4 * MAX_NODES_PER_LINK + 5), ("SPD", 4 * MAX_NODES_PER_LINK + 5),
        # outputs (contiguous, read back at once)
        ("O_QNEW", 4), ("O_QD", 4), ("O_OMEGA", 4), ("O_CVEL", 8), ("O_FORCE", 10), ("O_MOMENT", 1),
        ("O_ARMMOM", 1), ("O_ROWS", 30), ("O_PTS", 10), ("O_ANG", 4), ("O_CS", 4), ("O_SN", 4), ("O_COM", 8),
        ("O_FINITE", 1), ("O_FAST", 1), ("O_SELF", 5),
    ]
    out, i = {}, 0
    for name, n in fields:
        out[name] = (i, n)
        i += n
    out["SIZE"] = (i, 0)
    return out


LAYOUT = _layout()
#: the scalar constants in K_SCAL
SCALARS = ("dt", "sub_dt", "n_sub", "n_per_link", "base_mount", "platform_moment", "gravity", "platform_cd",
           "plate_cd_min", "plate_cd_rise", "plate_cl_amp", "conductor_cd", "conductor_cl", "link_radius",
           "tool_radius", "tool_length")

_SOURCE = r"""
#include <math.h>
#include <stdint.h>

typedef struct { double x, y; } cpVect;
typedef void (*set_vect_t)(void *, cpVect);
typedef void (*set_dbl_t)(void *, double);
typedef cpVect (*get_vect_t)(void *);
typedef double (*get_dbl_t)(void *);
typedef void (*step_t)(void *, double);

/* Chipmunk's functions, from pymunk's module (set once by plmr_init) */
static set_vect_t setVelocity, setForce, setPosition;
static set_dbl_t setAngularVelocity, setTorque, setMoment, setAngle;
static get_vect_t getPosition, getVelocity;
static get_dbl_t getAngle, getAngularVelocity;
static step_t spaceStep;

void plmr_init(void **f) {
    setVelocity = (set_vect_t)f[0]; setForce = (set_vect_t)f[1]; setPosition = (set_vect_t)f[2];
    setAngularVelocity = (set_dbl_t)f[3]; setTorque = (set_dbl_t)f[4]; setMoment = (set_dbl_t)f[5];
    setAngle = (set_dbl_t)f[6]; getPosition = (get_vect_t)f[7]; getVelocity = (get_vect_t)f[8];
    getAngle = (get_dbl_t)f[9]; getAngularVelocity = (get_dbl_t)f[10]; spaceStep = (step_t)f[11];
}

/* math.sin / math.cos raise ValueError on an infinite argument: report it instead of computing */
#define CHECKED(fn, x, out) do { double _a = (x); if (isinf(_a)) return -1; out = fn(_a); } while (0)

/* World._arm_pose_f */
static int arm_pose(const double *S, const double *q, double px, double py, double pa,
                    double *pts, double *ang, double *cs, double *sn) {
    const double *len = S + K_LEN;
    double bm = S[K_SCAL + 4], s_pa, c_pa;
    double c1 = q[0] + q[1];
    double c2 = c1 + q[2];
    ang[0] = pa + q[0]; ang[1] = pa + c1; ang[2] = pa + c2; ang[3] = pa + (c2 + q[3]);
    for (int k = 0; k < 4; k++) CHECKED(cos, ang[k], cs[k]);
    for (int k = 0; k < 4; k++) CHECKED(sin, ang[k], sn[k]);
    CHECKED(sin, pa, s_pa);
    CHECKED(cos, pa, c_pa);
    double bx = px + bm * -s_pa, by = py + bm * c_pa;
    double sx = len[0] * cs[0], sy = len[0] * sn[0];
    pts[0] = bx; pts[1] = by;
    pts[2] = bx + sx; pts[3] = by + sy;
    sx = sx + len[1] * cs[1]; sy = sy + len[1] * sn[1];
    pts[4] = bx + sx; pts[5] = by + sy;
    sx = sx + len[2] * cs[2]; sy = sy + len[2] * sn[2];
    pts[6] = bx + sx; pts[7] = by + sy;
    sx = sx + len[3] * cs[3]; sy = sy + len[3] * sn[3];
    pts[8] = bx + sx; pts[9] = by + sy;
    return 0;
}

/* sim2d.world._np_sum */
static double np_sum(const double *v, int n) {
    if (n < 8) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += v[i];
        return s;
    }
    if (n <= 128) {
        double r[8];
        for (int j = 0; j < 8; j++) r[j] = v[j];
        int i = 8, stop = n - n % 8;
        while (i < stop) {
            for (int j = 0; j < 8; j++) r[j] += v[i + j];
            i += 8;
        }
        double s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) s += v[i];
        return s;
    }
    int n2 = n / 2;
    n2 -= n2 % 8;
    return np_sum(v, n2) + np_sum(v + n2, n - n2);
}

/* the squared distance from P to the segment O + t*U, t in [0, 1]; R = P - O and den = U.U given
   (sim2d.geometry._point_seg_dist's operations, squared; max(0, min(1, t)) as Python's, NaN included) */
static double point_seg_d2(double px, double py, double ox, double oy, double ux, double uy, double rx, double ry,
                           double den) {
    double t = 0.0;
    if (!(den <= 1e-18)) {
        t = (rx * ux + ry * uy) / den;
        t = t < 1.0 ? t : 1.0;
        t = t > 0.0 ? t : 0.0;
    }
    double ex = px - (ox + t * ux), ey = py - (oy + t * uy);
    return ex * ex + ey * ey;
}

/* sim2d.geometry._seg_dist (Python's min/max and comparisons, NaN included) */
static double seg_dist(double ax, double ay, double bx, double by, double cx, double cy, double dx, double dy) {
    double abx = bx - ax, aby = by - ay, cdx = dx - cx, cdy = dy - cy, acx = cx - ax, acy = cy - ay;
    double adx = dx - ax, ady = dy - ay, cax = ax - cx, cay = ay - cy, cbx = bx - cx, cby = by - cy;
    if ((abx * acy - aby * acx) * (abx * ady - aby * adx) < 0
            && (cdx * cay - cdy * cax) * (cdx * cby - cdy * cbx) < 0)
        return 0.0;
    double den = abx * abx + aby * aby, best, d2;
    best = point_seg_d2(cx, cy, ax, ay, abx, aby, acx, acy, den);
    d2 = point_seg_d2(dx, dy, ax, ay, abx, aby, adx, ady, den);
    if (d2 < best) best = d2;
    den = cdx * cdx + cdy * cdy;
    d2 = point_seg_d2(ax, ay, cx, cy, cdx, cdy, cax, cay, den);
    if (d2 < best) best = d2;
    d2 = point_seg_d2(bx, by, cx, cy, cdx, cdy, cbx, cby, den);
    if (d2 < best) best = d2;
    return sqrt(best);
}

/* sim2d.geometry.NON_ADJACENT as capsule indices (base_link, upper_arm, forearm, wrist_link, tool) */
static const int pairs[5][2] = {{0, 2}, {0, 3}, {0, 4}, {1, 3}, {1, 4}};

static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

/* World.self_collisions: a flag per pair of sim2d.geometry.NON_ADJACENT, on the pose in O_PTS */
static void self_collisions(double *S) {
    const double *p = S + O_PTS, *cs = S + O_CS, *sn = S + O_SN;
    double r = S[K_SCAL + 13], rt = S[K_SCAL + 14], tl = S[K_SCAL + 15];
    double tlx = p[8] - tl * cs[3], tly = p[9] - tl * sn[3];
    /* capsules: base_link, upper_arm, forearm, wrist_link, tool */
    double caps[5][5] = {
        {p[0], p[1], p[2], p[3], r}, {p[2], p[3], p[4], p[5], r}, {p[4], p[5], p[6], p[7], r},
        {p[6], p[7], tlx, tly, r}, {tlx, tly, p[8], p[9], rt}};
    for (int k = 0; k < 5; k++) {
        const double *a = caps[pairs[k][0]], *b = caps[pairs[k][1]];
        double reach = a[4] + b[4], far = reach + 1e-9;
        S[O_SELF + k] = 0.0;
        if (py_min(b[0], b[2]) - py_max(a[0], a[2]) > far || py_min(a[0], a[2]) - py_max(b[0], b[2]) > far
                || py_min(b[1], b[3]) - py_max(a[1], a[3]) > far || py_min(a[1], a[3]) - py_max(b[1], b[3]) > far)
            continue;
        if (seg_dist(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]) < reach) S[O_SELF + k] = 1.0;
    }
}

/* sim2d.geometry._point_seg_dist */
static double point_seg_dist(double px, double py, double ax, double ay, double bx, double by) {
    double dx = bx - ax, dy = by - ay;
    double denom = dx * dx + dy * dy, t;
    if (denom <= 1e-18) {
        t = 0.0;
    } else {
        t = ((px - ax) * dx + (py - ay) * dy) / denom;
        t = t < 1.0 ? t : 1.0;   /* min(1.0, t) */
        t = t > 0.0 ? t : 0.0;   /* max(0.0, .) */
    }
    double ex = px - (ax + t * dx), ey = py - (ay + t * dy);
    return sqrt(ex * ex + ey * ey);
}

/* sim2d.geometry._point_in_poly (n vertices at v[0..2n)) */
static int point_in_poly(double x, double y, const double *v, int n) {
    int inside = 0;
    for (int i = 0; i < n; i++) {
        double x0 = v[2 * i], y0 = v[2 * i + 1], x1 = v[2 * ((i + 1) % n)], y1 = v[2 * ((i + 1) % n) + 1];
        if (((y0 > y) != (y1 > y)) && x < (x1 - x0) * (y - y0) / (y1 - y0) + x0) inside = !inside;
    }
    return inside;
}

/* sim2d.geometry._capsule_poly_dist */
static double capsule_poly_dist(double ax, double ay, double bx, double by, const double *v, int n) {
    if (point_in_poly(ax, ay, v, n) || point_in_poly(bx, by, v, n)) return 0.0;
    double best = 0.0;
    for (int i = 0; i < n; i++) {
        int j = (i + 1) % n;
        double d = seg_dist(ax, ay, bx, by, v[2 * i], v[2 * i + 1], v[2 * j], v[2 * j + 1]);
        if (i == 0 || d < best) best = d;
    }
    return best;
}

/* sim2d.geometry._collisions(..., first=True) != []: caps 5 x (ax, ay, bx, by, r) in the order base_link,
   upper_arm, forearm, wrist_link, tool; obstacles of OBST_SIZE doubles: kind (0 circle, 1 poly, 2 bolt), box[4],
   skip (1: the platform, not checked against base_link; 2: the engaged target bolt, not against the tool), data */
int plmr_collides(const double *caps, const double *obs, int n_obs, double margin) {
    for (int c = 0; c < 5; c++) {
        const double *k = caps + 5 * c;
        double ax = k[0], ay = k[1], bx = k[2], by = k[3], r = k[4];
        double lo_x = py_min(ax, bx) - r - margin, hi_x = py_max(ax, bx) + r + margin;
        double lo_y = py_min(ay, by) - r - margin, hi_y = py_max(ay, by) + r + margin;
        for (int o = 0; o < n_obs; o++) {
            const double *b = obs + OBST_SIZE * o, *d = b + 6;
            if (b[1] > hi_x || b[3] < lo_x || b[2] > hi_y || b[4] < lo_y) continue;
            int kind = (int)b[0], hit;
            if (kind == 0) {
                hit = point_seg_dist(d[0], d[1], ax, ay, bx, by) < r + d[2] + margin;
            } else if (kind == 1) {
                if (c == 0 && b[5] == 1.0) continue;
                hit = capsule_poly_dist(ax, ay, bx, by, d + 1, (int)d[0]) < r + margin;
            } else {
                if (c == 4 && b[5] == 2.0) continue;
                hit = seg_dist(ax, ay, bx, by, d[0], d[1], d[2], d[3]) < r + d[4] + margin;
            }
            if (hit) return 1;
        }
    }
    for (int p = 0; p < 5; p++) {
        const double *a = caps + 5 * pairs[p][0], *b = caps + 5 * pairs[p][1];
        if (seg_dist(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]) < a[4] + b[4] + margin) return 1;
    }
    return 0;
}

/* sim2d.proximity.clearances on packed obstacles (pack_obstacles, engaged = 0): per capsule the distance to the
   nearest obstacle (the platform skipped for base_link) or non-adjacent link, at most clip, in out[5]; returns the
   closest pair: 64 * capsule + obstacle, -(2 + p) for the p-th pair of NON_ADJACENT, -1 when all are clip clear */
/* sim2d.proximity._pair_distance of capsule k = (ax, ay, bx, by, r) and the obstacle record b (pack_obstacles) */
static double obstacle_distance(const double *k, const double *b) {
    const double *d = b + 6;
    double ax = k[0], ay = k[1], bx = k[2], by = k[3], r = k[4];
    int kind = (int)b[0];
    if (kind == 0) return point_seg_dist(d[0], d[1], ax, ay, bx, by) - r - d[2];
    if (kind == 1) return capsule_poly_dist(ax, ay, bx, by, d + 1, (int)d[0]) - r;
    return seg_dist(ax, ay, bx, by, d[0], d[1], d[2], d[3]) - r - d[4];
}

int plmr_clearances(const double *caps, const double *obs, int n_obs, double clip, double slack, double *out) {
    int pair = -1;
    double best = clip;
    for (int c = 0; c < 5; c++) out[c] = clip;
    for (int c = 0; c < 5; c++) {
        const double *k = caps + 5 * c;
        double ax = k[0], ay = k[1], bx = k[2], by = k[3], r = k[4];
        double lo_x = py_min(ax, bx), hi_x = py_max(ax, bx), lo_y = py_min(ay, by), hi_y = py_max(ay, by);
        for (int o = 0; o < n_obs; o++) {
            const double *b = obs + OBST_SIZE * o;
            double gap_x = py_max(py_max(b[1] - hi_x, lo_x - b[3]), 0.0);
            double gap_y = py_max(py_max(b[2] - hi_y, lo_y - b[4]), 0.0);
            double reach = out[c] + r + slack;
            if (gap_x * gap_x + gap_y * gap_y >= reach * reach) continue;
            if (c == 0 && (int)b[0] == 1 && b[5] == 1.0) continue;
            double dist = obstacle_distance(k, b);
            if (dist < out[c]) {
                out[c] = dist;
                if (dist < best) { best = dist; pair = 64 * c + o; }
            }
        }
    }
    for (int p = 0; p < 5; p++) {
        int i = pairs[p][0], j = pairs[p][1];
        const double *a = caps + 5 * i, *b = caps + 5 * j;
        double dist = seg_dist(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]) - a[4] - b[4];
        out[i] = py_min(out[i], dist);
        out[j] = py_min(out[j], dist);
        if (dist < best) { best = dist; pair = -(2 + p); }
    }
    return pair;
}

/* one polygon record of pack_obstacles: 4 vertices v, box by Python's min / max (first of equals, NaN as Python) */
static void poly_record(const double *v, double skip, double *r) {
    double mnx = v[0], mny = v[1], mxx = v[0], mxy = v[1];
    for (int i = 1; i < 4; i++) {
        double x = v[2 * i], y = v[2 * i + 1];
        if (x < mnx) mnx = x;
        if (y < mny) mny = y;
        if (x > mxx) mxx = x;
        if (y > mxy) mxy = y;
    }
    for (int j = 0; j < OBST_SIZE; j++) r[j] = 0.0;
    r[0] = 1.0; r[1] = mnx; r[2] = mny; r[3] = mxx; r[4] = mxy; r[5] = skip; r[6] = 4.0;
    for (int j = 0; j < 8; j++) r[7 + j] = v[j];
}

/* pack_obstacles(geometry._scene_obstacles(scene), "", False) from the scene's numbers: raw = the n_c conductor
   centres, then per damper its clamp and weight (4 vertices each), bolt root, bolt head and bolt radius (21
   numbers), then the platform's 4 vertices; rc the conductor radius; engaged: the damper whose bolt the socket
   engages (skip 2), -1 for none */
void plmr_pack_scene(const double *raw, int n_c, int n_d, double rc, int engaged, double *out) {
    double *r = out;
    for (int i = 0; i < n_c; i++, r += OBST_SIZE) {
        double cx = raw[2 * i], cy = raw[2 * i + 1];
        for (int j = 0; j < OBST_SIZE; j++) r[j] = 0.0;
        r[1] = cx - rc; r[2] = cy - rc; r[3] = cx + rc; r[4] = cy + rc; r[6] = cx; r[7] = cy; r[8] = rc;
    }
    const double *d = raw + 2 * n_c;
    for (int k = 0; k < n_d; k++, d += 21) {
        poly_record(d, 0.0, r); r += OBST_SIZE;
        poly_record(d + 8, 0.0, r); r += OBST_SIZE;
        double x0 = d[16], y0 = d[17], x1 = d[18], y1 = d[19], rb = d[20];
        for (int j = 0; j < OBST_SIZE; j++) r[j] = 0.0;
        r[0] = 2.0; r[1] = py_min(x0, x1) - rb; r[2] = py_min(y0, y1) - rb; r[3] = py_max(x0, x1) + rb;
        r[4] = py_max(y0, y1) + rb; r[5] = k == engaged ? 2.0 : 0.0; r[6] = x0; r[7] = y0; r[8] = x1; r[9] = y1;
        r[10] = rb;
        r += OBST_SIZE;
    }
    poly_record(d, 1.0, r);
}

/* sim2d.geometry.arm_chain + chain_capsules: caps 5 x (ax, ay, bx, by, r) for joints q; geo = platform x, y, angle,
   base mount, 4 link lengths, tool length, link radius, tool radius */
static void arm_capsules(const double *q, const double *geo, double *caps) {
    double angle = geo[2], bm = geo[3];
    double x = geo[0] - sin(angle) * bm, y = geo[1] + cos(angle) * bm, pts[10];
    pts[0] = x; pts[1] = y;
    for (int k = 0; k < 4; k++) {
        angle += q[k];
        double length = geo[4 + k];
        x = x + length * cos(angle);
        y = y + length * sin(angle);
        pts[2 + 2 * k] = x; pts[3 + 2 * k] = y;
    }
    double l3 = geo[7], tl = geo[8], r = geo[9];
    double dx = (pts[8] - pts[6]) / l3, dy = (pts[9] - pts[7]) / l3;
    double lx = pts[8] - tl * dx, ly = pts[9] - tl * dy;
    double c[25] = {pts[0], pts[1], pts[2], pts[3], r, pts[2], pts[3], pts[4], pts[5], r,
                    pts[4], pts[5], pts[6], pts[7], r, pts[6], pts[7], lx, ly, r, lx, ly, pts[8], pts[9], geo[10]};
    for (int i = 0; i < 25; i++) caps[i] = c[i];
}

/* sim2d.proximity._pair_distance of the pair plmr_clearances returned (code >= 0 or <= -2) */
static double pair_distance(const double *caps, const double *obs, int code) {
    if (code <= -2) {
        const double *a = caps + 5 * pairs[-2 - code][0], *b = caps + 5 * pairs[-2 - code][1];
        return seg_dist(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]) - a[4] - b[4];
    }
    return obstacle_distance(caps + 5 * (code / 64), obs + OBST_SIZE * (code % 64));
}

/* sim2d.proximity.proximity_features before its scaling: out[0..5) the clearances of plmr_clearances (unclipped),
   out[5..9) the central differences (step rad) of the closest pair's distance (0 without a pair); returns the pair */
int plmr_proximity(const double *q, const double *geo, const double *obs, int n_obs, double clip, double slack,
                   double step, double *out) {
    double caps[25], qq[4];
    arm_capsules(q, geo, caps);
    int code = plmr_clearances(caps, obs, n_obs, clip, slack, out);
    for (int i = 0; i < 4; i++) {
        out[5 + i] = 0.0;
        if (code == -1) continue;
        for (int k = 0; k < 4; k++) qq[k] = q[k] + (k == i ? step : 0.0);
        arm_capsules(qq, geo, caps);
        double up = pair_distance(caps, obs, code);
        for (int k = 0; k < 4; k++) qq[k] = q[k] - (k == i ? step : 0.0);
        arm_capsules(qq, geo, caps);
        out[5 + i] = (up - pair_distance(caps, obs, code)) / (2.0 * step);
    }
    return code;
}

/* World._faulty's inputs: whether every body row and joint is finite, and the fastest body (libm hypot) */
static void fault_check(double *S) {
    int finite = 1;
    for (int j = 0; j < 30; j++) finite &= isfinite(S[O_ROWS + j]) != 0;
    for (int j = 0; j < 4; j++) finite &= isfinite(S[O_QNEW + j]) != 0;
    double fast = 0.0;
    if (finite) {
        fast = hypot(S[O_ROWS + 3], S[O_ROWS + 4]);
        for (int b = 1; b < 5; b++) {
            double v = hypot(S[O_ROWS + 6 * b + 3], S[O_ROWS + 6 * b + 4]);
            if (v > fast) fast = v;
        }
    }
    S[O_FINITE] = finite;
    S[O_FAST] = fast;
}

/* First half of World.step, up to the nodes' relative wind (P: platform, 4 conductors, 4 links) */
int plmr_step_a(double *S, void **P) {
    double dt = S[K_SCAL + 0];
    int npl = (int)S[K_SCAL + 3], nl = 4 * npl;
    const double *u = S + I_U, *q_old = S + I_QOLD, *st = S + I_ROWS;
    double *q_new = S + O_QNEW;
    for (int k = 0; k < 4; k++) {
        double v = q_old[k] + (u[k] / S[K_DAMP + k]) * dt, hi = S[K_HI + k], lo = S[K_LO + k];
        q_new[k] = v > hi ? hi : (v < lo ? lo : v);
    }
    for (int k = 0; k < 4; k++) S[O_QD + k] = (q_new[k] - q_old[k]) / dt;
    double pts1[10], ang1[4], cs1[4], sn1[4];
    if (arm_pose(S, q_new, st[0] + dt * st[3], st[1] + dt * st[4], st[2] + dt * st[5], pts1, ang1, cs1, sn1))
        return -1;
    const double *com = S + I_COM, *ang = S + I_ANG, *cs = S + I_CS, *sn = S + I_SN;
    double *cvel = S + O_CVEL, *omega = S + O_OMEGA;
    for (int k = 0; k < 4; k++) {
        cvel[2 * k] = ((0.5 * (pts1[2 * k] + pts1[2 * k + 2])) - com[2 * k]) / dt;
        cvel[2 * k + 1] = ((0.5 * (pts1[2 * k + 1] + pts1[2 * k + 3])) - com[2 * k + 1]) / dt;
    }
    for (int k = 0; k < 4; k++) omega[k] = (ang1[k] - ang[k]) / dt;
    for (int k = 0; k < 4; k++) {
        cpVect v = {cvel[2 * k], cvel[2 * k + 1]};
        setVelocity(P[5 + k], v);
        setAngularVelocity(P[5 + k], omega[k]);
    }
    double wx = S[I_WIND], wy = S[I_WIND + 1], plat_x = st[0], plat_y = st[1];
    double *vx = S + VX, *vy = S + VY, *lx = S + LX, *ly = S + LY;
    int i = 0;
    for (int k = 0; k < 4; k++) {
        double ck = cs[k], sk = sn[k], wk = omega[k], cvx = cvel[2 * k], cvy = cvel[2 * k + 1];
        double cx = com[2 * k], cy = com[2 * k + 1];
        for (int j = 0; j < npl; j++, i++) {
            double off = S[K_OFF + k * npl + j];
            double rx = off * ck, ry = off * sk;
            vx[i] = wx - (cvx + wk * -ry);
            vy[i] = wy - (cvy + wk * rx);
            lx[i] = (cx + rx) - plat_x;
            ly[i] = (cy + ry) - plat_y;
        }
    }
    for (int r = 0; r < 5; r++, i++) {
        vx[i] = wx - st[6 * r + 3];
        vy[i] = wy - st[6 * r + 4];
    }
    (void)nl;
    return 0;
}

/* the relative wind's angle and speed: libm's atan2 and hypot, as math.atan2 in the Python step */
static void relwind(double *S) {
    int nn = 4 * (int)S[K_SCAL + 3] + 5;
    for (int i = 0; i < nn; i++) {
        S[SIG + i] = atan2(S[VY + i], S[VX + i]);
        S[SPD + i] = hypot(S[VX + i], S[VY + i]);
    }
}

void plmr_relwind_test(const double *x, const double *y, double *a, double *h, int n) {
    for (int i = 0; i < n; i++) { a[i] = atan2(y[i], x[i]); h[i] = hypot(x[i], y[i]); }
}

/* Second half: loads from numpy's sigma (SIG) and speed (SPD), sub-steps, read-out, link placement */
int plmr_step_b(double *S, void **P, void *space) {
    int npl = (int)S[K_SCAL + 3], nl = 4 * npl;
    const double *st = S + I_ROWS, *com = S + I_COM, *ang = S + I_ANG;
    const double *vx = S + VX, *vy = S + VY, *lx = S + LX, *ly = S + LY, *sigma = S + SIG, *speed = S + SPD;
    const double *arho = S + K_AREA;
    double cd_min = S[K_SCAL + 8], cd_rise = S[K_SCAL + 9], cl_amp_p = S[K_SCAL + 10];
    double terms[4 * MAX_NODES_PER_LINK];
    double sfx = 0.0, sfy = 0.0, plat_x = st[0], plat_y = st[1];
    int i = 0;
    for (int k = 0; k < 4; k++) {
        double a = ang[k];
        for (int j = 0; j < npl; j++, i++) {
            double x = sigma[i] - a, s, s2;
            CHECKED(sin, x, s);
            double q = arho[i] * speed[i];
            CHECKED(sin, 2.0 * x, s2);
            double qd_ = q * (cd_min + cd_rise * s * s), ql = q * (cl_amp_p * s2);
            double ux = vx[i], uy = vy[i];
            double fx = qd_ * ux + ql * -uy, fy = qd_ * uy + ql * ux;
            sfx += fx;
            sfy += fy;
            terms[i] = lx[i] * fy - ly[i] * fx;
        }
    }
    double *force = S + O_FORCE;
    {
        double q = arho[nl] * speed[nl];
        double qd_ = q * S[K_SCAL + 7], ql = q * 0.0;
        double ux = vx[nl], uy = vy[nl];
        force[0] = (qd_ * ux + ql * -uy) + sfx;
        force[1] = (qd_ * uy + ql * ux) + sfy;
    }
    double cd_c = S[K_SCAL + 11], cl_c = S[K_SCAL + 12];
    for (int c = 0; c < 4; c++) {
        int n = nl + 1 + c;
        double q = arho[n] * speed[n], s2;
        CHECKED(sin, 2.0 * sigma[n], s2);
        double qd_ = q * cd_c, ql = q * (cl_c * s2);
        double ux = vx[n], uy = vy[n];
        force[2 + 2 * c] = qd_ * ux + ql * -uy;
        force[3 + 2 * c] = qd_ * uy + ql * ux;
    }
    double weight = 0.0, arm_moment = 0.0;
    for (int k = 0; k < 4; k++) {
        double m = S[K_MASS + k], rcx = com[2 * k] - plat_x, rcy = com[2 * k + 1] - plat_y;
        weight += m * rcx;
        arm_moment += m * ((rcx * rcx + rcy * rcy) + S[K_INER + k]);
    }
    double moment = np_sum(terms, nl) - S[K_SCAL + 6] * weight;
    S[O_MOMENT] = moment;
    S[O_ARMMOM] = arm_moment;
    setMoment(P[0], S[K_SCAL + 5] + arm_moment);
    int n_sub = (int)S[K_SCAL + 2];
    double sub_dt = S[K_SCAL + 1];
    for (int sub = 0; sub < n_sub; sub++) {
        for (int b = 0; b < 5; b++) {
            cpVect f = {force[2 * b], force[2 * b + 1]};
            setForce(P[b], f);
        }
        if (sub == 0) {
            setTorque(P[0], moment);
            for (int b = 1; b < 5; b++) setTorque(P[b], 0.0);
        } else {
            setTorque(P[0], moment);
        }
        spaceStep(space, sub_dt);
    }
    double *rows = S + O_ROWS;
    {
        cpVect p = getPosition(P[0]), v = getVelocity(P[0]);
        rows[0] = p.x; rows[1] = p.y; rows[2] = getAngle(P[0]);
        rows[3] = v.x; rows[4] = v.y; rows[5] = getAngularVelocity(P[0]);
    }
    for (int b = 1; b < 5; b++) {
        cpVect p = getPosition(P[b]), v = getVelocity(P[b]);
        double *r = rows + 6 * b;
        r[0] = p.x; r[1] = p.y; r[2] = 0.0; r[3] = v.x; r[4] = v.y; r[5] = 0.0;
    }
    double *pts = S + O_PTS, *oang = S + O_ANG, *ocom = S + O_COM;
    if (arm_pose(S, S + O_QNEW, rows[0], rows[1], rows[2], pts, oang, S + O_CS, S + O_SN)) return -1;
    for (int k = 0; k < 4; k++) {
        ocom[2 * k] = 0.5 * (pts[2 * k] + pts[2 * k + 2]);
        ocom[2 * k + 1] = 0.5 * (pts[2 * k + 1] + pts[2 * k + 3]);
        cpVect c = {ocom[2 * k], ocom[2 * k + 1]};
        setPosition(P[5 + k], c);
        setAngle(P[5 + k], oang[k]);
    }
    self_collisions(S);
    fault_check(S);
    /* this step's state is the next step's input */
    for (int j = 0; j < 4; j++) {
        S[I_QOLD + j] = S[O_QNEW + j]; S[I_ANG + j] = oang[j]; S[I_CS + j] = S[O_CS + j]; S[I_SN + j] = S[O_SN + j];
    }
    for (int j = 0; j < 8; j++) S[I_COM + j] = ocom[j];
    for (int j = 0; j < 30; j++) S[I_ROWS + j] = rows[j];
    return 0;
}

/* one whole step */
int plmr_step(double *S, void **P, void *space) {
    if (plmr_step_a(S, P)) return -1;
    relwind(S);
    return plmr_step_b(S, P, space);
}

/* n whole steps with the torques I_U, the wind of step j at winds[2j], winds[2j+1] */
int plmr_run(double *S, void **P, void *space, int n, const double *winds) {
    for (int j = 0; j < n; j++) {
        S[I_WIND] = winds[2 * j];
        S[I_WIND + 1] = winds[2 * j + 1];
        if (plmr_step_a(S, P)) return -1;
        relwind(S);
        if (plmr_step_b(S, P, space)) return -1;
    }
    return 0;
}
"""

_CDEF = """
void plmr_init(void **f);
int plmr_step_a(double *S, void **P);
int plmr_step_b(double *S, void **P, void *space);
int plmr_run(double *S, void **P, void *space, int n, const double *winds);
int plmr_step(double *S, void **P, void *space);
void plmr_relwind_test(const double *x, const double *y, double *a, double *h, int n);
int plmr_collides(const double *caps, const double *obs, int n_obs, double margin);
int plmr_clearances(const double *caps, const double *obs, int n_obs, double clip, double slack, double *out);
int plmr_proximity(const double *q, const double *geo, const double *obs, int n_obs, double clip, double slack,
                   double step, double *out);
void plmr_pack_scene(const double *raw, int n_c, int n_d, double rc, int engaged, double *out);
"""

_CHIPMUNK = ("cpBodySetVelocity", "cpBodySetForce", "cpBodySetPosition", "cpBodySetAngularVelocity",
             "cpBodySetTorque", "cpBodySetMoment", "cpBodySetAngle", "cpBodyGetPosition", "cpBodyGetVelocity",
             "cpBodyGetAngle", "cpBodyGetAngularVelocity", "cpSpaceStep")


def _source() -> str:
    defines = "".join(f"#define {name} {off}\n" for name, (off, _) in LAYOUT.items() if name != "SIZE")
    return f"#define MAX_NODES_PER_LINK {MAX_NODES_PER_LINK}\n#define OBST_SIZE {OBST_SIZE}\n{defines}{_SOURCE}"


FLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-fno-strict-aliasing"]


def _cache_dir() -> Path:
    """``$PLMR_KERNEL_DIR``, else ``$XDG_CACHE_HOME/plmr/kernel`` or ``~/.cache/plmr/kernel``: not ``$PLMR_CACHE_DIR``,
    whose contents (the expert's data, trained policies) are results that runs and backends compare."""
    own = os.environ.get("PLMR_KERNEL_DIR")
    if own:
        return Path(own)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "plmr" / "kernel"


def _build(path: Path, source: str) -> None:
    """Compile ``source`` into the shared library ``path`` (atomically: concurrent builds may race)."""
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()[0]
    if shutil.which(cc) is None:
        cc = next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
        if cc is None:
            raise OSError("no C compiler found")
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        src = Path(tmp) / "plmr_step.c"
        src.write_text(source)
        out = Path(tmp) / path.name
        subprocess.run([cc, *FLAGS, "-o", str(out), str(src), "-lm"], check=True, capture_output=True, timeout=120)
        os.replace(out, path)


class Kernel:
    """The loaded library: ``step_a`` / ``step_b`` and the cffi handle to allocate buffers with."""

    def __init__(self, ffi, lib) -> None:
        from pymunk._chipmunk import ffi as cp_ffi, lib as cp_lib

        self.ffi, self.lib = ffi, lib
        fns = ffi.new("void *[]", [ffi.cast("void *", int(cp_ffi.cast("uintptr_t", cp_ffi.addressof(cp_lib, name))))
                                   for name in _CHIPMUNK])
        lib.plmr_init(fns)
        self.step_a, self.step_b, self.step, self.run = lib.plmr_step_a, lib.plmr_step_b, lib.plmr_step, lib.plmr_run
        self.collides = lib.plmr_collides
        self.clearances, self.proximity, self.pack_scene = lib.plmr_clearances, lib.plmr_proximity, lib.plmr_pack_scene

    def pointer(self, cdata) -> object:
        """A pymunk cffi pointer (``body._body``, ``space._space``) as this library's ``void *``."""
        from pymunk._chipmunk import ffi as cp_ffi

        return self.ffi.cast("void *", int(cp_ffi.cast("uintptr_t", cdata)))


def pack_obstacles(obstacles: list, target_bolt: str, engaged: bool) -> list[float]:
    """``geometry._scene_obstacles`` as the flat records ``plmr_collides`` reads (see its comment)."""
    out = []
    for name, kind, data, box in obstacles:
        if kind == "circle":
            rec = [0.0, *box, 0.0, *data]
        elif kind == "poly":
            if len(data) > 4:
                raise ValueError("plmr_collides: polygons of up to 4 vertices")
            rec = [1.0, *box, 1.0 if name == "platform" else 0.0, float(len(data)), *[v for p in data for v in p]]
        else:
            rec = [2.0, *box, 2.0 if (engaged and name == target_bolt) else 0.0, *data]
        out += rec + [0.0] * (OBST_SIZE - len(rec))
    return out


def scene_numbers(scene, robot):
    """The numbers ``plmr_pack_scene`` packs the records of ``scene`` from (see its comment): the conductor
    centres, each damper's clamp, weight, bolt root, head (the target's at its progress) and bolt radius, the
    platform polygon; float64, or None when a damper polygon is not a quadrilateral."""
    import numpy as np

    from sim2d.geometry import platform_polygon

    parts = [scene.conductors.ravel()]
    for k, d in enumerate(scene.dampers):
        if d.clamp.shape != (4, 2) or d.weight.shape != (4, 2):
            return None
        head = d.head_at(scene.bolt_progress) if k == scene.target else d.bolt_head
        parts += [d.clamp.ravel(), d.weight.ravel(), d.bolt_root, head, (d.bolt_radius,)]
    parts.append(platform_polygon(scene.platform, robot).ravel())
    return np.concatenate(parts).astype(float, copy=False)


def pack_scene(kernel: Kernel, scene, robot, engaged: bool = False):
    """``pack_obstacles(geometry._scene_obstacles(scene, robot), target bolt, engaged)``, packed by ``plmr_pack_scene``
    from the scene's numbers without the list of tuples between (the same records): a cffi ``double[]`` and its
    record count, or None when a polygon is not a quadrilateral (or there are 64 obstacles or more)."""
    raw = scene_numbers(scene, robot)
    if raw is None:
        return None
    return pack_numbers(kernel, raw, len(scene.conductors), len(scene.dampers), float(scene.conductor_radius),
                        int(scene.target) if engaged else -1)


def pack_numbers(kernel: Kernel, raw, n_c: int, n_d: int, conductor_radius: float, engaged_target: int = -1):
    """:func:`pack_scene` from its :func:`scene_numbers` (``raw``: a float64 array or a list of floats) of ``n_c``
    conductors and ``n_d`` dampers; ``engaged_target``: the index of the damper whose bolt the socket is engaged
    on, -1 for none. None when there are 64 obstacles or more."""
    n_obs = n_c + 3 * n_d + 1
    if n_obs >= 64:  # plmr_clearances returns the closest obstacle as 64 * capsule + its index
        return None
    ffi = kernel.ffi
    out = ffi.new("double[]", n_obs * OBST_SIZE)
    kernel.pack_scene(ffi.new("double[]", raw) if isinstance(raw, list) else ffi.from_buffer("double[]", raw),
                      n_c, n_d, conductor_radius, engaged_target, out)
    return out, n_obs


_LOADED: list = []  # [Kernel or None] once tried


def load() -> Kernel | None:
    """The compiled step, built on first use; None if disabled (``PLMR_PURE_PYTHON=1``) or not buildable."""
    if os.environ.get("PLMR_PURE_PYTHON") == "1":
        return None
    if _LOADED:
        return _LOADED[0]
    kernel = None
    try:
        import cffi

        source = _source()
        tag = hashlib.sha256((source + " ".join(FLAGS) + sys.platform).encode()).hexdigest()[:16]
        path = _cache_dir() / f"plmr_step_{tag}{'.dll' if sys.platform == 'win32' else '.so'}"
        if not path.is_file():
            _build(path, source)
        ffi = cffi.FFI()
        ffi.cdef(_CDEF)
        kernel = Kernel(ffi, ffi.dlopen(str(path)))
    except Exception as exc:  # no compiler, no cache directory, ...: the Python step, same numbers
        warnings.warn(f"sim2d: compiled step unavailable ({type(exc).__name__}: {exc}); stepping in Python",
                      RuntimeWarning, stacklevel=2)
        kernel = None
    _LOADED.append(kernel)
    return kernel

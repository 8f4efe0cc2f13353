"""The pymunk model of the robot / quad-bundle / damper system under wind (Sect. 2.2.4, eq. 6-8).

Bodies
    * four sub-conductor mesh nodes (the planar stand-in for the ANCF cable elements): each tied to
      its rest point by a lateral and a vertical spring (pre-tensioned so that gravity and the
      robot's weight balance at the rest point) and to its neighbours by spacer springs, all damped;
    * a damper clamp, hammer weight and clamp bolt carried by every sub-conductor;
    * the platform, hung from the two upper sub-conductors by its walking wheels (a pivot on one,
      a groove on the other, so spacer stretching does not over-constrain it);
    * four revolute links (base, shoulder, elbow, wrist), the last carrying the socket-wrench tool.

Joints are torque driven within the limits of :class:`~sim2d.params.RobotParams` through geared,
viscously damped actuators (see :meth:`World.step`) and range-limited. Wind forces (eq. 6) are evaluated once per control step at mesh nodes of
every link, the platform and the conductors and applied at the nodes' points as body force plus
torque, which is the J^T F mapping of eq. 8. All shapes are sensors: contacts are detected
(robot against conductors, dampers, bolts, and non-adjacent links), not resolved, because any
collision ends the episode.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _lib

from sim2d import geometry
from sim2d.params import (AIR_DENSITY, CONTROL_DT, GRAVITY, NODE_SPRING_LENGTH, PHYSICS_SUBSTEPS, DamperModel,
                           SceneParams)
from sim2d.wind import PLATE_CD_MIN, PLATE_CD_RISE, PLATE_CL_AMP, PLATFORM_CD, WindField, plate_coefficients

# collision categories (bit masks); the pairs mirror geometry.collisions
CONDUCTOR, DAMPER, BOLT, PLATFORM, BASEL, UPPER, FORE, WRISTL, TOOL = (1 << i for i in range(9))
_ARM = BASEL | UPPER | FORE | WRISTL | TOOL
_OBST = CONDUCTOR | DAMPER | BOLT
_MASKS = {
    CONDUCTOR: _ARM,
    DAMPER: _ARM,
    BOLT: _ARM,
    PLATFORM: UPPER | FORE | WRISTL | TOOL,
    BASEL: _OBST | FORE | WRISTL | TOOL,
    UPPER: _OBST | PLATFORM | WRISTL | TOOL,
    FORE: _OBST | PLATFORM | BASEL,
    WRISTL: _OBST | PLATFORM | BASEL | UPPER,
    TOOL: _OBST | PLATFORM | BASEL | UPPER,
}
LINK_CATEGORIES = (BASEL, UPPER, FORE)
LINK_NAMES = ("base_link", "upper_arm", "forearm")


@dataclass
class WorldState:
    """Everything read off the bodies after a control step (world frame)."""

    platform: np.ndarray  #: (x, y, angle)
    platform_vel: np.ndarray  #: (vx, vy, omega)
    q: np.ndarray  #: joints (base, shoulder, elbow, wrist), rad
    qd: np.ndarray  #: joint velocities
    conductors: np.ndarray  #: (4, 2)
    conductor_vel: np.ndarray  #: (4, 2)
    pose: geometry.ArmPose
    wind: np.ndarray  #: (2,) wind vector of this step
    finite: bool
    max_speed: float


def _np_sum(values: list[float]) -> float:
    """Sum in numpy's order for a contiguous float64 vector (``np.sum``: pairwise, 8 accumulators)."""
    n = len(values)
    if n < 8:
        s = 0.0
        for v in values:
            s += v
        return s
    if n <= 128:
        r = list(values[:8])
        i, stop = 8, n - n % 8
        while i < stop:
            for j in range(8):
                r[j] += values[i + j]
            i += 8
        s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for v in values[i:]:
            s += v
        return s
    n2 = n // 2
    n2 -= n2 % 8
    return _np_sum(values[:n2]) + _np_sum(values[n2:])


class _Rig:
    """The pymunk objects of a scene that do not depend on the episode, built once per
    :class:`~sim2d.episode.Episode` and handed from one episode's :class:`World` to the next.

    Space, bodies, shapes and the springs with constant rest lengths are created here with
    placeholder states; :class:`World` places them for its episode. Only what a fresh space
    would not carry over is renewed per episode: the two wheel joints (their anchors depend on
    the wind-deflected start, and Chipmunk warm-starts joints from their accumulated impulse)
    and the contact arbiters (see :meth:`forget_contacts`). The bolt segment, whose end points
    depend on the head orientation, exists in both orientations, one of them in the space.
    """

    def __init__(self, params: SceneParams, damper: DamperModel) -> None:
        self.params, self.damper_model = params, damper
        self.space = space = pymunk.Space()
        space.gravity = (0.0, -GRAVITY)
        space.collision_slop = 0.0005  # m: the model is in metres
        self.names: dict[pymunk.Shape, str] = {}
        self._dampers: dict[tuple[int, str], geometry.DamperGeometry] = {}
        b, r = params.bundle, params.robot
        self.kx, self.ky = kx, ky = b.stiffness(b.lateral_frequency), b.stiffness(b.vertical_frequency)
        cx = 2 * b.damping_ratio * math.sqrt(kx * b.node_mass)
        cy = 2 * b.damping_ratio * math.sqrt(ky * b.node_mass)
        robot_weight = GRAVITY * (r.platform_mass + sum(r.link_masses))
        static = space.static_body
        self.conductors: list[pymunk.Body] = []
        for i, (x0, y0) in enumerate(b.rest_positions()):
            body = pymunk.Body(b.node_mass, float("inf"))
            load = b.node_mass * GRAVITY + (0.5 * robot_weight if y0 > 0 else 0.0)
            ell = NODE_SPRING_LENGTH  # the tension `load` makes sy a pendulum too: + load / ell laterally
            sx = pymunk.DampedSpring(static, body, (x0 - ell, y0), (0, 0), ell, kx, cx)
            sy = pymunk.DampedSpring(static, body, (x0, y0 + ell), (0, 0), ell - load / ky, ky, cy)
            dmp = self.damper(i, geometry.HEADS[0])  # clamp and weight do not depend on the head
            circle = self._shape(pymunk.Circle(body, b.radius), CONDUCTOR, f"conductor{i}")
            clamp = self._shape(pymunk.Poly(body, self._local(i, dmp.clamp)), DAMPER, f"clamp{i}")
            weight = self._shape(pymunk.Poly(body, self._local(i, dmp.weight)), DAMPER, f"weight{i}")
            space.add(body, sx, sy, circle, clamp, weight)
            self.conductors.append(body)
        self.bolt_in_space: list[pymunk.Shape | None] = [None] * 4
        self._bolts: dict[tuple[int, str], pymunk.Shape] = {}
        ks = b.spacer_stiffness
        cs = 2 * b.damping_ratio * math.sqrt(ks * b.node_mass)
        self.spacers = [pymunk.DampedSpring(self.conductors[i], self.conductors[j], (0, 0), (0, 0), 1.0, ks, cs)
                        for i, j in SPACER_PAIRS]  # rest lengths: set per episode
        space.add(*self.spacers)
        self.springs = [c for c in space.constraints if isinstance(c, pymunk.DampedSpring)]
        self.spring_ptrs = [c._constraint for c in self.springs]
        w, h = r.platform_size
        self.platform_moment = pymunk.moment_for_box(r.platform_mass, (w, h))
        self.platform = pymunk.Body(r.platform_mass + sum(r.link_masses), self.platform_moment)
        space.add(self.platform, self._shape(pymunk.Poly.create_box(self.platform, (w, h)), PLATFORM, "platform"))
        self.joints: tuple[pymunk.Constraint, ...] = ()
        self.links: list[pymunk.Body] = []
        self.link_shapes: list[pymunk.Shape] = []
        for k in range(4):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            half_l = 0.5 * r.link_lengths[k]
            if k < 3:
                shapes = [self._shape(pymunk.Segment(body, (-half_l, 0), (half_l, 0), r.link_radius),
                                      LINK_CATEGORIES[k], LINK_NAMES[k])]
            else:
                split = half_l - r.tool_length
                shapes = [
                    self._shape(pymunk.Segment(body, (-half_l, 0), (split, 0), r.link_radius), WRISTL, "wrist_link"),
                    self._shape(pymunk.Segment(body, (split, 0), (half_l, 0), r.tool_radius), TOOL, "tool"),
                ]
            space.add(body, *shapes)
            self.links.append(body)
            self.link_shapes += shapes
        self.used = False  #: set once a World has placed the rig
        self.constants = World._constants(params, self)
        self.kernel = _StepKernel.build(self)  #: the compiled step (None: the Python step)

    def _shape(self, shape: pymunk.Shape, category: int, name: str) -> pymunk.Shape:
        shape.sensor = True
        shape.filter = pymunk.ShapeFilter(categories=category, mask=_MASKS[category])
        self.names[shape] = name
        return shape

    def _local(self, i: int, pts) -> list[tuple[float, float]]:
        x0, y0 = self.params.bundle.rest_positions()[i]
        return [(float(px - x0), float(py - y0)) for px, py in pts]

    def damper(self, i: int, head: str) -> geometry.DamperGeometry:
        """Damper ``i`` with its bolt head ``head`` at the rest position (built once; read-only arrays)."""
        dmp = self._dampers.get((i, head))
        if dmp is not None:
            return dmp
        x0, y0 = self.params.bundle.rest_positions()[i]
        dmp = geometry.damper_geometry(i, np.array([0.0, 0.0]) + (x0, y0), head, self.damper_model)
        for v in vars(dmp).values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
        self._dampers[(i, head)] = dmp
        return dmp

    def use_bolt(self, i: int, head: str) -> None:
        """Put the bolt segment of damper ``i`` with its head ``head`` into the space."""
        shape = self._bolts.get((i, head))
        if shape is None:
            dmp = self.damper(i, head)
            root, tip = self._local(i, [dmp.bolt_root, dmp.bolt_head])
            shape = self._shape(pymunk.Segment(self.conductors[i], root, tip, dmp.bolt_radius), BOLT, f"bolt{i}")
            self._bolts[(i, head)] = shape
        old = self.bolt_in_space[i]
        if old is not shape:
            if old is not None:
                self.space.remove(old)
            self.space.add(shape)
            self.bolt_in_space[i] = shape

    def set_joints(self, *joints: pymunk.Constraint) -> None:
        """Replace the wheel joints (last in the space's constraint order, as in a fresh space)."""
        if self.joints:
            self.space.remove(*reversed(self.joints))
        self.space.add(*joints)
        self.joints = joints

    def forget_contacts(self) -> None:
        """Drop every contact arbiter, as a fresh space has none: every collision pair involves a
        link (see ``_MASKS``), and removing a shape removes its arbiters (Chipmunk calls the
        previous World's ``separate`` for those still touching). Chipmunk's own calls, in the order
        ``space.remove(*link_shapes); space.add(*link_shapes)`` makes them; pymunk's record of the space's
        shapes is left as it is (it would end the same, but for the shapes' order)."""
        space, remove, add = self.space._space, _lib.cpSpaceRemoveShape, _lib.cpSpaceAddShape
        shapes = [s._shape for s in self.link_shapes]
        for s in shapes:
            remove(space, s)
        for s in shapes:
            add(space, s)


SPACER_PAIRS = ((0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3))


class _StepKernel:
    """A rig's buffer for the compiled step of :mod:`sim2d.kernel`: constants written once, the step's inputs
    written only when the World's state did not come from the kernel's previous step."""

    def __init__(self, kernel, rig: _Rig) -> None:
        from sim2d import kernel as K

        ffi = kernel.ffi
        self.step_a, self.step_b, self.step, self.run = kernel.step_a, kernel.step_b, kernel.step, kernel.run
        self.unpack = ffi.unpack
        #: whole steps in one C call (False, for tests: the step's two C halves with the relative wind's angle and
        #: speed computed in Python between them)
        self.whole_steps = True
        self._ffi = ffi
        L = K.LAYOUT
        self.S = S = ffi.new("double[]", L["SIZE"][0])
        bodies = (rig.platform, *rig.conductors, *rig.links)
        self.P = ffi.new("void *[]", [kernel.pointer(b._body) for b in bodies])
        self.space = kernel.pointer(rig.space._space)
        self._keep = (kernel,)
        c = rig.constants
        p = rig.params
        r = p.robot
        npl = c["_n_per_link"]
        scalars = dict(dt=CONTROL_DT, sub_dt=CONTROL_DT / PHYSICS_SUBSTEPS, n_sub=PHYSICS_SUBSTEPS, n_per_link=npl,
                       base_mount=c["_base_mount"], platform_moment=c["_platform_moment"], gravity=GRAVITY,
                       platform_cd=PLATFORM_CD, plate_cd_min=PLATE_CD_MIN, plate_cd_rise=PLATE_CD_RISE,
                       plate_cl_amp=PLATE_CL_AMP, conductor_cd=float(p.bundle.drag_coefficient),
                       conductor_cl=float(p.bundle.lift_amplitude), link_radius=c["_link_radius"],
                       tool_radius=c["_tool_radius"], tool_length=c["_tool_length"])
        values = {"K_SCAL": [float(scalars[name]) for name in K.SCALARS], "K_DAMP": c["_damping_f"],
                  "K_LO": c["_lower_f"], "K_HI": c["_upper_f"], "K_LEN": c["_lengths_f"], "K_MASS": c["_masses_f"],
                  "K_INER": c["_inertia_f"], "K_OFF": [v for row in c["_offsets_f"] for v in row],
                  "K_AREA": c["_area_rho_f"]}
        for name, vals in values.items():
            off, n = L[name]
            assert len(vals) <= n, name
            S[off:off + len(vals)] = [float(v) for v in vals]
        self.nn = nn = 4 * npl + 5
        import numpy as _np

        def view(name: str) -> np.ndarray:
            off = L[name][0]
            return _np.frombuffer(ffi.buffer(S + off, 8 * nn), dtype=_np.float64)

        self.vx, self.vy, self.sig, self.spd = view("VX"), view("VY"), view("SIG"), view("SPD")
        self.i_u, self.i_q, self.i_wind, self.i_rows, self.i_ang, self.i_cs, self.i_sn, self.i_com = (
            L[n][0] for n in ("I_U", "I_QOLD", "I_WIND", "I_ROWS", "I_ANG", "I_CS", "I_SN", "I_COM"))
        self.out = S + L["O_QNEW"][0]
        self.n_out = L["SIZE"][0] - L["O_QNEW"][0]
        # the objects built from the last outputs (the inputs already in the buffer while the World holds them)
        self.rows_obj = self.ang_obj = self.q_obj = self.pts_obj = None
        self.checks: list[float] = []

    def new_doubles(self, values: list[float]):
        return self._ffi.new("double[]", values)

    @staticmethod
    def build(rig: _Rig) -> _StepKernel | None:
        from sim2d import kernel as K

        if rig.constants["_n_per_link"] > K.MAX_NODES_PER_LINK:
            return None
        kernel = K.load()
        return None if kernel is None else _StepKernel(kernel, rig)


class World:
    """One episode's scene. Build a new one at every reset; pass the previous episode's World as
    ``reuse`` to place its pymunk objects again instead of building new ones (same numbers as a
    fresh build; the previous World must not be stepped afterwards: it shares the space)."""

    def __init__(self, params: SceneParams, damper: DamperModel, heads: list[str], target: int,
                 q0: np.ndarray, wind: WindField, reuse: World | None = None) -> None:
        self.params = params
        self.damper_model = damper
        self.heads = list(heads)
        self.target = target
        self.wind = wind
        rig = reuse._rig if reuse is not None else None
        if rig is None or rig.params is not params or rig.damper_model is not damper:
            rig = _Rig(params, damper)
        self.dampers = [rig.damper(i, head) for i, head in enumerate(self.heads)]  # checks the heads
        if rig.used:
            rig.forget_contacts()
        rig.used = True
        self._rig = rig
        self.__dict__.update(rig.constants)
        self.space = rig.space
        self._dt = CONTROL_DT / PHYSICS_SUBSTEPS
        self._contacts: set[tuple[str, str]] = set()
        self._ever_contacts: set[tuple[str, str]] = set()
        self._names = rig.names
        self.time = 0.0
        self.last_wind = wind.velocity()
        self._place_bundle()
        self._place_robot(np.asarray(q0, dtype=float))
        self.space.on_collision(None, None, begin=self._on_begin, separate=self._on_separate)
        self._finish_build()
        self._acw = np.zeros((4, 2))

    @property
    def applied_conductor_wind(self) -> np.ndarray:
        """(4, 2) wind force on the sub-conductor nodes in the last step (N)."""
        a = self._acw
        if not isinstance(a, np.ndarray):  # the compiled step leaves 8 floats
            a = self._acw = np.array(a).reshape(4, 2)
        return a

    @applied_conductor_wind.setter
    def applied_conductor_wind(self, value: np.ndarray) -> None:
        self._acw = value

    # ------------------------------------------------------------------ placement
    @staticmethod
    def _place_body(body: pymunk.Body, position: tuple[float, float]) -> None:
        """At rest at ``position``, angle 0, no force: the state of a new body placed there."""
        p = body._body
        _lib.cpBodySetAngle(p, 0.0)
        _lib.cpBodySetPosition(p, position)
        _lib.cpBodySetVelocity(p, (0.0, 0.0))
        _lib.cpBodySetAngularVelocity(p, 0.0)
        _lib.cpBodySetForce(p, (0.0, 0.0))
        _lib.cpBodySetTorque(p, 0.0)

    def _place_bundle(self) -> None:
        b = self.params.bundle
        rig = self._rig
        kx, ky = rig.kx, rig.ky
        self.conductors: list[pymunk.Body] = rig.conductors
        # the initial static deflection under the mean wind, so the episode starts near equilibrium
        # aero_forces(tile(w0, (4, 1)), area, *conductor_coefficients(zeros(4), C_d, 0)) on floats: the same
        # force on every node (C_l = 0 * sin(0)), the same operations
        wx, wy = self.wind._velocity_f()
        q = 0.5 * AIR_DENSITY * (b.conductor_diameter * b.effective_length) * float(np.hypot(wx, wy))
        qd_, ql = q * float(b.drag_coefficient), q * (0.0 * 0.0)
        fx, fy = qd_ * wx + ql * -wy, qd_ * wy + ql * wx
        for i, (x0, y0) in enumerate(b.rest_positions()):
            self._place_body(self.conductors[i], (x0 + fx / kx, y0 + fy / ky))
            rig.use_bolt(i, self.heads[i])
        get_p, set_rest = _lib.cpBodyGetPosition, _lib.cpDampedSpringSetRestLength
        pos = [get_p(c._body) for c in self.conductors]
        for spring, (i, j) in zip(rig.spacers, SPACER_PAIRS):  # (pi - pj).length of pymunk's Vec2d
            dx, dy = pos[i].x - pos[j].x, pos[i].y - pos[j].y
            set_rest(spring._constraint, float(math.sqrt(dx**2 + dy**2)))

    def _place_robot(self, q0: np.ndarray) -> None:
        r = self.params.robot
        rig = self._rig
        c0, c1 = self.conductors[0], self.conductors[1]
        wheel0, wheel1 = c0.position, c1.position
        mid = (wheel0 + wheel1) / 2
        self.platform = plat = rig.platform
        self._place_body(plat, (mid.x, mid.y - r.platform_drop))
        _lib.cpBodySetMoment(plat._body, self._platform_moment)
        half = 0.5 * float((wheel1 - wheel0).length)
        rig.set_joints(
            pymunk.PivotJoint(plat, c0, (-half, r.platform_drop), (0, 0)),
            pymunk.GrooveJoint(plat, c1, (half - 0.1, r.platform_drop), (half + 0.1, r.platform_drop), (0, 0)),
        )
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(4)
        self.links: list[pymunk.Body] = rig.links
        self._link_omega = np.zeros(4)

    # ------------------------------------------------------------------ contacts
    def _on_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        pair = tuple(sorted((self._names.get(a, "?"), self._names.get(b, "?"))))
        self._contacts.add(pair)
        self._ever_contacts.add(pair)

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        self._contacts.discard(tuple(sorted((self._names.get(a, "?"), self._names.get(b, "?")))))

    def contacts_since(self, reset: bool = True) -> set[tuple[str, str]]:
        """Contacts begun during the last control step plus those still touching."""
        out = self._ever_contacts | self._contacts
        if reset:
            self._ever_contacts = set()
        return out

    # ------------------------------------------------------------------ dynamics
    # The hot path talks to Chipmunk through pymunk's cffi handles (``body._body``): one gather of
    # all body states per control step, one set of force/torque per body and sub-step. This is the
    # same work pymunk's properties do, without their Python wrappers (4x faster here).
    #
    # All per-step 2-D arithmetic is done on plain Python floats (numpy's per-call overhead
    # dominates on arrays of 4-17 elements). It reproduces the former vectorised formulation
    # operation for operation, in the same order, so the numbers are bit-identical: the relative
    # wind's angle is libm's atan2 (``math.atan2``; numpy's SIMD arctan2 differs in the last bit on
    # some CPUs), its speed numpy's hypot (libm's), and sums follow numpy's summation order (see :func:`_np_sum`).
    @staticmethod
    def _constants(params: SceneParams, rig: _Rig) -> dict:
        """The World attributes that depend on the parameters only (computed once per rig; the
        arrays are shared by its Worlds and never written)."""
        r, b = params.robot, params.bundle
        if len(r.link_lengths) != 4:
            raise ValueError("the planar arm has four joints (base, shoulder, elbow, wrist)")
        n = r.wind_nodes_per_link
        frac = (np.arange(n) + 0.5) / n - 0.5  # node positions along each link, relative to its centre
        c = dict(_platform_moment=rig.platform_moment, _damping=np.array(r.joint_damping),
                 _n_per_link=n, _n_link_nodes=4 * n,
                 _node_offsets=np.array(r.link_lengths)[:, None] * frac[None, :],
                 _node_areas=np.concatenate([
                     np.repeat(np.array(r.link_lengths) * r.link_depth / n, n),
                     [r.platform_size[0] * 0.3],  # platform frontal area (0.3 m deep)
                     np.full(4, b.conductor_diameter * b.effective_length),
                 ]),
                 _ptrs=[body._body for body in (rig.platform, *rig.conductors)],
                 _link_ptrs=[body._body for body in rig.links], _space_step=rig.space.step,
                 _lengths=np.array(r.link_lengths), _masses=np.array(r.link_masses),
                 _rates_max=np.array(r.max_rates), _lower=np.array(r.joint_lower), _upper=np.array(r.joint_upper),
                 _rest=np.array(b.rest_positions()))
        # plain-float copies of the constants for the hot path
        c.update(_lengths_f=c["_lengths"].tolist(), _masses_f=c["_masses"].tolist(),
                 _lower_f=c["_lower"].tolist(), _upper_f=c["_upper"].tolist(), _damping_f=c["_damping"].tolist(),
                 _offsets_f=c["_node_offsets"].tolist(),
                 _area_rho_f=(0.5 * AIR_DENSITY * c["_node_areas"]).tolist(),  # (0.5*rho)*A, as eq. 6 groups it
                 _inertia_f=(c["_lengths"] ** 2 / 12.0).tolist(),
                 _base_mount=float(r.base_mount), _tool_length=float(r.tool_length),
                 _link_radius=float(r.link_radius), _tool_radius=float(r.tool_radius),
                 _rest_f=[tuple(map(float, p)) for p in b.rest_positions()])
        for v in c.values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
        return c

    def _finish_build(self) -> None:
        self._bolt_heads_f = [tuple(d.bolt_head.tolist()) for d in self.dampers]
        self._scene_rest = _scene_rest(self.dampers)
        self._q_f = self.q.tolist()
        self._damper_cache: dict[int, geometry.DamperGeometry] = {}
        self._version = 0  #: bumped whenever the bodies move (step, set_q): keys per-step caches
        self._state = self._gather()
        self._com_vel = np.zeros((4, 2))
        self._com_vel_f = [(0.0, 0.0)] * 4
        self._link_omega_f = [0.0] * 4
        self._place_links(self._arm_pose(self.q, self._state[0][:3]), np.zeros(4))

    def _gather(self) -> list[tuple[float, float, float, float, float, float]]:
        """x, y, angle, vx, vy, omega of the platform and the 4 conductor nodes (5 rows of floats).

        The conductor nodes have an infinite moment of inertia, so their angle and angular
        velocity stay exactly 0 and are not read back."""
        get_p, get_v = _lib.cpBodyGetPosition, _lib.cpBodyGetVelocity
        ptrs = self._ptrs
        p = ptrs[0]
        pos, vel = get_p(p), get_v(p)
        rows = [(pos.x, pos.y, _lib.cpBodyGetAngle(p), vel.x, vel.y, _lib.cpBodyGetAngularVelocity(p))]
        for p in ptrs[1:]:
            pos, vel = get_p(p), get_v(p)
            rows.append((pos.x, pos.y, 0.0, vel.x, vel.y, 0.0))
        return rows

    def _arm_pose_f(self, q: list[float], px: float, py: float, pa: float):
        """Joint points (5 of x, y) base..tool tip, absolute link angles (4) and their cosines and
        sines for joints ``q`` on the platform pose ``(px, py, pa)``.

        The order of operations is that of the array form: angles ``pa + cumsum(q)``, points
        ``base + cumsum(lengths * (cos, sin))``."""
        cos, sin = math.cos, math.sin
        q0, q1, q2, q3 = q
        c1 = q0 + q1
        c2 = c1 + q2
        ang = [pa + q0, pa + c1, pa + c2, pa + (c2 + q3)]
        cs = [cos(a) for a in ang]
        sn = [sin(a) for a in ang]
        l0, l1, l2, l3 = self._lengths_f
        bm = self._base_mount
        bx, by = px + bm * -sin(pa), py + bm * cos(pa)
        sx, sy = l0 * cs[0], l0 * sn[0]
        p1 = (bx + sx, by + sy)
        sx, sy = sx + l1 * cs[1], sy + l1 * sn[1]
        p2 = (bx + sx, by + sy)
        sx, sy = sx + l2 * cs[2], sy + l2 * sn[2]
        p3 = (bx + sx, by + sy)
        sx, sy = sx + l3 * cs[3], sy + l3 * sn[3]
        return [(bx, by), p1, p2, p3, (bx + sx, by + sy)], ang, cs, sn

    def _arm_pose(self, q, platform) -> tuple[list[tuple[float, float]], list[float]]:
        """Joint points (5 of x, y) base..tool tip and absolute link angles (4) for ``q`` on ``platform``."""
        q = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
        pts, ang, _, _ = self._arm_pose_f(q, float(platform[0]), float(platform[1]), float(platform[2]))
        return pts, ang

    def _place_links(self, arm, link_omega, com_vel=None) -> None:
        """Put the links at ``arm`` = (points, angles) with the given rates."""
        pts, ang = arm
        pts = [tuple(p) for p in pts.tolist()] if isinstance(pts, np.ndarray) else pts
        ang = ang.tolist() if isinstance(ang, np.ndarray) else list(ang)
        omega = link_omega.tolist() if isinstance(link_omega, np.ndarray) else list(link_omega)
        if com_vel is None:
            vel = [(0.0, 0.0)] * 4
        else:
            vel = [tuple(v) for v in com_vel.tolist()] if isinstance(com_vel, np.ndarray) else com_vel
        self._set_links(pts, ang, [math.cos(a) for a in ang], [math.sin(a) for a in ang], omega, vel)

    def _set_links(self, pts, ang, cs, sn, omega, vel) -> None:
        com = [(0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])) for a, b in zip(pts[:-1], pts[1:])]
        set_p, set_a = _lib.cpBodySetPosition, _lib.cpBodySetAngle
        set_v, set_w = _lib.cpBodySetVelocity, _lib.cpBodySetAngularVelocity
        if vel is None:  # positions only (the rates are already set)
            for p, c, a in zip(self._link_ptrs, com, ang):
                set_p(p, c)
                set_a(p, a)
        else:
            for p, c, a, v, w in zip(self._link_ptrs, com, ang, vel, omega):
                set_p(p, c)
                set_a(p, a)
                set_v(p, v)
                set_w(p, w)
        self._pts, self._ang, self._com, self._cs, self._sn = pts, ang, com, cs, sn

    def _loads(self) -> tuple[list[tuple[float, float]], list[float]]:
        """Force (5 of fx, fy) and torque (5) on platform and conductors for this control step.

        Wind (eq. 6) at every mesh node: 3 per link, 1 on the platform, 1 per conductor. The arm is
        carried by the platform body as a rigid load: its mass is part of the platform's mass (so
        pymunk's gravity acts on it), the moment of its weight about the platform centre and the
        links' nodal wind forces are added here, and the platform's moment of inertia is updated
        to the arm's configuration every step (rigid–flexible coupling of eq. 7; the J^T F of eq. 8).

        Eq. 6 per node: ``F = 0.5*rho*A*|v_r| * (C_d*v_r + C_l*v_r rotated +90 deg)`` (see
        :func:`sim2d.wind.aero_forces`), with the plate coefficients of the links (:func:`sim2d.wind.plate_coefficients`'s
        constants, inlined for speed and tested equal), ``PLATFORM_CD`` and no lift on the platform, and the
        conductor coefficients on the sub-conductor nodes.
        """
        st = self._state
        ang, com, cs, sn = self._ang, self._com, self._cs, self._sn
        wx, wy = self.last_wind.tolist()
        sin = math.sin
        plat_x, plat_y = st[0][0], st[0][1]
        # link mesh nodes: offsets from the link centres -> lever arms about the platform centre,
        # node velocities -> relative wind
        vx, vy, lx, ly = [], [], [], []
        for k in range(4):
            ck, sk, wk = cs[k], sn[k], self._link_omega_f[k]
            cvx, cvy = self._com_vel_f[k]
            cx, cy = com[k]
            for off in self._offsets_f[k]:
                rx, ry = off * ck, off * sk
                vx.append(wx - (cvx + wk * -ry))
                vy.append(wy - (cvy + wk * rx))
                lx.append((cx + rx) - plat_x)
                ly.append((cy + ry) - plat_y)
        for row in st:  # platform, then the conductor nodes
            vx.append(wx - row[3])
            vy.append(wy - row[4])
        sigma = list(map(math.atan2, vy, vx))  # libm's, as the compiled step (sim2d.kernel)
        speed = np.hypot(vx, vy).tolist()
        nl, npl = self._n_link_nodes, self._n_per_link
        arho = self._area_rho_f
        terms = []
        sfx = sfy = 0.0
        i = 0
        for k in range(4):  # links: flat-plate coefficients against the angle to the link axis
            a = ang[k]
            for _ in range(npl):
                x = sigma[i] - a
                s = sin(x)
                q = arho[i] * speed[i]
                qd_, ql = q * (PLATE_CD_MIN + PLATE_CD_RISE * s * s), q * (PLATE_CL_AMP * sin(2.0 * x))
                ux, uy = vx[i], vy[i]
                fx, fy = qd_ * ux + ql * -uy, qd_ * uy + ql * ux
                sfx += fx
                sfy += fy
                terms.append(lx[i] * fy - ly[i] * fx)
                i += 1
        q = arho[nl] * speed[nl]  # platform: no lift
        qd_, ql = q * PLATFORM_CD, q * 0.0
        ux, uy = vx[nl], vy[nl]
        force = [((qd_ * ux + ql * -uy) + sfx, (qd_ * uy + ql * ux) + sfy)]
        b = self.params.bundle
        cd_c, cl_amp = float(b.drag_coefficient), float(b.lift_amplitude)
        for i in range(nl + 1, nl + 5):  # conductors
            q = arho[i] * speed[i]
            qd_, ql = q * cd_c, q * (cl_amp * sin(2.0 * sigma[i]))
            ux, uy = vx[i], vy[i]
            force.append((qd_ * ux + ql * -uy, qd_ * uy + ql * ux))
        weight = arm_moment = 0.0
        for m, (cx, cy), i12 in zip(self._masses_f, com, self._inertia_f):
            rcx, rcy = cx - plat_x, cy - plat_y
            weight += m * rcx
            arm_moment += m * ((rcx * rcx + rcy * rcy) + i12)
        moment = float(_np_sum(terms) - GRAVITY * weight)
        self._arm_moment = float(arm_moment)
        self.applied_conductor_wind = np.array(force[1:])
        return force, [moment, 0.0, 0.0, 0.0, 0.0]

    def step(self, u: np.ndarray) -> None:
        """Advance one control step (0.1 s) with joint torques ``u`` (already within the limits).

        Runs the compiled step of :mod:`sim2d.kernel` when it is available, else :meth:`_step_python`
        (the same numbers; the reference)."""
        k = self._rig.kernel
        if k is None:
            return self._step_python(u)
        self.last_wind = self.wind.step(CONTROL_DT)
        self._step_kernel(k, u)

    def _step_kernel(self, k: _StepKernel, u, winds: list[float] | None = None) -> None:
        """:meth:`step` through the compiled step; with ``winds`` (x, y per step, the WindField already
        advanced), ``len(winds) // 2`` steps at once with the torques ``u`` held (:meth:`settle`)."""
        S = k.S
        i = k.i_u
        S[i:i + 4] = u.tolist() if isinstance(u, np.ndarray) else [float(v) for v in u]
        if winds is None:
            i = k.i_wind
            S[i:i + 2] = self.last_wind.tolist()
        if self.q is not k.q_obj:
            i = k.i_q
            S[i:i + 4] = self.q.tolist()
        if self._state is not k.rows_obj:
            i = k.i_rows
            S[i:i + 30] = [v for row in self._state for v in row]
        if self._ang is not k.ang_obj:
            S[k.i_ang:k.i_ang + 4] = self._ang
            S[k.i_cs:k.i_cs + 4] = self._cs
            S[k.i_sn:k.i_sn + 4] = self._sn
            i = k.i_com
            S[i:i + 8] = [v for c in self._com for v in c]
        if winds is not None:
            n = len(winds) // 2
            failed = k.run(S, k.P, k.space, n, k.new_doubles(winds))
        elif k.whole_steps:
            n = 1
            failed = k.step(S, k.P, k.space)
        else:
            n = 1
            failed = k.step_a(S, k.P)
            if not failed:
                k.sig[:] = list(map(math.atan2, k.vy.tolist(), k.vx.tolist()))
                np.hypot(k.vx, k.vy, out=k.spd)
                failed = k.step_b(S, k.P, k.space)
        if failed:  # as math.sin / math.cos of an infinite angle in the Python step
            k.q_obj = k.rows_obj = k.ang_obj = None
            raise ValueError("math domain error")
        v = k.unpack(k.out, k.n_out)
        self.qd = np.array(v[4:8])
        self._link_omega_f = v[8:12]
        self._com_vel_f = [(v[12], v[13]), (v[14], v[15]), (v[16], v[17]), (v[18], v[19])]
        self._acw = v[22:30]
        self._arm_moment = v[31]
        for _ in range(n):
            self.time += CONTROL_DT
        q_new = v[0:4]
        self.q = k.q_obj = np.array(q_new)
        self._q_f = q_new
        self._state = k.rows_obj = [tuple(v[32:38]), tuple(v[38:44]), tuple(v[44:50]), tuple(v[50:56]),
                                    tuple(v[56:62])]
        self._pts = [(v[62], v[63]), (v[64], v[65]), (v[66], v[67]), (v[68], v[69]), (v[70], v[71])]
        self._ang = k.ang_obj = v[72:76]
        self._cs, self._sn = v[76:80], v[80:84]
        self._com = [(v[84], v[85]), (v[86], v[87]), (v[88], v[89]), (v[90], v[91])]
        k.pts_obj = self._pts
        k.checks = v[92:99]  # finite, fastest body, self-collision flags: for the pose of k.pts_obj
        self._damper_cache.clear()
        self._version += 1

    def _step_python(self, u: np.ndarray) -> None:
        """:meth:`step` in Python (the reference of the compiled step).

        Actuators: each joint is a geared motor whose viscous damping b (``joint_damping``)
        dominates the link inertia (I/b of a few ms, far below the 0.1 s control step), so we use
        its quasi-static limit: the joint rate is u / b, stopped at the joint's range. The arm is
        therefore moved kinematically relative to the platform, while its weight, inertia and wind
        loads act back on the platform and through the wheels on the conductors (the inertial
        loads of the arm's motion relative to the platform are neglected: rates are <= 1 rad/s).
        """
        self.last_wind = self.wind.step(CONTROL_DT)
        dt = CONTROL_DT
        u = u.tolist() if isinstance(u, np.ndarray) else [float(v) for v in u]
        q_old = self.q.tolist()
        q_new = []
        for uk, b, qk, lo, hi in zip(u, self._damping_f, q_old, self._lower_f, self._upper_f):
            v = qk + (uk / b) * dt
            q_new.append(hi if v > hi else (lo if v < lo else v))
        self.qd = np.array([(a - b) / dt for a, b in zip(q_new, q_old)])
        # link rates: from the present pose to the pose at the platform's predicted next pose
        p0 = self._state[0]
        pts1, ang1, _, _ = self._arm_pose_f(q_new, p0[0] + dt * p0[3], p0[1] + dt * p0[4], p0[2] + dt * p0[5])
        com_vel = [(((0.5 * (a[0] + b[0])) - c[0]) / dt, ((0.5 * (a[1] + b[1])) - c[1]) / dt)
                   for a, b, c in zip(pts1[:-1], pts1[1:], self._com)]
        omega = [(a1 - a0) / dt for a1, a0 in zip(ang1, self._ang)]
        self._link_omega_f, self._com_vel_f = omega, com_vel
        set_v, set_w = _lib.cpBodySetVelocity, _lib.cpBodySetAngularVelocity
        for p, v, w in zip(self._link_ptrs, com_vel, omega):  # the links already sit at _pts/_ang
            set_v(p, v)
            set_w(p, w)
        force, torque = self._loads()
        ptrs = self._ptrs
        _lib.cpBodySetMoment(ptrs[0], self._platform_moment + self._arm_moment)
        set_force, set_torque, step, sub_dt = _lib.cpBodySetForce, _lib.cpBodySetTorque, self._space_step, self._dt
        for sub in range(PHYSICS_SUBSTEPS):
            for p, fv in zip(ptrs, force):
                set_force(p, fv)
            # Chipmunk zeroes forces and torques after every step: the conductors' zero torques
            # need setting only once, the platform's moment every sub-step
            if sub == 0:
                for p, t in zip(ptrs, torque):
                    set_torque(p, t)
            else:
                set_torque(ptrs[0], torque[0])
            step(sub_dt)
        self.time += CONTROL_DT
        self.q = np.array(q_new)
        self._q_f = q_new
        self._state = st = self._gather()
        p0 = st[0]
        pts, ang, cs, sn = self._arm_pose_f(q_new, p0[0], p0[1], p0[2])
        # kinematic bodies keep the rates set above through the space step: only move them
        self._set_links(pts, ang, cs, sn, None, None)
        self._damper_cache.clear()
        self._version += 1

    def step_bare(self) -> None:
        """One control step of the same space with no wind, motors or readout (for benchmarks)."""
        for _ in range(PHYSICS_SUBSTEPS):
            self._space_step(self._dt)

    # ------------------------------------------------------------------ readout
    def _tool_left(self) -> tuple[float, float]:
        tip = self._pts[4]
        tl = self._tool_length
        return (tip[0] - tl * self._cs[3], tip[1] - tl * self._sn[3])

    def read(self) -> WorldState:
        return self._state_from(self._snapshot())

    def _snapshot(self) -> tuple:
        """The float readout of this instant, by reference (every step replaces these objects
        rather than mutating them): body rows, joint points, link angles, their cosines and
        sines, q (list and array), qd, wind. :meth:`_state_from` turns it into a WorldState."""
        return (self._state, self._pts, self._ang, self._cs, self._sn, self._q_f, self.q, self.qd, self.last_wind)

    def _state_from(self, snap: tuple) -> WorldState:
        rows, pts_f, ang, cs, sn, _, q_arr, qd_arr, wind = snap
        st = np.array(rows)
        pts = np.array(pts_f)
        tip = pts_f[4]
        tl = self._tool_length
        pose = geometry._frozen(geometry.ArmPose, base=pts[0], shoulder=pts[1], elbow=pts[2], wrist=pts[3],
                                tool_left=np.array((tip[0] - tl * cs[3], tip[1] - tl * sn[3])), tool_tip=pts[4],
                                tool_angle=ang[3])
        q = q_arr.copy()
        total = float(st.sum()) + float(q.sum())  # finite iff every entry is (else exact check below)
        finite = total - total == 0.0 or bool(np.isfinite(st).all() and np.isfinite(q).all())
        max_speed = max(np.hypot(st[:, 3], st[:, 4]).tolist()) if finite else float("inf")
        return WorldState(st[0, :3], st[0, 3:6], q, qd_arr.copy(), st[1:, :2], st[1:, 3:5], pose,
                          wind.copy(), finite, max_speed)

    @staticmethod
    def _faulty(snap: tuple, max_speed: float) -> bool:
        """``not state.finite or state.max_speed > max_speed`` for the WorldState of ``snap``,
        decided on floats (numpy's hypot, as WorldState uses, only for a speed within 1e-9 of
        the limit)."""
        rows, q = snap[0], snap[5]
        total = sum(map(sum, rows)) + sum(q)
        if not total - total == 0.0:
            if not all(math.isfinite(v) for row in rows for v in row) or not all(math.isfinite(v) for v in q):
                return True
        fast = max(math.hypot(r[3], r[4]) for r in rows)
        if fast > max_speed * (1.0 + 1e-9):
            return True
        if fast < max_speed * (1.0 - 1e-9):
            return False
        return max(np.hypot([r[3] for r in rows], [r[4] for r in rows]).tolist()) > max_speed

    def _faulty_now(self, max_speed: float) -> bool:
        """``_faulty(self._snapshot(), max_speed)``, from the compiled step's checks when it made this state
        (its libm hypot may differ from math.hypot in the last bit: only a speed within 1e-9 of the limit,
        which the exact rule decides, could tell them apart)."""
        k = self._rig.kernel
        if k is None or k.rows_obj is not self._state or k.pts_obj is not self._pts:
            return self._faulty(self._snapshot(), max_speed)
        finite, fast = k.checks[0], k.checks[1]
        if not finite:
            return True
        if fast > max_speed * (1.0 + 1e-9):
            return True
        if fast < max_speed * (1.0 - 1e-9):
            return False
        return self._faulty(self._snapshot(), max_speed)

    def _bolt_head_f(self, k: int) -> tuple[float, float]:
        """``damper_now(k).bolt_head`` as floats, from the gathered state (call right after a step)."""
        row = self._state[1 + k]
        rx, ry = self._rest_f[k]
        bx, by = self._bolt_heads_f[k]
        return bx + (row[0] - rx), by + (row[1] - ry)

    def set_q(self, q: np.ndarray) -> None:
        """Place the arm at rest at ``q`` (used at reset, before any physics step)."""
        self.q = np.array(q, dtype=float)
        self._q_f = q_f = self.q.tolist()
        self.qd = np.zeros(4)
        self._link_omega = np.zeros(4)
        self._com_vel = np.zeros((4, 2))
        self._link_omega_f = [0.0] * 4
        self._com_vel_f = [(0.0, 0.0)] * 4
        p0 = self._state[0]  # _place_links(_arm_pose(q, platform), zeros): the same cosines and sines
        pts, ang, cs, sn = self._arm_pose_f(q_f, float(p0[0]), float(p0[1]), float(p0[2]))
        self._set_links(pts, ang, cs, sn, [0.0] * 4, [(0.0, 0.0)] * 4)
        self._damper_cache.clear()
        self._version += 1

    def settle(self, steps: int = 10, damping_factor: float = 30.0) -> None:
        """Bring the line and platform to rest under the arm's current load (heavily damped steps
        with the arm held still), so that an episode starts from a stationary robot (Sect. 4.2).

        The world's clock is put back, the wind's is not: each call steps the wind ``steps`` control steps
        (1 s) ahead of the world, turbulence and gust timing included. After a reset the wind therefore reads
        1 s ahead of the episode's clock for a ``free`` start, 2 s for the other starts (settled twice), and
        1 s (2 s) more for every start rejected as colliding; a gust drawn to start at wind time t_g begins
        at episode time t_g minus that offset (docs/departures.md M6)."""
        rig = self._rig
        set_damping = _lib.cpDampedSpringSetDamping
        saved = [_lib.cpDampedSpringGetDamping(c) for c in rig.spring_ptrs]  # the DampedSprings, in the space's order
        for c, d in zip(rig.spring_ptrs, saved):
            set_damping(c, max(d * damping_factor, 1e-9))
        t, wind = self.time, self.last_wind
        zeros = [0.0] * 4
        k = rig.kernel
        if k is not None and k.whole_steps and steps > 0:  # all steps in one call (the same wind draws, at once)
            self._step_kernel(k, zeros, self.wind.advance(CONTROL_DT, steps))
        else:
            for _ in range(steps):
                self.step(zeros)
        for c, d in zip(rig.spring_ptrs, saved):
            set_damping(c, d)
        set_v, set_w = _lib.cpBodySetVelocity, _lib.cpBodySetAngularVelocity
        for p in self._ptrs:  # the platform and the conductors
            set_v(p, (0.0, 0.0))
            set_w(p, 0.0)
        self.time, self.last_wind = t, wind
        self.qd = np.zeros(4)
        self._state = self._gather()
        self.set_q(self.q)
        self.contacts_since(reset=True)

    def self_collisions(self) -> list[str]:
        """Contacts between non-adjacent links (kinematic bodies do not collide in Chipmunk)."""
        k = self._rig.kernel
        if k is not None and k.pts_obj is self._pts:  # the compiled step checked this pose
            flags = k.checks[2:]
            if not any(flags):
                return []
            return [f"{a}-{b}" for (a, b), f in zip(geometry.NON_ADJACENT, flags) if f]
        p = self._pts
        tl = self._tool_left()
        r, rt = self._link_radius, self._tool_radius
        caps = {"base_link": (*p[0], *p[1], r), "upper_arm": (*p[1], *p[2], r), "forearm": (*p[2], *p[3], r),
                "wrist_link": (*p[3], *tl, r), "tool": (*tl, *p[4], rt)}
        seg = geometry._seg_dist
        hits = []
        for a, b in geometry.NON_ADJACENT:
            ax0, ay0, ax1, ay1, ra = caps[a]
            bx0, by0, bx1, by1, rb = caps[b]
            reach = ra + rb
            # bounding boxes further apart than the radii (plus 1 nm against rounding): no contact
            far = reach + 1e-9
            if (min(bx0, bx1) - max(ax0, ax1) > far or min(ax0, ax1) - max(bx0, bx1) > far
                    or min(by0, by1) - max(ay0, ay1) > far or min(ay0, ay1) - max(by0, by1) > far):
                continue
            if seg(ax0, ay0, ax1, ay1, bx0, by0, bx1, by1) < reach:
                hits.append(f"{a}-{b}")
        return hits

    def _damper_offset(self, k: int) -> tuple[float, float]:
        """Sub-conductor ``k``'s current displacement from its rest position (m), read from its body."""
        pos = _lib.cpBodyGetPosition(self._ptrs[1 + k])
        rx, ry = self._rest_f[k]
        return pos.x - rx, pos.y - ry

    def damper_now(self, k: int) -> geometry.DamperGeometry:
        """Damper ``k`` moved with its sub-conductor's current displacement."""
        cached = self._damper_cache.get(k)
        if cached is not None:
            return cached
        d = self.dampers[k]
        off = np.array(self._damper_offset(k))
        out = geometry._frozen(geometry.DamperGeometry, conductor=d.conductor, head=d.head, clamp=d.clamp + off,
                               weight=d.weight + off, bolt_root=d.bolt_root + off, bolt_head=d.bolt_head + off,
                               axis_out=d.axis_out, bolt_radius=d.bolt_radius, travel=d.travel)
        self._damper_cache[k] = out
        return out

    def scene_numbers(self, state: WorldState, progress: float) -> list[float] | None:
        """``sim2d.kernel.scene_numbers(self.scene_geometry(state, progress), robot)`` as floats, without building
        the scene: the same float operations (each damper point plus its sub-conductor's displacement, the
        target's head less its travel), so the same numbers (tests/test_proximity.py); None where that would be
        None. The proximity sensor's hot path (A32): plain floats, as numpy's per-call cost outweighs 80 adds."""
        if self._scene_rest is None:
            return None
        vals = state.conductors.ravel().tolist()
        for k, (rest, radius) in enumerate(self._scene_rest):
            ox, oy = self._damper_offset(k)
            moved = [v + (oy if i & 1 else ox) for i, v in enumerate(rest)]
            if k == self.target:  # DamperGeometry.head_at: head - progress * travel * axis_out
                d = self.dampers[k]
                shift = progress * d.travel * d.axis_out
                moved[18], moved[19] = moved[18] - float(shift[0]), moved[19] - float(shift[1])
            vals += moved
            vals.append(radius)
        return vals + geometry.platform_polygon(state.platform, self.params.robot).ravel().tolist()

    def scene_geometry(self, state: WorldState, progress: float) -> geometry.SceneGeometry:
        return geometry.SceneGeometry(
            conductors=state.conductors, conductor_radius=self.params.bundle.radius,
            dampers=tuple(self.damper_now(k) for k in range(4)), target=self.target,
            platform=state.platform, bolt_progress=progress,
        )

    def mechanical_energy(self) -> float:
        """Kinetic + gravitational + spring energy of the whole system (for the passivity test).

        The arm's mass rides in the platform body; its potential energy is counted at the links'
        own centres of mass, consistent with the weight moment applied in :meth:`_loads`.
        """
        e = 0.0
        arm_mass = float(self._masses.sum())
        for body in (self.platform, *self.conductors):
            v = body.velocity
            e += 0.5 * body.mass * (v.x * v.x + v.y * v.y)
            if math.isfinite(body.moment):
                e += 0.5 * body.moment * body.angular_velocity ** 2
            own = body.mass - (arm_mass if body is self.platform else 0.0)
            e += own * GRAVITY * body.position.y
        e += GRAVITY * float(np.sum(self._masses * np.array([c[1] for c in self._com])))
        for c in self.space.constraints:
            if isinstance(c, pymunk.DampedSpring) and c.stiffness > 0:
                pa = c.a.local_to_world(c.anchor_a)
                pb = c.b.local_to_world(c.anchor_b)
                e += 0.5 * c.stiffness * ((pa - pb).length - c.rest_length) ** 2
        return e


def _scene_rest(dampers: list[geometry.DamperGeometry]) -> list[tuple[list[float], float]] | None:
    """Each damper's points at rest as 20 floats (clamp, weight, bolt root, bolt head) and its bolt radius, as
    :meth:`World.scene_numbers` moves them; None unless every polygon is a quadrilateral."""
    if any(d.clamp.shape != (4, 2) or d.weight.shape != (4, 2) for d in dampers):
        return None
    return [(np.concatenate([d.clamp.ravel(), d.weight.ravel(), d.bolt_root, d.bolt_head]).tolist(),
             float(d.bolt_radius)) for d in dampers]

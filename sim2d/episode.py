"""One episode of the robot / line / wind scene: start-state sampling, stepping, bookkeeping.

:class:`Episode` is what every Gymnasium env in :mod:`sim2d.envs` drives. It owns the pymunk
:class:`~sim2d.world.World`, the target damper, the tightening progress, the collision and
physics-fault checks, the end-tool path length, and it builds the Table 1 state vector with the
wind-driven observation disturbance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim2d import geometry, tasks
from sim2d.params import (CONTROL_DT, DamperModel, Difficulty, SceneParams, get_damper, get_difficulty)
from sim2d.wind import WindField, WindSpec

START_KINDS = ("free", "standoff", "engaged", "handover", "seated", "reseat")
HANDOVER_TIP_RADIUS = 0.04  # m, tip within the global sub-goal's tolerance of the stand-off point (TaskThresholds)
HANDOVER_ANGLE = 0.25  # rad, tool angle off the bolt axis at a global hand-over (wrist within ~6 cm)
SEATED_GAP = 0.008  # m, a "seated" start: tip up to the approach sub-goal's 8 mm in front of the head
SEATED_LATERAL = 0.0015  # m, lateral std of a "seated" start (engagement needs < 6 mm coaxiality)
SEATED_ANGLE = 0.03  # rad, posture std of a "seated" start (the approach sub-goal allows 0.08)
#: a "reseat" start (A34) is a "seated" one half of the time, and otherwise a socket slipped off the head:
#: tip up to 2 cm in front of it and 1 cm off the axis, tool angle up to 0.12 rad off (eq. 11 engages at 6 mm)
SLIPPED_GAP, SLIPPED_LATERAL, SLIPPED_ANGLE = 0.02, 0.01, 0.12
TIGHTENING_MODES = ("feed", "spin")  #: how the bolt advances: by axial feed (the paper's reading) or by spin (A26)
MAX_WIND = 5.4  # m/s, Beaufort 3: the observation disturbance is scaled to it


def _choice(rng: np.random.Generator, options):
    """``rng.choice(options)`` of a short sequence, as the element itself: the same draw
    (Generator.choice picks ``rng.integers(0, len(options))``) without the array conversion."""
    if not options:
        raise ValueError("no options to choose from")
    return options[int(rng.integers(0, len(options)))]


@dataclass
class StepReport:
    """What one control step did (besides moving the world)."""

    collision: bool
    contacts: list[str]
    physics_fault: bool
    effort: float  #: sum over joints of (u_i / u_limit_i)^2


class Episode:
    """A scene with one target bolt; reset it with a numpy Generator, step it with joint torques."""

    def __init__(self, damper: str | DamperModel = "FD-5", difficulty: str | Difficulty = "low",
                 wind: float | None = None, wind_angle: float | None = None,
                 params: SceneParams | None = None, tightening: str = "feed") -> None:
        if tightening not in TIGHTENING_MODES:
            raise ValueError(f"tightening {tightening!r}: allowed {', '.join(map(repr, TIGHTENING_MODES))}")
        #: ``feed``: the engaged socket's axial depth is the bolt's progress (the approach can screw the bolt
        #: down by pushing); ``spin``: only the socket's spin torque turns the bolt in (:class:`SocketParams`, A26)
        self.tightening = tightening
        self._seated = tightening == "spin"
        self.params = params or SceneParams()
        self.damper_model = get_damper(damper) if isinstance(damper, str) else damper
        self.difficulty = get_difficulty(difficulty) if isinstance(difficulty, str) else difficulty
        if wind is not None and not (0.0 <= float(wind) <= 30.0 and math.isfinite(float(wind))):
            raise ValueError(f"wind {wind!r}: allowed a mean speed in 0..30 m/s, or None for random")
        self.wind_override = None if wind is None else float(wind)
        self.wind_angle = wind_angle
        self.world = None
        self.rest = np.array(self.params.bundle.rest_positions())
        self._limits = np.array(self.params.robot.torque_limits)
        self._limits_f = self._limits.tolist()
        self._rest_f = self.rest.ravel().tolist()
        self._rest_platform_y = 0.5 * self.params.bundle.spacing - self.params.robot.platform_drop
        self._eval_cache: tuple | None = None
        self._snap: tuple | None = None  #: the world's float readout of the current state
        self._state_obj = None  #: the current WorldState, built from _snap on first use
        from sim2d import kernel  # built or loaded now rather than in the first reset (cached per process)

        self._kernel = kernel.load()  #: the compiled checks (None: in Python)
        self._packed: tuple | None = None  #: (scene, {engaged: packed obstacles}) of the last start-collision test

    # ------------------------------------------------------------------ reset
    def _draw_wind(self, rng: np.random.Generator) -> WindSpec:
        d = self.difficulty
        speed = self.wind_override if self.wind_override is not None else float(rng.uniform(0.0, d.wind_speed_max))
        angle = self.wind_angle if self.wind_angle is not None else float(rng.uniform(-math.pi, math.pi))
        gust = float(rng.uniform(0.0, 60.0)) if rng.random() < d.gust_probability else -1.0
        return WindSpec(mean_speed=speed, attack_angle=angle, turbulence_intensity=d.turbulence_intensity,
                        gust_start=gust)

    def reset(self, rng: np.random.Generator, start: str = "free", target: int | None = None,
              heads: list[str] | None = None, standoff: float | None = None, progress: float = 0.0) -> None:
        """New scene: damper orientations, target, wind, and a collision-free start configuration.

        ``start``: ``free`` (any collision-free configuration at rest between the four
        sub-conductors: global, full task, master), ``standoff`` (near the global sub-goal:
        approach), ``engaged`` (socket on the bolt head: tighten), ``handover`` (anywhere the global
        policy may hand over: tip uniform within 4 cm of the stand-off point, tool angle within
        0.25 rad; approach, A27) and ``seated`` (anywhere the approach policy may hand over: tip up
        to 8 mm in front of the head, close to the axis; tighten, A27). ``standoff`` (m) moves a
        ``standoff`` start along the bolt axis, to that distance in front of the head, with its
        position spread scaled alike (default: the global sub-goal's ``thresholds.standoff``).
        ``reseat`` (tighten, A34): a ``seated`` start half of the time, otherwise the socket slipped off the
        head (up to 2 cm in front of it, 1 cm off the axis, 0.12 rad off its posture), from which the
        tightening policy must seat it again.
        ``progress`` (0..1): the bolt is already turned in this far (a tightening curriculum's start, A28).
        """
        if start not in START_KINDS:
            raise ValueError(f"start {start!r}: allowed {START_KINDS}")
        allowed = self.difficulty.target_heads
        if heads is None:
            heads = [_choice(rng, geometry.HEADS) for _ in range(4)]
        if target is None:
            target = int(_choice(rng, geometry.default_bundle_targets(self.params.bundle)))
        heads = list(heads)
        if heads[target] not in allowed:
            heads[target] = _choice(rng, allowed)
        spec = self._draw_wind(rng)
        q_home = np.array([-math.pi / 2, 0.0, 0.0, 0.0])
        from sim2d.world import World  # local: keeps `import sim2d.geometry` free of pymunk

        # a new World (planners key their per-episode state on it) on the previous one's pymunk objects
        self.world = World(self.params, self.damper_model, heads, target, q_home, WindField(spec, rng),
                           reuse=self.world)
        self.wind_spec = spec
        if not 0.0 <= progress < 1.0:
            raise ValueError(f"progress {progress!r}: allowed 0 <= progress < 1")
        self.progress = float(progress)
        self.path_length = 0.0
        self.time = 0.0
        kind = start if start != "reseat" else ("seated" if rng.random() < 0.5 else "slipped")
        for attempt in range(50):
            q = self._sample_start(rng, kind, self.world.read(), standoff)
            self.world.set_q(q)
            self.world.settle()
            if start != "free":  # re-solve on the settled platform, then settle the small change
                q = self._sample_start(rng, kind, self.world.read(), standoff)
                self.world.set_q(q)
                self.world.settle()
            state = self.world.read()
            if not self._start_collides(state):
                break
        else:
            raise RuntimeError(f"no collision-free start of kind {start!r} after settling")
        self.state = state
        self._snap = self.world._snapshot()  # the same instant, as floats
        self._last_tip = tuple(self.state.pose.tool_tip.tolist())

    def _turn(self, spin: float, past_head: float, travel: float) -> None:
        """Advance the bolt by one control step of spin torque ``spin`` with the socket engaged and its tip
        ``past_head`` m beyond the current head (negative: in front of it); see :class:`SocketParams`."""
        sp = self.params.socket
        tau = float(spin)
        tau = 0.0 if tau != tau else min(sp.spin_torque_limit, max(-sp.spin_torque_limit, tau))
        rate = 0.0
        if past_head >= -sp.press_gap:
            rate = max(0.0, tau - sp.resisting_torque(self.progress)) / sp.spin_damping
        advance = rate * CONTROL_DT * sp.thread_pitch / (2.0 * math.pi)
        self.progress = min(1.0, self.progress + advance / travel)

    def _sample_start(self, rng: np.random.Generator, start: str, state, standoff: float | None = None) -> np.ndarray:
        """Rejection sampling of a collision-free start of kind ``start`` on the platform of ``state``."""
        scene = self.world.scene_geometry(state, self.progress)
        robot = self.params.robot
        th = self.params.thresholds
        lo0, hi0 = float(robot.joint_lower[0]), float(robot.joint_upper[0])
        half = 0.5 * self.params.bundle.spacing - 0.035
        wrist_box = half + 0.01
        if start == "free":  # rng.uniform(lo, hi) is lo + (hi - lo) * rng.random(): four draws in one call
            lows = (-half, -half, -math.pi, lo0)
            spans = (half - -half, half - -half, math.pi - -math.pi, hi0 - lo0)
        else:
            t = tasks.targets(scene.target_damper(), self.progress, robot, th)
            centre, spread = t.standoff_tip, 0.015
            across = np.array([-t.axis_out[1], t.axis_out[0]])  # unit normal to the bolt axis
            scale = 1.0
            if standoff is not None:  # another distance in front of the head, spread scaled alike
                centre = t.standoff_tip + (standoff - th.standoff) * t.axis_out
                scale = standoff / th.standoff
                spread = 0.015 * scale
        platform = tuple(state.platform.tolist())  # read as floats by inverse_kinematics and arm_chain
        for attempt in range(5000):
            if start == "free":  # tool anywhere between the four cables (Sect. 4.2), any posture
                tip_x, tip_y, ang, base = [lo + span * u for lo, span, u in zip(lows, spans, rng.random(4).tolist())]
                tip = (tip_x, tip_y)
            else:
                if start == "standoff":
                    tip = centre + rng.normal(0.0, spread, 2)
                    ang = t.tool_angle + rng.normal(0.0, 0.08)
                elif start == "handover":
                    r, phi = HANDOVER_TIP_RADIUS * scale * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
                    tip = centre + r * np.array([math.cos(phi), math.sin(phi)])
                    ang = t.tool_angle + HANDOVER_ANGLE * scale * rng.uniform(-1.0, 1.0)
                elif start == "seated":
                    tip = t.head + t.axis_out * rng.uniform(0.0, SEATED_GAP) + across * rng.normal(0.0, SEATED_LATERAL)
                    ang = t.tool_angle + rng.normal(0.0, SEATED_ANGLE)
                elif start == "slipped":  # the other half of a "reseat" start
                    tip = (t.head + t.axis_out * rng.uniform(0.0, SLIPPED_GAP)
                           + across * rng.uniform(-SLIPPED_LATERAL, SLIPPED_LATERAL))
                    ang = t.tool_angle + rng.uniform(-SLIPPED_ANGLE, SLIPPED_ANGLE)
                else:
                    tip = t.head + t.axis_out * rng.uniform(0.0, 0.004) + rng.normal(0.0, 0.0008, 2)
                    ang = t.tool_angle + rng.normal(0.0, 0.02)
                base = float(rng.uniform(lo0, hi0))
            sols = geometry.inverse_kinematics(tip, ang, platform, robot, base)
            if not sols:
                continue
            q = sols[int(rng.integers(len(sols)))]
            points, tool_left, tool_angle = geometry.arm_chain(q, platform, robot)
            if start == "free" and (abs(points[3][0]) > wrist_box or abs(points[3][1]) > wrist_box):
                continue
            caps = geometry.chain_capsules(points, tool_left, robot)
            if not self._collides(caps, tool_angle, scene, 0.01):
                return q
        raise RuntimeError(f"no collision-free start of kind {start!r} found (target {scene.target})")

    def config_collides(self, q: np.ndarray, scene: geometry.SceneGeometry, margin: float) -> bool:
        """``geometry.collides(geometry.forward_kinematics(q, platform, robot), scene, robot, margin=margin)`` on the
        current platform, with the thresholds' engagement tolerances, on the float chain and decided by the
        compiled ``plmr_collides`` when it is available (the same decisions, see :meth:`_collides`)."""
        robot = self.params.robot
        points, tool_left, tool_angle = geometry.arm_chain(q, self.state.platform, robot)
        return self._collides(geometry.chain_capsules(points, tool_left, robot), tool_angle, scene, margin)

    def _start_collides(self, state) -> bool:
        robot = self.params.robot
        return self._collides(geometry._float_capsules(state.pose, robot), float(state.pose.tool_angle),
                              self.world.scene_geometry(state, self.progress), 0.002)

    def _collides(self, caps: dict, tool_angle: float, scene: geometry.SceneGeometry, margin: float) -> bool:
        """``geometry.chain_collides`` / ``geometry.collides`` with the engagement tolerances of the thresholds,
        decided by the compiled ``plmr_collides`` when it is available (the same float operations)."""
        robot, th = self.params.robot, self.params.thresholds
        k = self._kernel
        cache = self._packed
        if cache is None or cache[0] is not scene:  # the packed obstacles of the last scene tested
            cache = self._packed = (scene, {})
        if k is None or cache[1] is None:
            return bool(geometry._collisions(caps, tool_angle, scene, robot, margin, th.engage_coax_tol,
                                             th.engage_ang_tol, True))
        dmp = scene.target_damper()  # as geometry._collisions decides the socket's engagement
        tlx, tly, tipx, tipy, _ = caps["tool"]
        bh, axis = dmp.bolt_head, dmp.axis_out
        engaged = geometry.socket_engaged(tlx, tly, tipx, tipy, tool_angle, float(bh[0]), float(bh[1]),
                                          float(axis[0]), float(axis[1]), scene.bolt_progress * dmp.travel,
                                          robot.tool_length, th.engage_coax_tol, th.engage_ang_tol)
        packed = cache[1]
        obs = packed.get(engaged)
        if obs is None:
            from sim2d.kernel import pack_scene

            obs = packed[engaged] = pack_scene(k, scene, robot, engaged)
            if obs is None:  # a polygon beyond plmr_collides's four vertices: this scene in Python
                self._packed = (scene, None)
                return self._collides(caps, tool_angle, scene, margin)
        c0, c1, c2, c3, c4 = caps["base_link"], caps["upper_arm"], caps["forearm"], caps["wrist_link"], caps["tool"]
        flat_caps = k.ffi.new("double[]", [*c0, *c1, *c2, *c3, *c4])
        return bool(k.collides(flat_caps, obs[0], obs[1], margin))

    # ------------------------------------------------------------------ step
    def step(self, u: np.ndarray, spin: float = 0.0) -> StepReport:
        """One 0.1 s control step with joint torques ``u`` (clipped to the limits) and, with
        ``tightening="spin"``, the socket's spin torque ``spin`` (N*m, clipped; NaN -> 0)."""
        a = np.asarray(u, dtype=float)
        limits = self._limits_f
        if a.shape == (len(limits),):  # NaN -> 0, clip, and the normalised effort, on floats
            u, effort = [], 0.0
            for x, lim in zip(a.tolist(), limits):
                if x != x:
                    x = 0.0
                x = lim if x > lim else (-lim if x < -lim else x)
                u.append(x)
                r = x / lim
                effort += r * r
        else:
            u = np.clip(np.nan_to_num(a, nan=0.0), -self._limits, self._limits)
            effort = float(np.sum((u / self._limits) ** 2))
        world = self.world
        world.step(u)
        self.time += CONTROL_DT
        snap = world._snapshot()
        if world._faulty_now(self.params.max_body_speed):
            return StepReport(False, [], True, effort)
        self._snap, self._state_obj = snap, None  # the WorldState is built only if asked for
        pts, ang, cs, sn = snap[1], snap[2], snap[3], snap[4]
        th = self.params.thresholds
        target = world.target
        dmp = world.dampers[target]  # its bolt axis and travel; the head moves with the conductor
        tipx, tipy = pts[4]
        tl = world._tool_length
        tlx, tly = tipx - tl * cs[3], tipy - tl * sn[3]
        bhx, bhy = world._bolt_head_f(target)
        ax, ay = dmp.axis_out.tolist()
        engaged = geometry.socket_engaged(tlx, tly, tipx, tipy, ang[3], bhx, bhy, ax, ay,
                                          self.progress * dmp.travel, self.params.robot.tool_length,
                                          th.engage_coax_tol, th.engage_ang_tol)
        if engaged:
            # (damper_now(target).bolt_head - tip) @ axis_out: the moved head is (bhx, bhy), numpy's dot kept
            depth = float(np.array((bhx - tipx, bhy - tipy)) @ dmp.axis_out)
            if self._seated:  # the pressed socket's spin turns the bolt in (A26)
                self._turn(spin, depth - self.progress * dmp.travel, dmp.travel)
            else:  # the socket feeds along the axis: the bolt advances (planar stand-in for turning)
                self.progress = min(1.0, max(self.progress, depth / dmp.travel))
        lx, ly = self._last_tip
        self.path_length += float(math.hypot(tipx - lx, tipy - ly))
        self._last_tip = (tipx, tipy)
        contacts = world.contacts_since()
        if contacts:
            bolt = f"bolt{world.target}"
            contacts = [f"{a}-{b}" for a, b in contacts if not (engaged and {a, b} == {"tool", bolt})]
        else:
            contacts = []
        contacts += world.self_collisions()
        return StepReport(bool(contacts), sorted(contacts), False, effort)

    # ------------------------------------------------------------------ readout
    @property
    def state(self):
        """The :class:`~sim2d.world.WorldState` after the last step (or reset)."""
        st = self._state_obj
        if st is None:
            if self._snap is None:
                raise AttributeError("Episode.state: reset the episode first")
            st = self._state_obj = self.world._state_from(self._snap)
        return st

    @state.setter
    def state(self, value) -> None:
        self._state_obj, self._snap = value, None

    def joint_positions(self) -> list[float]:
        """``state.q.tolist()``, without building the WorldState."""
        snap = self._snap
        return list(snap[5]) if snap is not None else self.state.q.tolist()

    def _floats(self) -> tuple:
        """(body rows, joint points, tool-left point, tool angle, q, qd, wind) of the current state
        as floats: from the world's snapshot, or from an assigned WorldState."""
        snap = self._snap
        if snap is not None:
            rows, pts, ang, cs, sn, q, _, qd, wind = snap
            tip = pts[4]
            tl = self.world._tool_length
            return rows, pts, (tip[0] - tl * cs[3], tip[1] - tl * sn[3]), ang[3], q, qd.tolist(), wind.tolist()
        s = self._state_obj
        p = s.pose
        rows = [(*s.platform.tolist(), *s.platform_vel.tolist())]
        rows += [(x, y, 0.0, vx, vy, 0.0) for (x, y), (vx, vy) in zip(s.conductors.tolist(), s.conductor_vel.tolist())]
        pts = [tuple(v.tolist()) for v in (p.base, p.shoulder, p.elbow, p.wrist, p.tool_tip)]
        return (rows, pts, tuple(p.tool_left.tolist()), float(p.tool_angle), s.q.tolist(), s.qd.tolist(),
                s.wind.tolist())

    def _evaluate(self) -> tuple[tasks.Targets, tasks.Errors, tasks.Metrics, list[float]]:
        """Targets, errors, metrics of the current state, computed once per state and progress."""
        w = self.world
        key = self._snap if self._snap is not None else self._state_obj
        c = self._eval_cache
        if c is not None and c[0] is key and c[1] == self.progress and c[2] == w._version and c[3] == w.target:
            return c[4]
        snap = self._snap
        if snap is not None:  # _floats()[1:4], without the rest
            pts, cs, sn = snap[1], snap[3], snap[4]
            tip = pts[4]
            tl = w._tool_length
            tool_left, tool_angle = (tip[0] - tl * cs[3], tip[1] - tl * sn[3]), snap[2][3]
        else:
            _, pts, tool_left, tool_angle = self._floats()[:4]
        dmp = w.dampers[w.target]
        out = tasks._evaluate(*pts[0], *pts[3], *pts[4], *tool_left, tool_angle, *w._bolt_head_f(w.target),
                              dmp.axis_out, dmp.travel, self.progress, self.params.robot, self.params.thresholds,
                              self._seated)
        self._eval_cache = (key, self.progress, w._version, w.target, out)
        return out

    def targets(self) -> tasks.Targets:
        return self._evaluate()[0]

    def errors(self) -> tuple[tasks.Targets, tasks.Errors, tasks.Metrics]:
        return self._evaluate()[:3]

    def _full_state_vector(self, rng: np.random.Generator | None) -> np.ndarray:
        """The float64 Table 1 vector with the observation disturbance (before NaN/range cleanup)."""
        tail = self._evaluate()[3]
        snap = self._snap
        if snap is not None:  # _floats()'s rows, q, qd, wind, without the rest
            rows, q, qd, wind = snap[0], snap[5], snap[7].tolist(), snap[8].tolist()
        else:
            rows, _, _, _, q, qd, wind = self._floats()
        px, py, pa, vx, vy, w = rows[0]
        r = self._rest_f
        c0, c1, c2, c3 = rows[1], rows[2], rows[3], rows[4]
        values = [px - 0.0, py - self._rest_platform_y, pa - 0.0, vx, vy, w, *q, *qd,
                  c0[0] - r[0], c0[1] - r[1], c1[0] - r[2], c1[1] - r[3], c2[0] - r[4], c2[1] - r[5],
                  c3[0] - r[6], c3[1] - r[7], *tail]
        x = np.array(values)
        sigma = 0.0
        if rng is not None:
            speed = float(math.hypot(*wind))
            sigma = self.params.obs_noise_at_max_wind * speed / MAX_WIND
            if sigma > 0:
                x += rng.normal(0.0, sigma, x.shape)
        # np.clip(np.nan_to_num(x, nan=0, posinf=10, neginf=-10), -10, 10): the clip takes care of
        # the infinities; NaN (rare) is zeroed afterwards
        np.minimum(np.maximum(x, -10.0, out=x), 10.0, out=x)
        total = sum(values)
        if not (total - total == 0.0 and sigma - sigma == 0.0):  # a NaN is possible only then
            total = float(x.sum())
            if total != total:
                x[np.isnan(x)] = 0.0
        return x

    def full_state(self, rng: np.random.Generator | None) -> np.ndarray:
        """Table 1 indicators, with the wind-driven observation disturbance if ``rng`` is given."""
        return self._full_state_vector(rng).astype(np.float32)

    def observation(self, rng: np.random.Generator | None, index: np.ndarray, transform=None) -> np.ndarray:
        """``full_state(rng)[index]`` (the same numbers, without converting the unobserved entries).

        ``transform``, if given, maps the float64 full vector (disturbance included) to another one
        before the selection, e.g. :func:`sim2d.bolt_frame.to_bolt_frame`."""
        x = self._full_state_vector(rng)
        return (x if transform is None else transform(x))[index].astype(np.float32)

    def scene(self) -> geometry.SceneGeometry:
        return self.world.scene_geometry(self.state, self.progress)

"""A scripted reference controller that solves the task without learning.

It proves the task is solvable, serves as a test oracle and as a baseline row, and its planner is
the seed of the imitation expert. It reads the simulator's true state (not the noisy observation):

* **global**: a small probabilistic roadmap in joint space (nodes from inverse kinematics of
  via-poses inside and around the bundle, edges checked against :func:`sim2d.geometry.collisions`
  with a safety margin) from the current configuration to an IK solution of the stand-off pose,
  tracked by a joint-rate controller; the last node is re-solved every step on the moving line;
* **approach / tighten**: a Cartesian servo along the bolt axis (IK each step with the base joint
  held), feeding to the head and then to the bottom.

Torques are ``u = b * qdot_des`` (the actuator model of :meth:`sim2d.world.World.step`), with the
desired joint rates ``qdot_des = K (q* - q)`` scaled uniformly into the rate limits.
"""
from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np

from sim2d import geometry
from sim2d.envs import SUB_POLICIES

GAIN = 4.0  # 1/s, joint-space proportional gain (global phase)
LOCAL_GAIN = 9.0  # 1/s, near dead-beat at 10 Hz for the local phases (with feed-forward of the line's motion)
WAYPOINT_TOL = 0.04  # rad
APPROACH_SPEED = 0.08  # m/s along the bolt axis
TIGHTEN_SPEED = 0.03  # m/s
PLAN_MARGIN = 0.02  # m of clearance required on planned configurations
EDGE_MARGIN = 0.012  # m of clearance along planned edges
AXIS_MARGINS = (0.008, 0.015, 0.025, 0.04)  # m: clearance levels along the approach line, best first
REPLAN_EVERY = 5  # control steps between planning attempts after a failure
SAFETY_MARGIN = 0.006  # m: the online guard's clearance for the next global step
EDGE_STEP = 0.06  # rad between collision checks along a joint-space edge


class ScriptedController:
    """``predict(obs, deterministic)`` policy over any plmr env (reads ``env.unwrapped.episode``)."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.env = env
        self._seed = seed
        self._episodes = 0
        self._world_id = None
        self.plan_failures = 0

    # ------------------------------------------------------------------ policy protocol
    @property
    def episode(self):
        return self.env.unwrapped.episode

    def predict(self, obs: Any = None, deterministic: bool = True) -> np.ndarray:
        phase = self._current_phase()
        return self.with_spin(self._act(phase), phase)

    def with_spin(self, u: np.ndarray, phase: str) -> np.ndarray:
        """``u`` and, in a scene with ``tightening="spin"`` (A26), the socket's spin torque: full torque while
        tightening, none before (the layout of :func:`sim2d.envs.command_space` in the joint frame)."""
        ep = self.episode
        task = getattr(self.env.unwrapped, "policy", "master")
        if ep.tightening != "spin" or not (task == "single" or phase == "tighten" and task in ("tighten", "master")):
            return u
        spin = ep.params.socket.spin_torque_limit if phase == "tighten" else 0.0
        return np.append(u, np.float32(spin)).astype(np.float32)

    def phase_policy(self, phase: str) -> "_PhasePolicy":
        return _PhasePolicy(self, phase)

    def choose_phase(self) -> int:
        """Oracle master: -1 global until the stand-off is reached, 0 approach until on the head, 1 tighten."""
        self._sync()
        ep = self.episode
        _, e, _ = ep.errors()
        th = ep.params.thresholds
        if self._phase_reached < 1 and e.eps_tp_standoff < th.global_tool_tol and e.eps_wp < th.global_wrist_tol:
            self._phase_reached = 1
        if self._phase_reached < 2 and e.eps_tp_head < th.approach_pos_tol and e.eps_ta < th.approach_ang_tol:
            self._phase_reached = 2
        return self._phase_reached - 1

    # ------------------------------------------------------------------ internals
    def _sync(self) -> None:
        world = self.episode.world
        if id(world) != self._world_id:
            self._world_id = id(world)
            self._episodes += 1
            # seeded by the episode's own start state, so an episode plans the same wherever it runs
            start = np.round(self.episode.state.q * 1e6).astype(np.int64) % (2**31)
            self._rng = np.random.default_rng([self._seed, *start.tolist()])
            self._retry_in = 0
            self._local_checked = False
            self._reconfiguring = False
            self._plan: list[np.ndarray] | None = None
            self._goal_branch: tuple[float, float] | None = None
            self._phase_reached = 0

    def _current_phase(self) -> str:
        inner = self.env.unwrapped
        if inner.policy in SUB_POLICIES:
            return inner.policy
        if inner.policy == "single":
            return SUB_POLICIES[getattr(inner, "_phase", 0)]
        return SUB_POLICIES[self.choose_phase() + 1]

    def _act(self, phase: str) -> np.ndarray:
        self._sync()
        ep = self.episode
        q = ep.state.q
        if phase != "global" and not self._local_checked:
            self._local_checked = True
            if not self._axis_line_free(q):  # re-configure at the stand-off before approaching
                self._plan, self._goal_branch = None, None
                self._reconfiguring = True
        if phase == "global" or self._reconfiguring:
            u = self._rate_to_torque(self._global_target(q) - q, phase=phase)
            if phase != "global" and self._plan is not None and len(self._plan) == 1 \
                    and float(np.max(np.abs(self._plan[0] - q))) < WAYPOINT_TOL:
                self._reconfiguring = False
        else:  # dead-beat tracking of the moving bolt: reach the predicted pose in one step
            u = self._rate_to_torque(self._axis_servo(q, phase) - q, gain=LOCAL_GAIN, phase=phase)
        # online guard against the moving line: if the next configuration would touch, hold still
        # (and re-plan the global path), rather than drive into the obstacle
        q_next = q + u / np.array(ep.params.robot.joint_damping) * 0.1
        margin = SAFETY_MARGIN if phase == "global" else 0.0
        if not self._free(q_next, self._scene(), margin):
            if phase == "global":
                self._plan = None
                self._retry_in = 0
                return np.zeros(4, dtype=np.float32)
            return self._back_off(q, phase)
        return u

    def _rate_to_torque(self, dq: np.ndarray, gain: float = GAIN, phase: str | None = None) -> np.ndarray:
        robot = self.episode.params.robot
        rates = gain * dq
        rmax = np.array(robot.max_rates) * self._action_fraction(phase)
        scale = float(np.max(np.abs(rates) / rmax))
        if scale > 1.0:
            rates = rates / scale
        return (rates * np.array(robot.joint_damping)).astype(np.float32)

    def _action_fraction(self, phase: str | None = None) -> float:
        """Fraction of the torque limits this phase may use: a master env's bound of the phase's
        sub-policy (the local ones are at half scale), else the env's own action space."""
        limits = getattr(self.env.unwrapped, "sub_policy_limits", None)
        space = getattr(self.env, "action_space", None)
        if limits is not None and phase in limits:
            bounds = limits[phase]
        elif space is not None and hasattr(space, "high") and np.shape(space.high) == (4,):
            bounds = space.high
        else:
            return 1.0
        return float(np.min(np.asarray(bounds) / np.array(self.episode.params.robot.torque_limits)))

    # global: roadmap in joint space ------------------------------------------------
    def _scene(self, margin_progress: float | None = None) -> geometry.SceneGeometry:
        ep = self.episode
        return ep.world.scene_geometry(ep.state, ep.progress if margin_progress is None else margin_progress)

    def _free(self, q: np.ndarray, scene: geometry.SceneGeometry, margin: float) -> bool:
        return not self.episode.config_collides(q, scene, margin)

    def _edge_free(self, a: np.ndarray, b: np.ndarray, scene, margin: float) -> bool:
        n = max(2, int(math.ceil(float(np.max(np.abs(b - a))) / EDGE_STEP)) + 1)
        return all(self._free(a + (b - a) * t, scene, margin) for t in np.linspace(0.0, 1.0, n)[1:])

    def _goal_configs(self, scene) -> list[np.ndarray]:
        """Collision-free IK solutions of the stand-off pose whose approach line is also free,
        the ones with the most clearance along that line first."""
        ep = self.episode
        robot, th = ep.params.robot, ep.params.thresholds
        d = scene.target_damper()
        tool_angle = math.atan2(-d.axis_out[1], -d.axis_out[0])
        scored = []
        for base in np.linspace(robot.joint_lower[0], robot.joint_upper[0], 25):
            for q in geometry.inverse_kinematics(d.bolt_head + th.standoff * d.axis_out, tool_angle,
                                                 ep.state.platform, robot, float(base)):
                if not self._free(q, scene, PLAN_MARGIN):
                    continue
                line = []
                for s_ax in (0.05, 0.0, -d.travel):  # approach and feed, same base angle and elbow branch
                    sols = geometry.inverse_kinematics(d.bolt_head + s_ax * d.axis_out, tool_angle,
                                                       ep.state.platform, robot, float(base))
                    sols = [x for x in sols if np.sign(x[2]) == np.sign(q[2])]
                    if not sols:
                        break
                    line.append(sols[0])
                if len(line) < 3 or not self._free(line[2], self._scene(0.0), 0.003):
                    continue
                clearance = max((m for m in AXIS_MARGINS if all(self._free(x, self._scene(0.0), m) for x in line[:2])),
                                default=None)
                if clearance is not None:
                    scored.append((clearance, q))
        scored.sort(key=lambda cq: -cq[0])
        return [q for _, q in scored]

    def _via_configs(self, scene, n: int = 60) -> list[np.ndarray]:
        ep = self.episode
        robot = ep.params.robot
        h = 0.5 * ep.params.bundle.spacing
        tips = [(0.0, 0.0), (0.0, -0.12), (-0.12, -0.05), (0.12, -0.05), (0.0, -0.33), (-0.15, -0.33),
                (0.15, -0.33), (-0.34, 0.0), (0.34, 0.0), (-0.36, -0.15), (0.36, -0.15), (-0.38, -0.30),
                (0.38, -0.30), (-h - 0.12, -h - 0.1), (h + 0.12, -h - 0.1)]
        out = []
        for _ in range(n * 4):
            tx, ty = tips[int(self._rng.integers(len(tips)))]
            tip = np.array([tx, ty]) + self._rng.normal(0.0, 0.02, 2)
            ang = float(self._rng.uniform(-math.pi, math.pi))
            base = float(self._rng.uniform(robot.joint_lower[0], robot.joint_upper[0]))
            for q in geometry.inverse_kinematics(tip, ang, ep.state.platform, robot, base):
                if self._free(q, scene, PLAN_MARGIN):
                    out.append(q)
            if len(out) >= n:
                break
        lo, hi = np.array(robot.joint_lower), np.array(robot.joint_upper)
        for _ in range(n):  # plus uniform joint-space samples
            q = self._rng.uniform(lo, hi)
            if self._free(q, scene, PLAN_MARGIN):
                out.append(q)
        return out

    def _plan_global(self) -> list[np.ndarray] | None:
        """Lazy Dijkstra over {start, vias, goals}; edges checked only when expanded."""
        scene = self._scene()
        q0 = self.episode.state.q.copy()
        goals = self._goal_configs(scene)
        if not goals:
            return None
        best = goals[: max(1, len(goals) // 2)]  # the better-cleared half, nearest first
        for g in sorted(best, key=lambda g: float(np.sum(np.abs(g - q0)))):
            if self._edge_free(q0, g, scene, EDGE_MARGIN):
                return [g]
        nodes = [q0, *self._via_configs(scene), *goals]
        goal_ids = set(range(len(nodes) - len(goals), len(nodes)))
        dist = {0: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, 0)]
        done = set()
        while heap:
            d, i = heapq.heappop(heap)
            if i in done:
                continue
            if i != 0 and not self._edge_free(nodes[prev[i]], nodes[i], scene, EDGE_MARGIN):
                dist.pop(i, None)
                # re-open: find another parent among done nodes
                best = None
                for j in done:
                    c = dist[j] + float(np.sum(np.abs(nodes[i] - nodes[j])))
                    if (best is None or c < best[0]) and self._edge_free(nodes[j], nodes[i], scene, EDGE_MARGIN):
                        best = (c, j)
                if best is None:
                    continue
                d, prev[i] = best
                dist[i] = d
            done.add(i)
            if i in goal_ids:
                return geometry.trace_path(prev, i, nodes)[1:]
            for j in range(len(nodes)):
                if j in done:
                    continue
                c = d + float(np.sum(np.abs(nodes[j] - nodes[i])))
                if c < dist.get(j, math.inf):
                    dist[j] = c
                    prev[j] = i
                    heapq.heappush(heap, (c, j))
        return None

    def _global_target(self, q: np.ndarray) -> np.ndarray:
        if self._plan is None or self._goal_branch is None:
            if self._retry_in > 0:
                self._retry_in -= 1
                return q
            plan = self._plan_global()
            if plan is None:
                self.plan_failures += 1
                self._retry_in = REPLAN_EVERY
                self._plan = None
                return q
            else:
                self._plan = plan
                self._goal_branch = (float(plan[-1][0]), float(np.sign(plan[-1][2])))
        while len(self._plan) > 1 and float(np.max(np.abs(self._plan[0] - q))) < WAYPOINT_TOL * 2:
            self._plan.pop(0)
        if len(self._plan) == 1 and self._goal_branch is not None:
            fresh = self._solve(self._standoff_tip(), self._goal_branch, q)  # follow the moving line
            if fresh is not None:
                self._plan[0] = fresh
        return self._plan[0]

    # local: servo along the bolt axis ---------------------------------------------------
    def _standoff_tip(self) -> np.ndarray:
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        return d.bolt_head + ep.params.thresholds.standoff * d.axis_out

    def _solve(self, tip: np.ndarray, branch: tuple[float, float], q: np.ndarray,
               platform: np.ndarray | None = None) -> np.ndarray | None:
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        ang = math.atan2(-d.axis_out[1], -d.axis_out[0])
        plat = ep.state.platform if platform is None else platform
        sols = geometry.inverse_kinematics(tip, ang, plat, ep.params.robot, branch[0])
        if not sols:
            return None
        return min(sols, key=lambda s: float(np.sum(np.abs(s - q))))

    def _axis_servo(self, q: np.ndarray, phase: str) -> np.ndarray:
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        state = ep.state
        pose = state.pose
        dt = 0.1
        head0 = d.bolt_head
        head_next = head0 + dt * state.conductor_vel[ep.world.target]  # feed-forward of the sway
        platform_next = state.platform + dt * state.platform_vel
        s_now = float((pose.tool_tip - head0) @ d.axis_out)  # axial position of the tip, + outside
        if phase == "approach":
            s_goal, speed = 0.0, APPROACH_SPEED
        elif ep.tightening == "spin":  # hold the socket pressed on the head while it turns the bolt in
            s_goal, speed = -ep.progress * d.travel - 0.001, TIGHTEN_SPEED
        else:
            s_goal, speed = -d.travel - 0.002, TIGHTEN_SPEED
        s_des = max(s_goal, s_now - speed * dt * 2.0)
        # lateral error is corrected first: hold axial position while far off the axis
        lateral = float(np.hypot(*((pose.tool_tip - head0) - s_now * d.axis_out)))
        if lateral > 0.006 and s_now < 0.03:
            s_des = max(s_now, 0.01)
        sol = self._solve(head_next + s_des * d.axis_out, (self._approach_base(q), 0.0), q, platform_next)
        if sol is None or float(np.max(np.abs(sol - q))) > 0.6:  # a branch flip, not a servo step
            self._plan, self._goal_branch, self._reconfiguring = None, None, True
            return q
        return sol

    def _approach_base(self, q: np.ndarray) -> float:
        """Base angle held during the local phases: the planned goal's, else the current one."""
        return self._goal_branch[0] if self._goal_branch is not None else float(q[0])

    def _axis_line_free(self, q: np.ndarray) -> bool:
        """Can the socket slide in along the bolt axis with the current base angle and elbow branch?"""
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        s_now = float((ep.state.pose.tool_tip - d.bolt_head) @ d.axis_out)
        if s_now < 0.02:
            return True  # already on the head
        for s_ax, margin in ((0.5 * s_now, AXIS_MARGINS[0]), (0.0, AXIS_MARGINS[0]), (-d.travel, 0.003)):
            sol = self._solve(d.bolt_head + s_ax * d.axis_out, (self._approach_base(q), 0.0), q)
            if sol is None or float(np.max(np.abs(sol - q))) > 0.8 or not self._free(sol, self._scene(0.0), margin):
                return False
        return True

    def _back_off(self, q: np.ndarray, phase: str) -> np.ndarray:
        """Blocked near the bolt (the line moved the head off the tool's axis): retreat 2 cm along
        the axis to re-align, if that move is free; otherwise hold still."""
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        s_now = float((ep.state.pose.tool_tip - d.bolt_head) @ d.axis_out)
        sol = self._solve(d.bolt_head + (s_now + 0.02) * d.axis_out, (self._approach_base(q), 0.0), q)
        if sol is not None:
            u = self._rate_to_torque(sol - q, phase=phase)
            q_next = q + u / np.array(ep.params.robot.joint_damping) * 0.1
            if self._free(q_next, self._scene(), 0.0):
                return u
        return np.zeros(4, dtype=np.float32)


class _PhasePolicy:
    """One phase of the scripted controller as a stand-alone policy (for the master env)."""

    def __init__(self, ctrl: ScriptedController, phase: str) -> None:
        self.ctrl, self.phase = ctrl, phase

    def predict(self, obs: Any = None, deterministic: bool = True) -> np.ndarray:
        return self.ctrl.with_spin(self.ctrl._act(self.phase), self.phase)


class ScriptedMaster:
    """Oracle master over a :class:`~sim2d.envs.MasterEnv` with scripted phases (a reference row)."""

    def __init__(self, env: Any) -> None:
        self.ctrl = ScriptedController(env)

    def predict(self, obs: Any = None, deterministic: bool = True) -> int:
        return self.ctrl.choose_phase()

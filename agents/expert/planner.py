"""The planner expert pi*_g of Sect. 2.2.3: a forest of rapidly-exploring random trees in joint space.

The paper's expert is its team's motion planner [25] (not public): "a large number of decision trees
with random initial configuration (initial velocity is 0) as the root ... grow exploratory or
objective into any collision-free state space by adopting RRT or RST under dynamic environment".
Ours, per episode (the arm starts at rest in a random collision-free configuration, the env's reset):

1. **Goal set.** Inverse kinematics of the global sub-goal (tool tip at the stand-off point in
   front of the target bolt head, tool axis on the bolt axis) over a sweep of base angles and both
   elbow branches; a goal configuration is kept when it is free with ``node_margin`` and the
   approach / feed line along the bolt axis from it is free too (as ``sim2d.scripted`` does), so the
   local approach policy can take over from it.
2. **Direct connection.** Goals are ordered by time to reach at the joint-rate limits; the first
   few are tried by a straight joint-space segment.
3. **RRT-Connect forest.** Otherwise one tree is rooted at the start and the other tree holds every
   goal configuration as a root (a forest); they are grown alternately towards random samples
   (goal-biased) and greedily connected to each other. The path found is shortened by greedy and
   random shortcuts.
4. **Dynamic environment.** The line sways under wind and under the robot's own reactions, so while
   executing the remaining path is re-checked against the *current* scene every ``recheck_every``
   control steps; when a segment is blocked the path is repaired (a shortcut from the current
   configuration to a later waypoint) or re-planned from scratch; the last waypoint is re-solved on
   the moving target every step (same base angle and elbow branch).
5. **Tracking.** The joint-rate controller of the actuator model, ``u = b * qdot_des`` with
   ``qdot_des = (q_wp - q) / dt`` scaled uniformly into the rate limits ``u_limit / b`` (so the torque
   limits hold and the arm moves along the straight joint-space segment to the next waypoint),
   clipped to the env's action space. These torques are the expert labels u*.

Collision checks use :class:`agents.expert.checker.SceneChecker`, a batched equivalent of
:func:`sim2d.geometry.collisions` (tested to agree with it), on ``Episode.scene()``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.expert.checker import SceneChecker, edge_samples, lever_arms
from agents.imitation_config import PlannerConfig  # defined apart, for a light run-config validation
from sim2d import geometry
from sim2d.params import CONTROL_DT


@dataclass
class Plan:
    """Waypoints still to visit (the last is the goal) and the goal's (base angle, elbow sign)."""

    waypoints: list[np.ndarray]
    branch: tuple[float, float]
    kind: str  #: "direct" | "roadmap" | "forest"


@dataclass
class PlannerStats:
    plans: int = 0
    direct: int = 0
    roadmap: int = 0
    rrt: int = 0
    failures: int = 0
    repairs: int = 0
    replans: int = 0
    shortcuts: int = 0
    checks: int = 0
    plan_time_s: float = 0.0
    iterations: list[int] = field(default_factory=list)

    def merge(self, other: PlannerStats) -> None:
        """Add ``other``'s counts and times to these, its RRT iteration counts after these."""
        for name, value in other.__dict__.items():
            if name == "iterations":
                self.iterations.extend(value)
            else:
                setattr(self, name, getattr(self, name) + value)

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        its = d.pop("iterations")
        d["rrt_iterations_mean"] = float(np.mean(its)) if its else 0.0
        return d


#: tool-tip via points in units of half the bundle spacing, relative to the bundle centre: the
#: centre, the gaps between neighbouring sub-conductors, below the bundle and outside its lower
#: corners (the corridors the arm can use; the same places as sim2d.scripted's roadmap vias)
VIA_TIPS = np.array([(0.0, 0.0), (0.0, -0.53), (-0.53, -0.22), (0.53, -0.22), (0.0, -1.47), (-0.67, -1.47),
                     (0.67, -1.47), (-1.51, 0.0), (1.51, 0.0), (-1.6, -0.67), (1.6, -0.67), (-1.69, -1.33),
                     (1.69, -1.33), (-1.53, -1.44), (1.53, -1.44)])


def _time_to(q0: np.ndarray, q1: np.ndarray, rates: np.ndarray) -> float:
    return float(np.max(np.abs(q1 - q0) / rates))


class RRTForestPlanner:
    """Plans joint-space paths for one robot; stateless between calls except its rng and stats."""

    def __init__(self, robot, thresholds, config: PlannerConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.robot, self.th = robot, thresholds
        self.config = config or PlannerConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.lo, self.hi = np.array(robot.joint_lower, float), np.array(robot.joint_upper, float)
        self.rates = np.array(robot.max_rates, float)
        self.weights = lever_arms(robot)
        self.stats = PlannerStats()

    def checker(self, scene: geometry.SceneGeometry) -> SceneChecker:
        th = self.th
        return SceneChecker(scene, self.robot, coax_tol=th.engage_coax_tol, ang_tol=th.engage_ang_tol)

    # ------------------------------------------------------------------ goals
    def goal_configs(self, scene: geometry.SceneGeometry, checker: SceneChecker | None = None,
                     approach_scene: geometry.SceneGeometry | None = None,
                     q0: np.ndarray | None = None) -> list[np.ndarray]:
        """Free IK solutions of the stand-off pose whose approach line along the bolt axis is free.

        The approach line (tool tip 5 cm in front of the head and at the head, same base angle and
        elbow branch) must be free with ``axis_margin`` and ``head_margin``. The feed to the bottom of
        the bolt is *not* required (it is the tightening policy's business, and with FDZ-5F's short
        head protrusion the socket meets the clamp face there). Ordered by clearance (1 cm bins,
        most first) and then, when ``q0`` is given, by time to reach from ``q0`` at the rate limits.
        """
        c = self.config
        checker = checker or self.checker(scene)
        d = scene.target_damper()
        axis = np.asarray(d.axis_out, float)
        ang = math.atan2(-axis[1], -axis[0])
        head = np.asarray(d.bolt_head, float)
        cands = []
        for base in np.linspace(self.lo[0], self.hi[0], c.base_angles):
            cands += geometry.inverse_kinematics(head + self.th.standoff * axis, ang, scene.platform, self.robot,
                                                 float(base))
        if not cands:
            return []
        cands_arr = np.array(cands)
        score = checker.clearance(cands_arr, 0.05)
        ok = score >= c.node_margin
        line_checker = checker if approach_scene is None else self.checker(approach_scene)
        for s, margin in ((0.05, c.axis_margin), (0.0, c.head_margin)):
            for i in np.nonzero(ok)[0]:
                sols = geometry.inverse_kinematics(head + s * axis, ang, scene.platform, self.robot,
                                                   float(cands_arr[i, 0]))
                sols = [x for x in sols if np.sign(x[2]) == np.sign(cands_arr[i, 2])]
                if not sols:
                    ok[i] = False
                    continue
                cl = float(line_checker.clearance(sols[0][None], 0.05)[0])
                ok[i] = cl >= margin
                score[i] = min(score[i], cl)
        keep = [i for i in np.nonzero(ok)[0]]
        t = (lambda i: _time_to(q0, cands_arr[i], self.rates)) if q0 is not None else (lambda i: 0.0)
        if c.goal_order == "clearance":  # a function of the scene only: the same goal from any start
            keep.sort(key=lambda i: -score[i])
        else:
            keep.sort(key=lambda i: (-math.floor(score[i] / 0.01), t(i)))
        return [cands_arr[i] for i in keep]

    # ------------------------------------------------------------------ planning
    def plan(self, q0: np.ndarray, scene: geometry.SceneGeometry,
             approach_scene: geometry.SceneGeometry | None = None) -> Plan | None:
        """A collision-free path from ``q0`` to a goal configuration on ``scene``, or None."""
        t0 = time.perf_counter()
        checker = self.checker(scene)
        try:
            return self._plan(np.asarray(q0, float), checker, scene, approach_scene)
        finally:
            self.stats.plans += 1
            self.stats.checks += checker.n_checked
            self.stats.plan_time_s += time.perf_counter() - t0

    def root_margin(self, q: np.ndarray, checker: SceneChecker, margin: float) -> float:
        """Margin for segments leaving ``q``: ``margin``, or less when ``q`` itself is closer than that.

        The arm starts wherever the env put it (free by only a few mm), so segments leaving the current
        configuration are checked at 80% of its own clearance (never above ``margin``).
        """
        c0 = float(checker.clearance(np.asarray(q, float)[None], margin / 0.8)[0])
        return float(min(margin, max(0.8 * c0, 0.0)))

    def _root_edge_free(self, q0, q1, checker, m0: float) -> bool:
        res = max(min(self.config.resolution, m0), 0.002)
        return checker.edge_free(q0, q1, m0, res)

    def _sample(self, toward_goal: bool, goals: list[np.ndarray], q0: np.ndarray | None, scene,
                informed_only: bool = False) -> np.ndarray:
        """A random configuration: goal-biased, workspace-informed (IK of a random tool pose around
        the bundle: the "objective" growth of an RST) or uniform in the joint limits ("exploratory")."""
        c = self.config
        u = c.goal_bias + 0.5 * c.informed if informed_only else self.rng.random()
        if u < c.goal_bias:
            target = goals[int(self.rng.integers(len(goals)))] if toward_goal else q0
            return np.clip(target + self.rng.normal(0.0, 0.1, 4), self.lo, self.hi)
        if u < c.goal_bias + c.informed:
            h = 0.5 * float(np.ptp(np.asarray(scene.conductors)[:, 0]))  # half the bundle spacing
            centre = np.asarray(scene.conductors, float).mean(axis=0)
            for _ in range(10):
                if self.rng.random() < c.via_share:  # corridor points of the bundle (as sim2d.scripted's vias)
                    tip = centre + VIA_TIPS[int(self.rng.integers(len(VIA_TIPS)))] * h + self.rng.normal(0.0, 0.02, 2)
                else:
                    tip = centre + self.rng.uniform(-h - 0.15, h + 0.15, 2)
                sols = geometry.inverse_kinematics(tip, float(self.rng.uniform(-math.pi, math.pi)), scene.platform,
                                                   self.robot, float(self.rng.uniform(self.lo[0], self.hi[0])))
                if sols:
                    return sols[int(self.rng.integers(len(sols)))]
        return self.rng.uniform(self.lo, self.hi)

    def _plan(self, q0, checker, scene, approach_scene) -> Plan | None:
        c = self.config
        goals = self.goal_configs(scene, checker, approach_scene, q0)
        if not goals:
            self.stats.failures += 1
            return None
        goals = goals[: c.max_goals]
        self._m0 = self.root_margin(q0, checker, c.edge_margin)
        for g in goals[: c.direct_tries]:
            if self._root_edge_free(q0, g, checker, self._m0):
                self.stats.direct += 1
                return Plan([g.copy()], self._branch(g), "direct")
        roots = self._random_roots(scene, checker, c.roots)
        kind = "roadmap"
        path = self._lazy_roadmap(q0, roots, goals, checker)
        if path is None:
            kind = "forest"
            path = self._grow_forest(q0, goals, checker, scene, roots)
        if path is None:
            self.stats.failures += 1
            return None
        path = self._shortcut(path, checker)
        if kind == "roadmap":
            self.stats.roadmap += 1
        else:
            self.stats.rrt += 1
        return Plan([p.copy() for p in path[1:]], self._branch(path[-1]), kind)

    @staticmethod
    def _branch(g: np.ndarray) -> tuple[float, float]:
        return float(g[0]), float(np.sign(g[2]) or 1.0)

    def _dist(self, nodes: np.ndarray, q: np.ndarray) -> np.ndarray:
        return np.abs(nodes - q) @ self.weights

    def _steer(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
        d = float(np.abs(q_to - q_from) @ self.weights)
        if d <= self.config.extend:
            return q_to.copy()
        return q_from + (q_to - q_from) * (self.config.extend / d)

    def _edge_ok(self, qa: np.ndarray, qb: np.ndarray, checker: SceneChecker, from_start: bool) -> bool:
        if from_start:
            return self._root_edge_free(qa, qb, checker, self._m0)
        return checker.edge_free(qa, qb, self.config.edge_margin, self.config.resolution)

    def _random_roots(self, scene, checker: SceneChecker, n: int) -> list[np.ndarray]:
        """``n`` random collision-free configurations (workspace-informed), the roots of the forest."""
        out: list[np.ndarray] = []
        for _ in range(8):
            cand = np.array([self._sample(True, [], None, scene, informed_only=True) for _ in range(2 * n)])
            out += list(cand[checker.free(cand, self.config.node_margin)])
            if len(out) >= n:
                break
        return out[:n]

    def _lazy_roadmap(self, q0: np.ndarray, roots: list[np.ndarray], goals: list[np.ndarray],
                      checker: SceneChecker) -> list[np.ndarray] | None:
        """Shortest path over straight connections between start, roots and goals, checking only the
        segments of the current best candidate path (lazy), until a candidate is free or the check
        budget ``lazy_checks`` is spent."""
        nodes = np.array([q0] + list(roots) + list(goals))
        n, n_goal = len(nodes), len(goals)
        w = np.abs(nodes[:, None, :] - nodes[None, :, :]) @ self.weights
        np.fill_diagonal(w, np.inf)
        w[n - n_goal:, n - n_goal:] = np.inf  # no goal-to-goal segments
        known = np.zeros((n, n), dtype=np.int8)  # 1 free, -1 blocked
        for _ in range(self.config.lazy_checks):
            path = _dense_dijkstra(w, 0, set(range(n - n_goal, n)))
            if path is None:
                return None
            ok = True
            for i, j in zip(path[:-1], path[1:]):
                if known[i, j] == 1:
                    continue
                free = self._edge_ok(nodes[i], nodes[j], checker, from_start=(i == 0 or j == 0))
                known[i, j] = known[j, i] = 1 if free else -1
                if not free:
                    w[i, j] = w[j, i] = np.inf
                    ok = False
                    break
            if ok:
                return [nodes[k] for k in path]
        return None

    def _grow_forest(self, q0: np.ndarray, goals: list[np.ndarray], checker: SceneChecker,
                     scene=None, roots: list[np.ndarray] | None = None) -> list[np.ndarray] | None:
        """A forest of RRTs: one rooted at the start, one holding every goal configuration as a root,
        and new trees rooted at random collision-free configurations (the paper's "large number of
        decision trees with random initial configuration as the root"). Each iteration grows the tree
        nearest to a random sample towards it (as far as free, at most ``extend``) or plants a new
        root there, then tries straight connections from the new node to the nearest node of the
        ``connect_k`` nearest other trees; connected trees merge. Stops when the start's tree meets
        the goals' tree and returns the shortest path through the merged trees (Dijkstra).
        """
        c = self.config
        f = _Forest(q0, goals)
        for r in roots or []:
            f.add_root(r)
        for it in range(c.max_iters):
            target = self._sample(it % 2 == 0, goals, q0, scene)
            if self.rng.random() < c.new_root and bool(checker.free(target[None], c.node_margin)[0]):
                x = f.add_root(target)
            else:
                dist = self._dist(f.array(), target)
                i = int(np.argmin(dist))
                q_from = f.nodes[i]
                q_new = self._steer(q_from, target)
                if i == 0:
                    frac = checker.free_fraction(q_from, q_new, self._m0, max(min(c.resolution, self._m0), 0.002))
                else:
                    frac = checker.free_fraction(q_from, q_new, c.edge_margin, c.resolution)
                if frac < 1.0:
                    if frac * float(np.abs(q_new - q_from) @ self.weights) < c.min_progress:
                        continue
                    q_new = q_from + frac * (q_new - q_from)
                x = f.add(q_new, i)
            # connect the new node to the nearest node of the nearest other trees
            qx = f.nodes[x]
            dist = self._dist(f.array(), qx)
            comp = f.components()
            mine = comp[x]
            tries: list[int] = []
            per_comp: dict[int, int] = {}
            for j in np.argsort(dist):
                cj = comp[j]
                if dist[j] > c.connect_radius or len(tries) >= 2 * c.connect_k:
                    break
                quota = c.connect_k if cj in (0, 1) else 1  # several nodes of the start / goal trees
                if cj == mine or per_comp.get(cj, 0) >= quota:
                    continue
                per_comp[cj] = per_comp.get(cj, 0) + 1
                tries.append(int(j))
            for j in tries:
                if f.find(j) == f.find(x):
                    continue  # merged meanwhile through another tree
                if self._edge_ok(f.nodes[j], qx, checker, from_start=(j == 0)):
                    f.link(x, j)
            if f.find(0) == f.find(1):
                self.stats.iterations.append(it + 1)
                return f.shortest_path(self.weights)
        self.stats.iterations.append(c.max_iters)
        return None

    def _shortcut(self, path: list[np.ndarray], checker: SceneChecker) -> list[np.ndarray]:
        c = self.config

        def free(i: int, qa, qb) -> bool:
            if i == 0:
                return self._root_edge_free(qa, qb, checker, self._m0)
            return checker.edge_free(qa, qb, c.edge_margin, c.resolution)

        # greedy: from each kept node jump to the furthest node reachable in a straight segment
        out, i = [path[0]], 0
        while i < len(path) - 1:
            for j in range(len(path) - 1, i, -1):
                if j == i + 1 or free(i, path[i], path[j]):
                    out.append(path[j])
                    i = j
                    break
        path = out
        for _ in range(c.shortcut_iters):  # random shortcuts between points on two segments
            if len(path) < 3:
                break
            i, j = sorted(self.rng.choice(len(path) - 1, 2, replace=False))
            if j - i < 1:
                continue
            ti, tj = self.rng.random(2)
            qa = path[i] + ti * (path[i + 1] - path[i])
            qb = path[j] + tj * (path[j + 1] - path[j])
            if i == 0:
                continue  # keep the departure segment (checked at the start's own clearance)
            if free(i, qa, qb):
                path = path[: i + 1] + [qa, qb] + path[j + 1:]
        return path

    # ------------------------------------------------------------------ execution checks
    def path_free(self, q: np.ndarray, waypoints: list[np.ndarray], checker: SceneChecker, margin: float,
                  from_current: bool = True) -> bool:
        """True when the polyline q -> waypoints is free with ``margin`` (the first segment with the
        current configuration's own clearance when that is smaller and ``from_current``)."""
        if not waypoints:
            return True
        q = np.asarray(q, float)
        m0 = self.root_margin(q, checker, margin) if from_current else margin
        if not self._root_edge_free(q, waypoints[0], checker, m0):
            return False
        if len(waypoints) == 1:
            return True
        pts = list(waypoints)
        samples = np.concatenate([edge_samples(pts[k], pts[k + 1], self.robot, self.config.resolution)
                                  for k in range(len(pts) - 1)])
        return not bool(np.any(checker.hits(samples, margin)))


def _dense_dijkstra(w: np.ndarray, source: int, targets: set[int]) -> list[int] | None:
    """Shortest path on a dense weight matrix (inf = no edge) from ``source`` to the nearest of ``targets``."""
    from scipy.sparse.csgraph import dijkstra

    dist, prev = dijkstra(w, directed=False, indices=source, return_predecessors=True)
    tgt = sorted(targets)
    best = tgt[int(np.argmin(dist[tgt]))]
    if not np.isfinite(dist[best]):
        return None
    path = [best]
    while path[-1] != source:
        path.append(int(prev[path[-1]]))
    return path[::-1]


class _Forest:
    """Nodes of all trees, their edges, and a union-find over trees (node 0: start; 1..G: goals)."""

    def __init__(self, q0: np.ndarray, goals: list[np.ndarray]) -> None:
        self.nodes: list[np.ndarray] = [np.asarray(q0, float)] + [np.asarray(g, float) for g in goals]
        self.parent = list(range(len(self.nodes)))  # union-find
        self.edges: list[list[int]] = [[] for _ in self.nodes]
        self.goal_ids = set(range(1, len(self.nodes)))
        for g in range(2, len(self.nodes)):
            self.parent[g] = 1  # all goals are roots of one goal tree (a forest of goal roots)
        self._arr: np.ndarray | None = None

    def array(self) -> np.ndarray:
        if self._arr is None or len(self._arr) != len(self.nodes):
            self._arr = np.array(self.nodes)
        return self._arr

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def components(self) -> list[int]:
        return [self.find(i) for i in range(len(self.nodes))]

    def add_root(self, q: np.ndarray) -> int:
        self.nodes.append(np.asarray(q, float))
        self.parent.append(len(self.nodes) - 1)
        self.edges.append([])
        return len(self.nodes) - 1

    def add(self, q: np.ndarray, parent: int) -> int:
        i = self.add_root(q)
        self.link(i, parent)
        return i

    def link(self, i: int, j: int) -> None:
        self.edges[i].append(j)
        self.edges[j].append(i)
        ri, rj = self.find(i), self.find(j)
        if ri != rj:
            # keep 0 and 1 as the representatives of the start and goal trees
            if rj in (0, 1):
                ri, rj = rj, ri
            self.parent[rj] = ri

    def shortest_path(self, weights: np.ndarray) -> list[np.ndarray] | None:
        import heapq

        dist = {0: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, 0)]
        done = set()
        while heap:
            d, i = heapq.heappop(heap)
            if i in done:
                continue
            done.add(i)
            if i in self.goal_ids:
                return geometry.trace_path(prev, i, self.nodes)
            for j in self.edges[i]:
                nd = d + float(np.abs(self.nodes[j] - self.nodes[i]) @ weights)
                if nd < dist.get(j, math.inf):
                    dist[j] = nd
                    prev[j] = i
                    heapq.heappush(heap, (nd, j))
        return None


class PlannerExpert:
    """The planner expert as a :class:`~agents.base.Policy` over a global-policy env.

    ``predict(obs, deterministic)`` ignores ``obs`` and reads the env's true state
    (``env.unwrapped.episode``), like :class:`sim2d.scripted.ScriptedController`; it notices a new
    episode by the env's new world object. It can label states visited by another policy (DAgger):
    call :meth:`predict` at every step of that policy's rollout, the path is then re-checked and
    repaired from wherever the arm is.
    """

    def __init__(self, env: Any, config: PlannerConfig | None = None, seed: int = 0) -> None:
        self.env = env
        self.config = config or PlannerConfig()
        self.seed = int(seed)
        self._episodes = 0
        self._world_id: int | None = None
        self.stats = PlannerStats()

    @property
    def episode(self):
        return self.env.unwrapped.episode

    def predict(self, obs: Any = None, deterministic: bool = True) -> np.ndarray:
        return self.action()

    # ------------------------------------------------------------------ episodes in several processes
    def skip_episodes(self, done: int) -> None:
        """Act as if ``done`` episodes had come before the next one (its planner's generator is then
        ``[seed, done + 1]``), so episode ``i`` of a roll-out can run in any process: call it with ``i``
        before the env's reset of episode ``i``."""
        self._episodes = int(done)
        self._world_id = None

    def episode_state(self) -> dict[str, Any]:
        """What this expert carries within the current episode (planner with its generator, plan,
        counters), to continue the episode in another process with :meth:`resume_episode`."""
        return {"episodes": self._episodes, "planners": self.planners, "active": self.planners.index(self.planner),
                "plan": self.plan, "retry_in": self._retry_in, "since_check": self._since_check}

    def resume_episode(self, state: dict[str, Any]) -> None:
        """Continue an episode another expert began on an equal env (same reset seed, same steps taken):
        call it right after this env's reset. The planner's counts in ``state`` join :attr:`stats`."""
        ep = self.episode
        self._world_id = id(ep.world)
        self._episodes = int(state["episodes"])
        self.planners = state["planners"]
        self.stats.merge(self.planners[0].stats)  # one stats object, shared by the planners
        for planner in self.planners:
            planner.robot, planner.th = ep.params.robot, ep.params.thresholds
            planner.stats = self.stats
        self.planner, self.plan = self.planners[state["active"]], state["plan"]
        self._retry_in, self._since_check = state["retry_in"], state["since_check"]

    # ------------------------------------------------------------------ internals
    def _sync(self) -> None:
        world = self.episode.world
        if id(world) != self._world_id:
            self._world_id = id(world)
            self._episodes += 1
            ep = self.episode
            rng = np.random.default_rng([self.seed, self._episodes])
            #: one planner per margin attempt (PlannerConfig.attempts), sharing the episode's generator
            self.planners = [RRTForestPlanner(ep.params.robot, ep.params.thresholds, c, rng)
                             for c in self.config.attempts()]
            for planner in self.planners:
                planner.stats = self.stats
            self.planner = self.planners[0]  #: the planner of the current plan: its margins check the plan
            self.plan: Plan | None = None
            self._retry_in = 0
            self._since_check = 0

    def _scenes(self):
        ep = self.episode
        return ep.scene(), ep.world.scene_geometry(ep.state, 0.0)

    def _replan(self, q: np.ndarray) -> None:
        scene, approach = self._scenes()
        for planner in self.planners:  # the wide margins first (PlannerConfig.wide_margins)
            self.plan = planner.plan(q, scene, approach)
            if self.plan is not None:
                self.planner = planner
                break
        self._since_check = 0
        if self.plan is None:
            self._retry_in = self.config.retry_every

    def _monitor(self, q: np.ndarray) -> None:
        """Re-check the remaining path on the current scene; repair or re-plan when blocked."""
        c = self.planner.config  # the margins the plan was made with
        scene, _ = self._scenes()
        checker = self.planner.checker(scene)
        wps = self.plan.waypoints
        if self.planner.path_free(q, wps, checker, c.recheck_margin):
            self.stats.checks += checker.n_checked
            return
        # repair: straight from here to the latest waypoint whose rest of the path is free
        m0 = self.planner.root_margin(q, checker, c.edge_margin)
        for j in range(len(wps) - 1, -1, -1):
            if (self.planner._root_edge_free(q, wps[j], checker, m0)
                    and self.planner.path_free(wps[j], wps[j + 1:], checker, c.recheck_margin, from_current=False)):
                self.plan.waypoints = wps[j:]
                self.stats.repairs += 1
                self.stats.checks += checker.n_checked
                return
        self.stats.checks += checker.n_checked
        self.stats.replans += 1
        self._replan(q)

    def _track_goal(self, q: np.ndarray) -> None:
        """Re-solve the last waypoint on the moving target (same base angle and elbow branch)."""
        ep = self.episode
        d = ep.world.damper_now(ep.world.target)
        tip = d.bolt_head + ep.params.thresholds.standoff * d.axis_out
        ang = math.atan2(-d.axis_out[1], -d.axis_out[0])
        base, sign = self.plan.branch
        sols = geometry.inverse_kinematics(tip, ang, ep.state.platform, ep.params.robot, base)
        sols = [s for s in sols if (np.sign(s[2]) or 1.0) == sign] or sols
        if sols:
            self.plan.waypoints[-1] = min(sols, key=lambda s: float(np.sum(np.abs(s - q))))

    def _shortcut_to_goal(self, q: np.ndarray) -> None:
        """Go straight for the goal as soon as the straight segment to it is free (checked every step),
        so the expert's action depends on the current state rather than on where the path began."""
        c = self.planner.config
        scene, _ = self._scenes()
        checker = self.planner.checker(scene)
        goal = self.plan.waypoints[-1]
        m0 = self.planner.root_margin(q, checker, c.edge_margin)
        if self.planner._root_edge_free(q, goal, checker, m0):
            self.plan.waypoints = [goal]
            self.stats.shortcuts += 1
        self.stats.checks += checker.n_checked

    def target(self) -> np.ndarray:
        """The joint configuration the controller steers to this step (current waypoint)."""
        self._sync()
        q = self.episode.state.q.copy()
        if self.plan is None:
            if self._retry_in > 0:
                self._retry_in -= 1
                return q
            self._replan(q)
            if self.plan is None:
                return q
        else:
            self._since_check += 1
            if self._since_check >= self.config.recheck_every:
                self._since_check = 0
                self._monitor(q)
                if self.plan is None:
                    return q
        self._track_goal(q)
        if self.config.goal_shortcut and len(self.plan.waypoints) > 1:
            self._shortcut_to_goal(q)
        wps = self.plan.waypoints
        while len(wps) > 1:
            err = float(np.max(np.abs(wps[0] - q)))
            if err < self.config.waypoint_tol or (err < self.config.pass_tol and self._segment_free(q, wps[1])):
                wps.pop(0)  # reached, or close enough and the way on to the next waypoint is free
                continue
            break
        return wps[0]

    def _segment_free(self, q: np.ndarray, q_next: np.ndarray) -> bool:
        scene, _ = self._scenes()
        checker = self.planner.checker(scene)
        m0 = self.planner.root_margin(q, checker, self.planner.config.edge_margin)
        ok = self.planner._root_edge_free(q, q_next, checker, m0)
        self.stats.checks += checker.n_checked
        return ok

    def action(self) -> np.ndarray:
        q_star = self.target()
        return rate_to_torque(q_star - self.episode.state.q, self.episode.params.robot, self._action_space())

    def _action_space(self):
        return getattr(self.env, "action_space", None)


def rate_to_torque(dq: np.ndarray, robot, action_space=None, dt: float = CONTROL_DT) -> np.ndarray:
    """``u = b * qdot_des``, ``qdot_des = dq / dt`` scaled uniformly into the rate limits, clipped.

    The actuator model of :meth:`sim2d.world.World.step` turns a torque u into the joint rate u / b,
    so this lands on the waypoint in one step when it is within reach, and otherwise moves along the
    straight joint-space segment towards it at the largest rate the torque limits allow (the action
    space's, if it is tighter than the robot's).
    """
    b = np.array(robot.joint_damping, float)
    limits = np.array(robot.torque_limits, float)
    if action_space is not None and np.shape(getattr(action_space, "high", None)) == (4,):
        limits = np.minimum(limits, np.asarray(action_space.high, float))
    rmax = limits / b
    rates = np.asarray(dq, float) / dt
    scale = float(np.max(np.abs(rates) / rmax))
    if scale > 1.0:
        rates = rates / scale
    return np.clip(rates * b, -limits, limits).astype(np.float32)

"""Gymnasium environments of the planar power-line maintenance scene (registered on import of sim2d).

====================  ======================================  =====================
id                    task                                    action
====================  ======================================  =====================
plmr/GlobalAvoid-v0   global obstacle avoidance (eq. 13)      4 joint torques
plmr/LocalApproach-v0 local approach (eq. 14)                 4 joint torques (half scale)
plmr/LocalTighten-v0  local tightening (eq. 15)               4 joint torques (half scale)
plmr/FullTask-v0      whole task, single-policy baseline      4 joint torques
plmr/Master-v0        master policy (eq. 9, 12)               {-1, 0, 1} once per second
====================  ======================================  =====================
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim2d import tasks
from sim2d.bolt_frame import episode_twist_torques, observe_in_bolt_frame, to_bolt_frame
from sim2d.curriculum import AdaptiveStartDistance
from sim2d.episode import START_KINDS, Episode
from sim2d.params import MASTER_PERIOD_STEPS, SceneParams

#: the three operation sub-policies in the order of the master's action values -1, 0, 1 (eq. 9)
SUB_POLICIES = tasks.SUBTASKS
LOCAL_ACTION_SCALE = 0.5  # Sect. 2.2.2: local policies' outputs are scaled to half the global range


def command_space(frame: str, torque_limits: np.ndarray, spins: bool, spin_limit: float) -> spaces.Box:
    """The action space of a sub-policy: joint torques within ``torque_limits`` (``frame="joint"``) or a
    tool twist in [-1, 1]^3 (``frame="bolt"``, A22), then the socket's spin torque if it ``spins`` (A26):
    within [0, ``spin_limit``] N*m in the joint frame (the socket is a ratchet), and in the bolt frame as
    [-1, 1] mapped onto that range (-1: no torque, 0: half of it, 1: all of it)."""
    if frame == "bolt":
        return spaces.Box(-1.0, 1.0, (3 + int(spins),), np.float32)
    high = np.asarray(torque_limits, dtype=np.float32)
    low = -high
    if spins:
        high, low = np.append(high, np.float32(spin_limit)), np.append(low, np.float32(0.0))
    return spaces.Box(low, high, dtype=np.float32)


def sub_policy_command(episode: Episode, action: Any, frame: str, spins: bool,
                       torque_bounds: np.ndarray) -> tuple[np.ndarray, float]:
    """Joint torques and spin torque (N*m) for one control step of ``action`` in :func:`command_space`'s
    layout: a bolt-frame twist is resolved into torques within ``torque_bounds`` (:mod:`sim2d.bolt_frame`)."""
    a = np.asarray(action, dtype=float)
    if frame == "bolt":
        flat = a.reshape(-1)
        spin = 0.5 * (float(flat[3]) + 1.0) * episode.params.socket.spin_torque_limit if spins else 0.0
        return episode_twist_torques(episode, flat[:3], torque_bounds), spin
    if spins:
        flat = a.reshape(-1)
        return flat[:4], float(flat[4])
    return a, 0.0


class _SceneRendering:
    """``snapshot()`` and ``render()`` shared by every plmr env (drawing imported only when asked)."""

    def snapshot(self):
        """A drawing-ready :class:`~sim2d.snapshot.SceneSnapshot` of the current instant."""
        from sim2d.snapshot_builder import build_snapshot

        return build_snapshot(self.episode, self.active_policy)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sim2d.render import render_rgb

        return render_rgb(self.snapshot())


class PlanarLineEnv(_SceneRendering, gym.Env):
    """Base of the torque-level envs; see the subclasses' docstrings for each task's spec."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    task: str = "global"  #: sub-task whose reward, sub-goal and start state this env uses
    policy: str = "global"  #: which Table 1 subset is observed
    start: str = "free"
    action_scale: float = 1.0

    #: the interfaces this task offers: ``joint`` (the paper's: Table 1 errors in the world frame, joint
    #: torques out) and, for the local tasks, ``bolt`` (errors in the bolt's frame, a tool twist out, A22)
    FRAMES: tuple[str, ...] = ("joint",)

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, render_mode: str | None = None,
                 params: SceneParams | None = None, frame: str = "joint", tightening: str = "feed",
                 start: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: allowed None or 'rgb_array'")
        if frame not in self.FRAMES:
            raise ValueError(f"frame {frame!r}: allowed {', '.join(map(repr, self.FRAMES))}")
        if start is not None:
            if start not in START_KINDS:
                raise ValueError(f"start {start!r}: allowed {', '.join(map(repr, START_KINDS))}")
            self.start = start  #: this env's start-state kind (the class's by default)
        self.episode = Episode(damper, difficulty, wind, wind_angle, params, tightening)
        self.render_mode = render_mode
        self.damper, self.difficulty_name = damper, difficulty
        self.frame = frame
        #: indicators observed beyond the policy's Table 1 subset (A26: the bolt-frame tightening's posture error)
        self.extra_indicators = tasks.BOLT_FRAME_EXTRA.get(self.policy, ()) if frame == "bolt" else ()
        self._index = tasks.policy_index(self.policy, self.extra_indicators)
        n = len(self._index)
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(n,), dtype=np.float32)
        limits = np.array(self.episode.params.robot.torque_limits, dtype=np.float32) * self.action_scale
        self.torque_bounds = limits.astype(float)
        #: the socket's spin torque is a command of its own (A26): of the tightening policy and the single policy
        self.spins = tightening == "spin" and self.task in ("tighten", "single")
        self.action_space = command_space(frame, limits, self.spins, self.episode.params.socket.spin_torque_limit)
        self._obs_rng = None
        self.active_policy = self.policy if self.policy in SUB_POLICIES else None
        #: an adaptive reverse curriculum of the start (A23, A28) that this env's outcomes drive, or None
        self.curriculum: AdaptiveStartDistance | None = None
        self._episode_open = False

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self.curriculum is not None and self._episode_open:
            self.curriculum.record(False)  # the last episode ended without a termination
        self._episode_open = True
        super().reset(seed=seed)
        options = options or {}
        standoff = options["standoff"] if "standoff" in options else self._draw_standoff()
        self._standoff = standoff
        progress = options["progress"] if "progress" in options else self._draw_progress()
        self.episode.reset(self.np_random, options.get("start", self.start), options.get("target"),
                           options.get("heads"), standoff, progress)
        self._phase = 0
        self._obs = self._observe()
        return self._obs, self._info(False, False, [])

    def step(self, action):
        out = self._step(action)
        if out[2]:
            self._episode_open = False
            if self.curriculum is not None:
                self.curriculum.record(out[4]["success"])
        return out

    def _draw_progress(self) -> float:
        """The bolt's progress at the start of an episode (0: loose)."""
        return 0.0

    def _step(self, action):
        u, spin = sub_policy_command(self.episode, action, self.frame, self.spins, self.torque_bounds)
        report = self.episode.step(u, spin)
        if report.physics_fault:
            return self._obs.copy(), 0.0, False, True, self._info(False, False, [], fault=True)
        rew = self.episode.params.rewards
        _, e, m = self.episode.errors()
        if report.collision:
            self._obs = self._observe()
            return self._obs, rew.collision, True, False, self._info(False, True, report.contacts)
        reward, success = self._reward(e, m, report.effort)
        self._obs = self._observe()
        return self._obs, float(reward), success, False, self._info(success, False, [])

    def _draw_standoff(self) -> float | None:
        """Distance of a ``standoff`` start in front of the bolt head (None: the default)."""
        return None

    def _reward(self, e: tasks.Errors, m: tasks.Metrics, effort: float) -> tuple[float, bool]:
        th, w = self.episode.params.thresholds, self.episode.params.rewards
        if tasks.subgoal_reached(self.task, e, self.episode.progress, th):
            return w.completion, True
        return tasks.dense_reward(self.task, e, m, th, w), False

    def _observe(self) -> np.ndarray:
        if self.frame == "bolt":
            return observe_in_bolt_frame(self.episode, self.np_random, self._index)
        return self.episode.observation(self.np_random, self._index)

    def _info(self, success: bool, collision: bool, contacts: list[str], fault: bool = False) -> dict[str, Any]:
        ep = self.episode
        return {
            "success": bool(success), "collision": bool(collision), "physics_fault": bool(fault),
            "contacts": contacts, "tool_path_length": float(ep.path_length), "time_s": float(ep.time),
            "progress": float(ep.progress), "active_policy": self.active_policy,
            "target": int(ep.world.target), "head": ep.world.heads[ep.world.target],
            "wind_speed": float(ep.wind_spec.mean_speed),
        }


class GlobalAvoidEnv(PlanarLineEnv):
    """Global obstacle avoidance sub-policy (Sect. 3.3.2, eq. 13).

    **Description.** The arm starts at rest in a random collision-free configuration between the
    four sub-conductors and must bring its wrist and tool tip to the stand-off pose 0.10 m in front
    of the target bolt head, on its axis, without touching conductors, dampers, bolts or itself,
    while wind sways the line.

    **Action** ``Box(-u_limit, u_limit, (4,), float32)``: torques (N·m) of base, shoulder, elbow,
    wrist; limits (40, 40, 20, 5). **Observation** ``Box(-10, 10, (25,), float32)``: Table 1 subset
    ``P_m, P_j, C, D, M_wp, M_tp`` (see :data:`sim2d.tasks.INDICATORS` for every index), with a
    wind-driven Gaussian disturbance.

    **Reward** (eq. 13): +100 on the sub-goal, -200 on collision, otherwise
    ``a_g*M_wp + b_g*M_tp`` within 0.15 m of the stand-off point and half of it further away.
    **Termination**: sub-goal reached or collision. **Truncation**: 200 steps (20 s) by the
    registered TimeLimit, or a physics fault (``info["physics_fault"]``).
    **Arguments**: ``damper`` (FD-5, FDZ-5F), ``difficulty`` (low, high), ``wind`` (mean speed m/s,
    None draws it from the difficulty), ``wind_angle`` (rad, None draws it), ``render_mode``.
    **Version** v0.
    """

    task = policy = "global"
    start = "free"


class LocalApproachEnv(PlanarLineEnv):
    """Local approach sub-policy (Sect. 3.3.3, eq. 14).

    **Description.** The arm starts near the stand-off pose (about where the global policy hands
    over) and must put the socket on the bolt head with the tool axis on the bolt axis.
    **Action** ``Box((4,))``: joint torques at half the global scale (20, 20, 10, 2.5 N·m).
    **Observation** ``Box(-10, 10, (31,))``: ``P_m, V_m, P_j, V_j, C, D, M_tp, M_ta``.
    **Reward** (eq. 14): +100 when the tip is within 8 mm of the head and the posture error is
    below 0.08 rad, -200 on collision (the socket touching the head off-axis is a collision),
    otherwise ``a_a*M_tp + b_a*M_ta``. **Termination**: sub-goal or collision. **Truncation**:
    100 steps (10 s) or a physics fault. ``info["start_distance"]``: the episode's start distance in
    front of the head (m). **Arguments** as :class:`GlobalAvoidEnv`, and
    ``start_distance=(lo, hi)`` (m): draw each episode's start distance in front of the head
    uniformly from it instead of the stand-off's 0.10 m (a training start distribution, departure
    A20; reset ``options={"standoff": d}`` sets one episode's); ``start_distance="adaptive"``: from
    an adaptive reverse curriculum that moves the starts out to the stand-off as the env's episodes
    succeed (:class:`sim2d.curriculum.AdaptiveStartDistance`, departure A23);
    ``frame="bolt"``: observe the tool error in the bolt's frame and act by a tool twist
    ``Box(-1, 1, (3,))`` (along the bolt axis towards the head, across it, turn rate) that a
    resolved-rate layer turns into the same joint torques (:mod:`sim2d.bolt_frame`, departure A22);
    ``frame="joint"`` (default) is the paper's interface above. **Version** v0.
    """

    task = policy = "approach"
    start = "standoff"
    action_scale = LOCAL_ACTION_SCALE
    FRAMES = ("joint", "bolt")

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, render_mode: str | None = None,
                 params: SceneParams | None = None, start_distance: tuple[float, float] | str | None = None,
                 frame: str = "joint", tightening: str = "feed", start: str | None = None) -> None:
        super().__init__(damper, difficulty, wind, wind_angle, render_mode, params, frame, tightening, start)
        if start_distance == "adaptive":
            self.curriculum = AdaptiveStartDistance(d_cap=self.episode.params.thresholds.standoff)
            self.start_distance = None
        else:
            self.start_distance = _checked_start_distance(start_distance)

    def _draw_standoff(self) -> float | None:
        if self.curriculum is not None:
            return self.curriculum.draw(self.np_random)
        if self.start_distance is None:
            return None
        lo, hi = self.start_distance
        return float(self.np_random.uniform(lo, hi))

    def _info(self, success, collision, contacts, fault=False):
        info = super()._info(success, collision, contacts, fault)
        standoff = self._standoff
        info["start_distance"] = float(self.episode.params.thresholds.standoff if standoff is None else standoff)
        return info


def _checked_start_distance(value: Any) -> tuple[float, float] | None:
    """``start_distance`` as a (lo, hi) pair of distances in 0.005..0.3 m with lo <= hi, or None."""
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"start_distance {value!r}: allowed a pair (lo, hi) of distances in m, or 'adaptive'") from None
    if not (0.005 <= lo <= hi <= 0.3):
        raise ValueError(f"start_distance {value!r}: allowed 0.005 <= lo <= hi <= 0.3 (m), or 'adaptive'")
    return lo, hi


class LocalTightenEnv(PlanarLineEnv):
    """Local tightening sub-policy (Sect. 3.3.4, eq. 15).

    **Description.** The socket starts on the bolt head; feeding it along the bolt axis while
    coaxial (eq. 11 error below 6 mm, posture below 0.15 rad) advances the bolt; the sub-task ends
    when it is screwed to the bottom (the plane cannot show the wrench's spin: axial feed while
    engaged stands for turning). **Action**: joint torques at half scale. **Observation**
    ``Box(-10, 10, (32,))``: ``P_m, V_m, P_j, V_j, C, D, M_tp (head), M_tc, M_tp (bottom), progress``.
    **Reward** (eq. 15): +100 when screwed down, -200 on collision (off-axis contact with the
    bolt), otherwise ``a_t*M_tp + b_t*M_tc``. **Termination**: screwed down or collision.
    **Truncation**: 100 steps (10 s) or a physics fault. **Arguments** as :class:`GlobalAvoidEnv`.
    **Version** v0.
    """

    task = policy = "tighten"
    start = "engaged"
    action_scale = LOCAL_ACTION_SCALE
    FRAMES = ("joint", "bolt")

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, render_mode: str | None = None,
                 params: SceneParams | None = None, frame: str = "joint", tightening: str = "feed",
                 start: str | None = None, start_progress: str | None = None) -> None:
        super().__init__(damper, difficulty, wind, wind_angle, render_mode, params, frame, tightening, start)
        if start_progress not in (None, "adaptive"):
            raise ValueError(f"start_progress {start_progress!r}: allowed None or 'adaptive'")
        if start_progress == "adaptive":  # the remaining travel, from nearly seated out to loose (A28)
            self.curriculum = AdaptiveStartDistance(lo=0.02, d_start=0.1, d_cap=1.0)

    def _draw_progress(self) -> float:
        if self.curriculum is None:
            return 0.0
        return 1.0 - self.curriculum.draw(self.np_random)


class FullTaskEnv(PlanarLineEnv):
    """The whole task at torque level for the single-policy baseline (Sect. 4.3).

    **Description.** From a random collision-free start, reach, approach and tighten the target
    bolt with one policy. **Action**: joint torques at the global scale. **Observation**
    ``Box(-10, 10, (40,))``: all Table 1 indicators (as the master sees them). **Reward**: the
    reward design of Sect. 3.3 staged by progress — the dense term of eq. 13, then 14, then 15 for
    the current stage, +10 when a stage's sub-goal is passed, +100 when the bolt is screwed down,
    -200 on collision, minus ``c_m*u^T u`` (normalised torques) as in eq. 12.
    **Termination**: bolt screwed down or collision. **Truncation**: 1000 steps (100 s) or a
    physics fault. **Arguments** as :class:`GlobalAvoidEnv`. **Version** v0.
    """

    task = policy = "single"
    start = "free"

    def _reward(self, e: tasks.Errors, m: tasks.Metrics, effort: float) -> tuple[float, bool]:
        th, w = self.episode.params.thresholds, self.episode.params.rewards
        stage = SUB_POLICIES[self._phase]
        bonus = 0.0
        if tasks.subgoal_reached(stage, e, self.episode.progress, th):
            if self._phase == 2:
                return w.completion, True
            self._phase += 1
            bonus = w.milestone
            stage = SUB_POLICIES[self._phase]
        return tasks.dense_reward(stage, e, m, th, w) + bonus - w.c_m * effort / 4.0, False

    def _info(self, success, collision, contacts, fault=False):
        info = super()._info(success, collision, contacts, fault)
        info["stage"] = SUB_POLICIES[getattr(self, "_phase", 0)]
        self.active_policy = info["stage"]  # shown by the renderer
        return info


def sub_policy_frame(policy: Any) -> str:
    """The interface a sub-policy was trained with: ``"bolt"`` for a bolt-frame local policy (A22), whose
    ``trained_env_kwargs`` (set by ``agents.checkpoint.load_policy`` from its checkpoint) say so; else ``"joint"``."""
    return (getattr(policy, "trained_env_kwargs", None) or {}).get("frame", "joint")


def _predict(policy: Any, obs: np.ndarray) -> np.ndarray:
    """``policy.predict`` accepting both a bare array and SB3's ``(action, state)`` return."""
    out = policy.predict(obs, deterministic=True)
    return np.asarray(out[0] if isinstance(out, tuple) else out, dtype=float)


class MasterEnv(_SceneRendering, gym.Env):
    """Master policy: choose the operation sub-policy once per second (Sect. 3.2-3.3.1, eq. 9, 12).

    **Description.** Every step the master picks -1 (global obstacle avoidance), 0 (local approach)
    or 1 (local tightening); the chosen sub-policy then drives the joints for 10 control steps
    (1 s at 10 Hz) from its own observation subset. The sub-policies are any objects with
    ``predict(obs, deterministic)`` (ours, Stable-Baselines3 models, the scripted controller);
    ``sub_policies=None`` uses the scripted controller's phases. A bolt-frame approach policy
    (:func:`sub_policy_frame`) sees its observation in the bolt's frame and its tool twist is resolved
    into torques, as in ``LocalApproachEnv(frame="bolt")``. **Action** ``Discrete(3, start=-1)``.
    **Observation** ``Box(-10, 10, (40,))``: all Table 1 indicators. **Reward** (eq. 12) per
    decision: +100 when the bolt is screwed down, -200 on collision, otherwise
    ``a_m*M_tp + b_m*M_tc - c_m*u^T u`` near the bolt ("final goal approach") and
    ``a_m*M_tp + b_m*M_ta - c_m*u^T u`` elsewhere, ``u^T u`` the mean normalised effort of the second.
    **Termination**: bolt screwed down or collision. **Truncation**: 100 decisions (100 s) or a
    physics fault. ``info["trace"]`` holds the per-control-step joint positions and the active
    sub-policy of the last decision (for Fig. 5). **Arguments** as :class:`GlobalAvoidEnv` plus
    ``sub_policies`` (mapping of "global", "approach", "tighten" to policies). **Version** v0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, sub_policies: dict[str, Any] | None = None,
                 render_mode: str | None = None, params: SceneParams | None = None,
                 tightening: str = "feed") -> None:
        self._inner = FullTaskEnv(damper, difficulty, wind, wind_angle, render_mode, params, tightening=tightening)
        self.episode = self._inner.episode
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(tasks.FULL_SIZE,), dtype=np.float32)
        self.action_space = spaces.Discrete(3, start=-1)
        self.sub_policies = sub_policies
        self._index = {p: tasks.policy_index(p) for p in SUB_POLICIES}
        self._bolt_index = {p: tasks.policy_index(p, tasks.BOLT_FRAME_EXTRA.get(p, ())) for p in SUB_POLICIES}
        scale = np.array(self.episode.params.robot.torque_limits)
        #: torque bounds of each sub-policy (the local ones at half scale, Sect. 2.2.2)
        self.sub_policy_limits = {"global": scale, "approach": scale * LOCAL_ACTION_SCALE,
                                  "tighten": scale * LOCAL_ACTION_SCALE}
        self.active_policy = None

    def _policy(self, name: str):
        if self.sub_policies is None:
            from sim2d.scripted import ScriptedController

            if not hasattr(self, "_scripted"):
                self._scripted = ScriptedController(self)
            return self._scripted.phase_policy(name)
        return self.sub_policies[name]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._inner.np_random = self.np_random
        obs, info = self._inner.reset(options=options)
        self.active_policy = None
        full = self.episode.full_state(self.np_random)
        self._full = full
        info["trace"] = []
        return full, info

    def step(self, action):
        a = int(np.asarray(action).item())
        if a not in (-1, 0, 1):
            raise ValueError(f"master action {action!r}: allowed -1, 0, 1")
        name = SUB_POLICIES[a + 1]
        self.active_policy = self._inner.active_policy = name
        policy = self._policy(name)
        ep = self.episode
        w, th = ep.params.rewards, ep.params.thresholds
        limits = self.sub_policy_limits[name]
        efforts, trace = [], []
        fault = collision = False
        contacts: list[str] = []
        frame = sub_policy_frame(policy)
        spins = name == "tighten" and ep.tightening == "spin"
        index = self._bolt_index[name] if frame == "bolt" else self._index[name]
        for _ in range(MASTER_PERIOD_STEPS):
            if frame == "bolt":
                sub_obs = to_bolt_frame(self._full.astype(float), ep.targets().axis_out)[index].astype(np.float32)
            else:
                sub_obs = self._full[index]
            action = _predict(policy, sub_obs)
            if spins and action.size != (4 if frame == "bolt" else 5):
                raise ValueError(f"tighten sub-policy gives {action.size} actions: a master with tightening='spin' "
                                 "needs one that commands the socket's spin (train it with tightening='spin')")
            u, spin = sub_policy_command(ep, action, frame, spins, limits)
            if frame != "bolt":
                u = np.clip(u, -limits, limits)
            report = ep.step(u, spin)
            efforts.append(report.effort / 4.0)
            trace.append({"time_s": ep.time, "q": ep.state.q.tolist(), "policy": name})
            if report.physics_fault:
                fault = True
                break
            self._full = ep.full_state(self.np_random)
            if report.collision:
                collision, contacts = True, report.contacts
                break
            if ep.progress >= 1.0 - 1e-9:
                break
        info = self._inner._info(False, collision, contacts, fault)
        info["trace"] = trace
        if fault:
            return self._full, 0.0, False, True, info
        if collision:
            return self._full, w.collision, True, False, info
        if ep.progress >= 1.0 - 1e-9:
            info["success"] = True
            return self._full, w.completion, True, False, info
        _, e, m = ep.errors()
        reward = tasks.master_reward(e, m, float(np.mean(efforts)), th, w)
        return self._full, float(reward), False, False, info


ENV_CLASSES = {
    "global": GlobalAvoidEnv,
    "approach": LocalApproachEnv,
    "tighten": LocalTightenEnv,
    "single": FullTaskEnv,
    "master": MasterEnv,
}
POLICY_ENV_IDS = {
    "global": "plmr/GlobalAvoid-v0",
    "approach": "plmr/LocalApproach-v0",
    "tighten": "plmr/LocalTighten-v0",
    "single": "plmr/FullTask-v0",
    "master": "plmr/Master-v0",
}
MAX_EPISODE_STEPS = {"global": 200, "approach": 100, "tighten": 100, "single": 1000, "master": 100}


def register_envs() -> None:
    for policy, env_id in POLICY_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"sim2d.envs:{ENV_CLASSES[policy].__name__}",
                         max_episode_steps=MAX_EPISODE_STEPS[policy])

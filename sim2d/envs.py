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

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim2d import tasks
from sim2d.bolt_frame import observe_in_bolt_frame
from sim2d.curriculum import AdaptiveStartDistance
from sim2d.episode import START_KINDS, Episode
from sim2d.params import MASTER_PERIOD_STEPS, SceneParams
from sim2d.proximity import PROXIMITY_POLICIES, PROXIMITY_SIZE, proximity_features
from sim2d.subpolicy import (LEADS, LOCAL_ACTION_SCALE, PERIODS, SubPolicyDriver, command_space,  # noqa: F401
                             lead_in, sub_policy_command, sub_policy_frame)

#: the three operation sub-policies in the order of the master's action values -1, 0, 1 (eq. 9)
SUB_POLICIES = tasks.SUBTASKS
#: an env's start kinds: an episode's own (:data:`sim2d.episode.START_KINDS`) and a lead-in ``rollout`` (A29)
ENV_START_KINDS = (*START_KINDS, "rollout")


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
                 start: str | None = None, lead_policy: Any = None, rollout_share: float = 1.0,
                 period: str = "fixed", proximity: bool = False) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: allowed None or 'rgb_array'")
        if frame not in self.FRAMES:
            raise ValueError(f"frame {frame!r}: allowed {', '.join(map(repr, self.FRAMES))}")
        if start is not None:
            if start not in ENV_START_KINDS:
                raise ValueError(f"start {start!r}: allowed {', '.join(map(repr, ENV_START_KINDS))}")
            self.start = start  #: this env's start-state kind (the class's by default)
        self._check_lead(lead_policy, rollout_share)
        #: the frozen sub-policy that hands over to this one in a ``rollout`` start (A29)
        self.lead_policy = lead_policy
        self.rollout_share = float(rollout_share)
        if period not in PERIODS:
            raise ValueError(f"period {period!r}: allowed {', '.join(map(repr, PERIODS))}")
        self.period = period  #: the master's period rule that a ``rollout`` start's lead follows (A30)
        self.episode = Episode(damper, difficulty, wind, wind_angle, params, tightening)
        self.render_mode = render_mode
        self.damper, self.difficulty_name = damper, difficulty
        self.frame = frame
        #: indicators observed beyond the policy's Table 1 subset (A26: the bolt-frame tightening's posture error)
        self.extra_indicators = tasks.BOLT_FRAME_EXTRA.get(self.policy, ()) if frame == "bolt" else ()
        self._index = tasks.policy_index(self.policy, self.extra_indicators)
        if not isinstance(proximity, bool):
            raise ValueError(f"proximity {proximity!r}: allowed True or False")
        if proximity and self.policy not in PROXIMITY_POLICIES:
            raise ValueError(f"proximity on {self.policy!r}: allowed only for {', '.join(map(repr, PROXIMITY_POLICIES))}")
        #: the policy also senses its clearance to the obstacles (:mod:`sim2d.proximity`, A32)
        self.proximity = proximity
        n = len(self._index) + (PROXIMITY_SIZE if proximity else 0)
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
        self.start_kind = self.start

    def _check_lead(self, lead_policy: Any, rollout_share: Any) -> None:
        """A ``rollout`` start needs a lead policy, and a lead policy needs a local task (A29)."""
        share = float(rollout_share) if isinstance(rollout_share, (int, float)) else float("nan")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"rollout_share {rollout_share!r}: allowed a share in 0..1")
        if self.start == "rollout" and self.task not in LEADS:
            raise ValueError(f"start 'rollout' on {self.task!r}: allowed only for {', '.join(map(repr, LEADS))}")
        if self.start == "rollout" and lead_policy is None:
            lead = LEADS[self.task][0]
            raise ValueError(f"start 'rollout' needs lead_policy: the frozen {lead} policy that hands over")
        if lead_policy is not None and not hasattr(lead_policy, "predict"):
            raise ValueError(f"lead_policy {lead_policy!r}: allowed a policy with predict(obs, deterministic) "
                             "(a checkpoint path is loaded by agents.trainer.EnvFactory)")

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self.curriculum is not None and self._episode_open and self.start_kind != "rollout":
            self.curriculum.record(False)  # the last episode ended without a termination
        self._episode_open = True
        super().reset(seed=seed)
        options = options or {}
        start = options.get("start", self.start)
        if start == "rollout" and (self.task not in LEADS or self.lead_policy is None):
            raise ValueError(f"start 'rollout' on {self.task!r}: needs a local task built with a lead_policy")
        if start == "rollout" and (self.rollout_share >= 1.0 or self.np_random.random() < self.rollout_share):
            start = "rollout" if lead_in(self.episode, self.np_random, self.task, self.lead_policy, options.get("target"),
                                         options.get("heads"), self.period) else LEADS[self.task][2]
        elif start == "rollout":
            start = LEADS[self.task][2]
        #: this episode's start kind ("rollout": a lead policy's hand-over; the curriculum learns from the others)
        self.start_kind = start
        if start != "rollout":
            standoff = options["standoff"] if "standoff" in options else self._draw_standoff()
            progress = options["progress"] if "progress" in options else self._draw_progress()
            self.episode.reset(self.np_random, start, options.get("target"), options.get("heads"), standoff, progress)
        else:
            standoff = None
        self._standoff = standoff
        self._phase = 0
        self._obs = self._observe()
        return self._obs, self._info(False, False, [])

    def carry_state(self) -> dict[str, Any]:
        """What this env hands from one episode to the next (the rest a reset draws anew): the adaptive
        start curriculum, whether the last episode is still open (a reset then counts it as a failure) and
        the last start kind. With it, a seeded reset and the episode's actions rebuild an env exactly
        (:mod:`agents.episode_replay`, exact resume)."""
        return copy.deepcopy({"curriculum": self.curriculum, "episode_open": self._episode_open,
                              "start_kind": self.start_kind})

    def load_carry_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`carry_state`."""
        self.curriculum = copy.deepcopy(state["curriculum"])
        self._episode_open = bool(state["episode_open"])
        self.start_kind = state["start_kind"]

    def step(self, action):
        out = self._step(action)
        if out[2]:
            self._episode_open = False
            if self.curriculum is not None and self.start_kind != "rollout":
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
        _, e, m = self.episode.errors()
        if report.collision:
            self._obs = self._observe()
            reward = tasks.terminal_reward("collision", self.episode.params.rewards)
            return self._obs, reward, True, False, self._info(False, True, report.contacts)
        reward, success = self._reward(e, m, report.effort)
        self._obs = self._observe()
        return self._obs, float(reward), success, False, self._info(success, False, [])

    def _draw_standoff(self) -> float | None:
        """Distance of a ``standoff`` start in front of the bolt head (None: the default)."""
        return None

    def _reward(self, e: tasks.Errors, m: tasks.Metrics, effort: float) -> tuple[float, bool]:
        th, w = self.episode.params.thresholds, self.episode.params.rewards
        if tasks.subgoal_reached(self.task, e, self.episode.progress, th):
            return tasks.terminal_reward("completion", w), True
        return tasks.dense_reward(self.task, e, m, th, w), False

    def _observe(self) -> np.ndarray:
        if self.frame == "bolt":
            obs = observe_in_bolt_frame(self.episode, self.np_random, self._index)
        else:
            obs = self.episode.observation(self.np_random, self._index)
        return np.concatenate([obs, proximity_features(self.episode)]) if self.proximity else obs

    def _info(self, success: bool, collision: bool, contacts: list[str], fault: bool = False) -> dict[str, Any]:
        ep = self.episode
        return {
            "success": bool(success), "collision": bool(collision), "physics_fault": bool(fault),
            "contacts": contacts, "tool_path_length": float(ep.path_length), "time_s": float(ep.time),
            "progress": float(ep.progress), "active_policy": self.active_policy,
            "target": int(ep.world.target), "head": ep.world.heads[ep.world.target],
            "wind_speed": float(ep.wind_spec.mean_speed), "start_kind": self.start_kind,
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
    wind-driven Gaussian disturbance; with ``proximity=True`` (34,): then the arm's clearances to the
    obstacles and their gradient (:mod:`sim2d.proximity`, A32; also offered by the single policy's env).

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
    ``frame="joint"`` (default) is the paper's interface above; ``proximity=True``: also observe the arm's
    clearances to the obstacles (9 more numbers, :mod:`sim2d.proximity`, departure A32). **Version** v0.
    """

    task = policy = "approach"
    start = "standoff"
    action_scale = LOCAL_ACTION_SCALE
    FRAMES = ("joint", "bolt")

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, render_mode: str | None = None,
                 params: SceneParams | None = None, start_distance: tuple[float, float] | str | None = None,
                 frame: str = "joint", tightening: str = "feed", start: str | None = None,
                 lead_policy: Any = None, rollout_share: float = 1.0,
                 period: str = "fixed", proximity: bool = False) -> None:
        super().__init__(damper, difficulty, wind, wind_angle, render_mode, params, frame, tightening, start,
                         lead_policy, rollout_share, period, proximity)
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
                 start: str | None = None, start_progress: str | None = None,
                 lead_policy: Any = None, rollout_share: float = 1.0,
                 period: str = "fixed") -> None:
        super().__init__(damper, difficulty, wind, wind_angle, render_mode, params, frame, tightening, start,
                         lead_policy, rollout_share, period)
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
                return tasks.terminal_reward("completion", w), True
            self._phase += 1
            bonus = w.milestone
            stage = SUB_POLICIES[self._phase]
        return tasks.dense_reward(stage, e, m, th, w) + bonus - tasks.effort_penalty(effort, w), False

    def _info(self, success, collision, contacts, fault=False):
        info = super()._info(success, collision, contacts, fault)
        info["stage"] = SUB_POLICIES[getattr(self, "_phase", 0)]
        self.active_policy = info["stage"]  # shown by the renderer
        return info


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
    ``sub_policies`` (mapping of "global", "approach", "tighten" to policies). ``period``: ``"fixed"`` (every decision lasts 1 s, the paper's) or ``"subgoal"`` (a decision also ends
    as soon as the active sub-policy's sub-goal holds, A30). **Version** v0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, damper: str = "FD-5", difficulty: str = "low", wind: float | None = None,
                 wind_angle: float | None = None, sub_policies: dict[str, Any] | None = None,
                 render_mode: str | None = None, params: SceneParams | None = None,
                 tightening: str = "feed", period: str = "fixed") -> None:
        if period not in PERIODS:
            raise ValueError(f"period {period!r}: allowed {', '.join(map(repr, PERIODS))}")
        #: ``fixed``: every decision lasts 1 s (Sect. 4); ``subgoal``: it also ends when the active sub-policy's
        #: sub-goal holds, and the master decides again (an option's termination condition, A30)
        self.period = period
        self._inner = FullTaskEnv(damper, difficulty, wind, wind_angle, render_mode, params, tightening=tightening)
        self.episode = self._inner.episode
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(tasks.FULL_SIZE,), dtype=np.float32)
        self.action_space = spaces.Discrete(3, start=-1)
        self.sub_policies = sub_policies
        self._driver = SubPolicyDriver(self.episode)
        #: torque bounds of each sub-policy (the local ones at half scale, Sect. 2.2.2)
        self.sub_policy_limits = self._driver.limits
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

    def carry_state(self) -> dict[str, Any]:
        """What one episode hands to the next (:meth:`PlanarLineEnv.carry_state` of the inner env)."""
        return self._inner.carry_state()

    def load_carry_state(self, state: dict[str, Any]) -> None:
        self._inner.load_carry_state(state)

    def step(self, action):
        try:
            value = float(np.asarray(action).item())
        except (TypeError, ValueError):  # not one number (several, or not numeric)
            value = float("nan")
        if value not in (-1.0, 0.0, 1.0):  # NaN, inf and fractions included
            raise ValueError(f"master action {action!r}: allowed -1, 0, 1")
        a = int(value)
        name = SUB_POLICIES[a + 1]
        self.active_policy = self._inner.active_policy = name
        policy = self._policy(name)
        ep = self.episode
        w, th = ep.params.rewards, ep.params.thresholds
        out = self._driver.run(name, policy, self._full, self.np_random, MASTER_PERIOD_STEPS,
                               stop_at_subgoal=self.period == "subgoal")
        self._full = out.full
        efforts, trace, fault, collision, contacts = out.efforts, out.trace, out.fault, out.collision, out.contacts
        info = self._inner._info(False, collision, contacts, fault)
        info["trace"] = trace
        if fault:
            return self._full, 0.0, False, True, info
        if collision:
            return self._full, tasks.terminal_reward("collision", w), True, False, info
        if ep.progress >= 1.0 - 1e-9:
            info["success"] = True
            return self._full, tasks.terminal_reward("completion", w), True, False, info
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

"""Running frozen operation sub-policies on an :class:`~sim2d.episode.Episode` (Sect. 3.2, eq. 9).

The master env (:class:`sim2d.envs.MasterEnv`) lets the chosen sub-policy drive the joints for one
decision period (1 s, ten control steps) from its own Table 1 subset. :class:`SubPolicyDriver` is that
execution, in one place. The local envs use it too, for **hand-over starts** (departure A29): with
``start="rollout"`` an approach episode begins where a frozen global policy really hands over, and a
tightening episode where a frozen approach policy does (:func:`lead_in`):

* the lead policy runs from its own start kind (:data:`LEADS`) in whole decision periods, as under
  the master;
* the hand-over is the first decision boundary at which the lead's sub-goal holds (the oracle master's
  rule, :meth:`sim2d.scripted.ScriptedController.choose_phase`), wherever the lead drifted within the
  period and at whatever speed it arrives; under the ``subgoal`` period of A30 (:data:`PERIODS`), the
  control step at which it first holds;
* a lead-in that collides or times out is drawn again; after :data:`LEAD_IN_TRIES` failures the episode
  starts from the fallback kind of :data:`LEADS` instead (``info["start_kind"]`` says which).

A sub-policy is any object with ``predict(obs, deterministic)``. Its interface is read from the env
keyword arguments it was trained with (:func:`sub_policy_frame`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sim2d import tasks
from sim2d.bolt_frame import episode_twist_torques, to_bolt_frame
from sim2d.episode import Episode
from sim2d.params import MASTER_PERIOD_STEPS
from sim2d.proximity import proximity_features

LOCAL_ACTION_SCALE = 0.5  # Sect. 2.2.2: local policies' outputs are scaled to half the global range
#: per local task: (the lead sub-policy that hands over to it, the lead's start kind, the fallback start kind)
LEADS = {"approach": ("global", "free", "handover"), "tighten": ("approach", "handover", "seated")}
LEAD_IN_DECISIONS = 20  #: decision periods a lead-in may take (the global env's 200-step limit)
LEAD_IN_TRIES = 5  #: lead-ins drawn before an episode falls back to its fallback start kind
#: how long a master decision lasts: ``fixed`` (1 s, Sect. 4) or ``subgoal`` (1 s, or until the active
#: sub-policy's sub-goal holds, whichever comes first: departure A30)
PERIODS = ("fixed", "subgoal")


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


def sub_policy_frame(policy: Any) -> str:
    """The interface a sub-policy was trained with: ``"bolt"`` for a bolt-frame local policy (A22), whose
    ``trained_env_kwargs`` (set by ``agents.checkpoint.load_policy`` from its checkpoint) say so; else ``"joint"``."""
    return (getattr(policy, "trained_env_kwargs", None) or {}).get("frame", "joint")


def sub_policy_senses_proximity(policy: Any) -> bool:
    """Whether a sub-policy was trained with the proximity features appended to its observation (A32)."""
    return bool((getattr(policy, "trained_env_kwargs", None) or {}).get("proximity", False))


def predict_action(policy: Any, obs: np.ndarray) -> np.ndarray:
    """``policy.predict`` accepting both a bare array and SB3's ``(action, state)`` return."""
    out = policy.predict(obs, deterministic=True)
    return np.asarray(out[0] if isinstance(out, tuple) else out, dtype=float)


@dataclass
class DriveResult:
    """What one decision period of a sub-policy did."""

    full: np.ndarray  #: the full observation after the last step (unchanged by a step that faulted)
    efforts: list[float] = field(default_factory=list)  #: per step: the mean normalised effort of the joints
    trace: list[dict[str, Any]] = field(default_factory=list)  #: per step: time, joint angles, sub-policy
    collision: bool = False
    contacts: list[str] = field(default_factory=list)
    fault: bool = False
    screwed_down: bool = False
    subgoal: bool = False  #: stopped because the sub-policy's sub-goal holds (``stop_at_subgoal``)


class SubPolicyDriver:
    """Drives an episode with frozen sub-policies, each from its own observation subset (eq. 9)."""

    def __init__(self, episode: Episode) -> None:
        self.episode = episode
        self._index = {p: tasks.policy_index(p) for p in tasks.SUBTASKS}
        self._bolt_index = {p: tasks.policy_index(p, tasks.BOLT_FRAME_EXTRA.get(p, ())) for p in tasks.SUBTASKS}
        scale = np.array(episode.params.robot.torque_limits)
        #: torque bounds of each sub-policy (the local ones at half scale, Sect. 2.2.2)
        self.limits = {"global": scale, "approach": scale * LOCAL_ACTION_SCALE, "tighten": scale * LOCAL_ACTION_SCALE}

    def run(self, name: str, policy: Any, full: np.ndarray, rng: np.random.Generator,
            steps: int = MASTER_PERIOD_STEPS, stop_at_subgoal: bool = False) -> DriveResult:
        """Let ``policy`` (sub-policy ``name``) drive up to ``steps`` control steps from the full observation
        ``full``; stop early on a physics fault, a collision or a screwed-down bolt, and with
        ``stop_at_subgoal`` as soon as ``name``'s sub-goal holds (``DriveResult.subgoal``, A30)."""
        ep = self.episode
        th = ep.params.thresholds
        limits = self.limits[name]
        neg_limits = -limits
        frame = sub_policy_frame(policy)
        spins = name == "tighten" and ep.tightening == "spin"
        index = self._bolt_index[name] if frame == "bolt" else self._index[name]
        proximity = sub_policy_senses_proximity(policy)
        out = DriveResult(full)
        for _ in range(steps):
            if frame == "bolt":
                sub_obs = to_bolt_frame(out.full.astype(float), ep.targets().axis_out)[index].astype(np.float32)
            else:
                sub_obs = out.full[index]
            if proximity:
                sub_obs = np.concatenate([sub_obs, proximity_features(ep)])
            action = predict_action(policy, sub_obs)
            if spins and action.size != (4 if frame == "bolt" else 5):
                raise ValueError(f"tighten sub-policy gives {action.size} actions: a master with tightening='spin' "
                                 "needs one that commands the socket's spin (train it with tightening='spin')")
            u, spin = sub_policy_command(ep, action, frame, spins, limits)
            if frame != "bolt":  # np.clip(u, -limits, limits)
                u = np.minimum(np.maximum(u, neg_limits), limits)
            report = ep.step(u, spin)
            out.efforts.append(tasks.mean_normalised_effort(report.effort))
            out.trace.append({"time_s": ep.time, "q": ep.joint_positions(), "policy": name})
            if report.physics_fault:
                out.fault = True
                break
            out.full = ep.full_state(rng)
            if report.collision:
                out.collision, out.contacts = True, report.contacts
                break
            if ep.progress >= 1.0 - 1e-9:
                out.screwed_down = True
                break
            if stop_at_subgoal and tasks.subgoal_reached(name, ep.errors()[1], ep.progress, th):
                out.subgoal = True
                break
        return out


def lead_in(episode: Episode, rng: np.random.Generator, task: str, policy: Any,
            target: int | None = None, heads: list[str] | None = None, period: str = "fixed") -> bool:
    """Reset ``episode`` where the lead sub-policy ``policy`` hands over to ``task`` (see the module doc),
    under the master's ``period`` rule (:data:`PERIODS`: at a decision boundary, or at the sub-goal itself).

    Returns True on a hand-over; False after :data:`LEAD_IN_TRIES` failed lead-ins (the episode is then
    left in the last one's state: the caller resets it to the fallback kind). The episode's clock and
    tool path restart at the hand-over."""
    lead, lead_start, _ = LEADS[task]
    driver = SubPolicyDriver(episode)
    th = episode.params.thresholds
    for _ in range(LEAD_IN_TRIES):
        episode.reset(rng, lead_start, target, heads)
        full = episode.full_state(rng)
        for _ in range(LEAD_IN_DECISIONS):
            out = driver.run(lead, policy, full, rng, stop_at_subgoal=period == "subgoal")
            if out.collision or out.fault:
                break
            full = out.full
            _, e, _ = episode.errors()
            if tasks.subgoal_reached(lead, e, episode.progress, th):
                episode.time, episode.path_length = 0.0, 0.0
                return True
    return False

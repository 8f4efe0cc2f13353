"""Scratch diagnosis (not part of the package) of DDPG on local approach, FD-5 low, seed 0, 1 worker.

    python diagnose_approach.py collision-free CONFIG OUT STEPS [OVERRIDES]
        train *and* evaluate with collisions ignored (no -200, no termination): a plain reach to the head
    python diagnose_approach.py collision-free-axis K CONFIG OUT STEPS [OVERRIDES]
        the same, with the training envs' dense reward of the ``axis`` mode below
    python diagnose_approach.py switch SRC OUT STEPS
        copy the run SRC (a collision-free one), then resume it up to STEPS env steps with the true
        collision rule (the replay buffer restarts empty: configs here keep save_buffer = false)
    python diagnose_approach.py switch-reward P SHIFT SRC OUT STEPS
        as ``switch``, with every approach env's collision rewarded P and its dense reward shifted by SHIFT
        (success and collision *rates* are those of the true task; only the returns differ)
    python diagnose_approach.py coax C CONFIG OUT STEPS [OVERRIDES]
        training envs' dense reward: eq. 14 + C * M_tc (the coaxiality metric of eq. 11)
    python diagnose_approach.py soft C CONFIG OUT STEPS [OVERRIDES]
        training envs: a contact does not end the episode (the arm is kinematic and passes through);
        each step in contact costs C instead (eq. 14 otherwise); evaluation keeps the true -200 and termination
    python diagnose_approach.py penalty P CONFIG OUT STEPS [OVERRIDES]
        training envs: a collision still ends the episode but is rewarded P instead of -200
    python diagnose_approach.py spread F0 RAMP CONFIG OUT STEPS [OVERRIDES]
        training envs: the stand-off start's position and tool-angle spread (1.5 cm, 0.08 rad) times f,
        f rising linearly from F0 to 1 over the first RAMP training env steps (a start-spread curriculum)
    python diagnose_approach.py effort C CONFIG OUT STEPS [OVERRIDES]
        training envs' dense reward: eq. 14 - C * sum_i (u_i / u_lim,i)^2 / 4 (an effort penalty)
    python diagnose_approach.py weights A_A B_A CONFIG OUT STEPS [OVERRIDES]
        training envs' dense reward: A_A * M_tp + B_A * M_ta (other eq. 14 weights)
    python diagnose_approach.py adaptive CONFIG OUT STEPS [OVERRIDES]
        training envs: an adaptive reverse curriculum (Florensa et al. 2017). Each episode starts at a distance
        drawn uniformly from [5 mm, d_max] in front of the head (A20's start_distance); d_max starts at 1 cm, grows
        by 20 % when 60 % of the env's last 20 episodes succeeded and shrinks by 20 % below 20 % (within 1-10 cm).
        The progress of d_max is printed every 50 episodes
    python diagnose_approach.py axis K CONFIG OUT STEPS [OVERRIDES]
        training envs' dense reward: a_a * exp(-(|axial| + K |lateral|) / 0.03) + b_a * M_ta, an
        axis-aware M_tp in which the tip's offset from the bolt axis weighs K times its axial distance
    python diagnose_approach.py axis-scale K S CONFIG OUT STEPS [OVERRIDES]
        the same with the metric scale S (m) instead of eq. 14's 0.03 m: at the 10 cm stand-off exp(-0.10/0.03) = 0.04,
        so M_tp barely pulls; S = 0.1 gives 0.37 there

    python diagnose_approach.py action-scale F CONFIG OUT STEPS [OVERRIDES]
        the approach env's torque bounds at F of the global limits (the paper's and the package's: 0.5),
        in training and evaluation

    python diagnose_approach.py task-space V W CONFIG OUT STEPS [OVERRIDES]
        the approach env's action is a task-space rate in [-1, 1]^3, in training and evaluation: the tip's
        velocity along the bolt axis and across it (times V m/s) and the tool's angular rate (times W rad/s),
        turned into shoulder, elbow and wrist rates by the planar arm's Jacobian (base joint held), then into
        torques u = b * rate (clipped to the half-scale bounds, scaled uniformly)
    python diagnose_approach.py task-space-axis V W K CONFIG OUT STEPS [OVERRIDES]
        the same, with the training envs' dense reward of the ``axis`` mode below
    python diagnose_approach.py task-space-advance V W
        with the task-space action, the fixed policy "advance along the bolt axis" at 1.0, 0.5 and 0.2 of V: success,
        collision and time-limit counts in 40 evaluation episodes
    python diagnose_approach.py rollout AGENT.pt [N]
        N (10) deterministic evaluation episodes of a trained agent under the true collision rule (pass the leading
        flags it was trained with): per episode the outcome, the start and the last 4 steps' tip offset along/across
        the bolt axis (mm) and tool-angle error (rad); then the success and collision counts
    python diagnose_approach.py sway
        how far the target bolt head moves per control step and per episode (zero torque, 20 episodes per difficulty)
    python diagnose_approach.py funnel
        print which tool poses in front of the first evaluation episode's bolt head touch something: X
        (rows: axial distance of the tip; columns: its offset from the bolt axis; per tool-angle error)

Any mode that trains also takes a leading ``--reward-scale F``: the training envs' rewards (all of them:
completion, collision, dense) times F, an exact rescaling of the return that leaves the optimal policy unchanged.
And a leading ``--bolt-frame``: every env observes the tool error to the bolt head, r_t* - r_t (Table 1's M_tp
vector), in the bolt's frame (along the axis, across it) instead of the world's, in training and evaluation.
The same information; the collision funnel's boundary (|across| < 6 mm near the head) becomes a threshold on one
input instead of a product of two. ``--bolt-frame-gain G``: the same, with the across-axis offset and the
signed posture error observed G times larger (after the A14 scaling the funnel's ±6 mm and ±0.075 rad are
±0.2 and ±0.25; with G = 5 they are ±1 and ±1.25). A leading ``--collision-reward P``: as the ``penalty`` mode, and a leading
``--action-scale F`` and ``--task-space V W``: as the ``action-scale`` and ``task-space`` modes, for any mode.
``--smoothness C``: the training envs' reward minus C * sum_i ((a_i - a_prev,i) / a_lim,i)^2 / 4, a penalty on the
action's change from the previous step (against bang-bang limit cycles). ``--caps L``: instead, the actor's loss
(eq. 4) plus L * mean |mu(S') - mu(S)|^2 (CAPS' temporal term, Mysore et al. 2021), by autograd.

OVERRIDES is a Python dict literal merged into the config (e.g. "{'ddpg': {'ou_std': 0.1}}"). In the
reward modes the evaluation envs keep eq. 14. Monkeypatches of sim2d; the trainer is unchanged.
"""
import dataclasses
import math
import shutil
import sys
from ast import literal_eval

import sim2d.envs as envs
from agents.run_config import make_config
from agents.trainer import build_trainer
from sim2d.episode import Episode


def ignore_collisions() -> None:
    step = Episode.step
    Episode.step = lambda self, u: dataclasses.replace(step(self, u), collision=False, contacts=[])


def env_kwarg(name: str, default, apply) -> None:
    """Let LocalApproachEnv take the keyword ``name`` (set on the training envs through train_env_kwargs);
    ``apply(env, value)`` runs after the env's own __init__, with ``default`` where it is not given."""
    init = envs.LocalApproachEnv.__init__

    def _init(self, *a, **k):
        value = k.pop(name, default)
        init(self, *a, **k)
        apply(self, value)

    envs.LocalApproachEnv.__init__ = _init


def training_reward(dense) -> dict:
    """Replace the approach training envs' dense reward r (eq. 14) by ``dense(env, e, m, effort, r)``;
    returns train_env_kwargs."""
    reward = envs.PlanarLineEnv._reward

    def _reward(self, e, m, effort):
        r, success = reward(self, e, m, effort)
        if self.task == "approach" and not success and getattr(self, "_train_reward", False):
            r = dense(self, e, m, effort, r)
        return r, success

    envs.PlanarLineEnv._reward = _reward
    env_kwarg("train_reward", False, lambda env, v: setattr(env, "_train_reward", v))
    return {"train_reward": True}


def soft_contacts(c: float) -> dict:
    """Training envs: contacts cost ``c`` per step and do not terminate; returns train_env_kwargs."""
    step = envs.PlanarLineEnv.step
    episode_step = Episode.step

    def _episode_step(self, u):
        report = episode_step(self, u)
        self.soft_contact = report.collision
        if report.collision and getattr(self, "soft", False):
            report = dataclasses.replace(report, collision=False, contacts=[])
        return report

    def _step(self, action):
        obs, r, term, trunc, info = step(self, action)
        if getattr(self.episode, "soft", False) and self.episode.soft_contact:
            r -= c
        return obs, r, term, trunc, info

    Episode.step, envs.PlanarLineEnv.step = _episode_step, _step
    env_kwarg("soft", False, lambda env, v: setattr(env.episode, "soft", v))
    return {"soft": True}


def collision_reward(p: float) -> dict:
    """Training envs: a collision is rewarded ``p`` (still terminal); returns train_env_kwargs."""
    def apply(env, value):
        if value is not None:
            params = env.episode.params
            env.episode.params = dataclasses.replace(params, rewards=dataclasses.replace(params.rewards, collision=value))

    env_kwarg("collision_reward", None, apply)
    return {"collision_reward": p}


class _ScaledNormal:
    """A numpy Generator whose ``normal`` draws have their scale multiplied by ``factor``."""

    def __init__(self, rng, factor: float) -> None:
        self._rng, self._factor = rng, factor

    def normal(self, loc=0.0, scale=1.0, size=None):
        return self._rng.normal(loc, scale * self._factor, size)

    def __getattr__(self, name):
        return getattr(self._rng, name)


def start_spread(f0: float, ramp: int) -> dict:
    """Training envs: the stand-off start spread scaled by a factor rising from f0 to 1; returns train_env_kwargs."""
    sample, step = Episode._sample_start, Episode.step
    steps = [0]

    def _sample(self, rng, start, state, standoff=None):
        if getattr(self, "spread_curriculum", False):
            rng = _ScaledNormal(rng, f0 + (1.0 - f0) * min(1.0, steps[0] / ramp))
        return sample(self, rng, start, state, standoff)

    def _step(self, u):
        if getattr(self, "spread_curriculum", False):
            steps[0] += 1
        return step(self, u)

    Episode._sample_start, Episode.step = _sample, _step
    env_kwarg("spread_curriculum", False, lambda env, v: setattr(env.episode, "spread_curriculum", v))
    return {"spread_curriculum": True}


def task_space_actions(v_max: float, w_max: float) -> None:
    """Give LocalApproachEnv a 3-D task-space action (see the module doc); train and evaluation envs alike.
    The same resolved-rate layer as the package's ``frame="bolt"`` (:func:`sim2d.bolt_frame.tool_twist_torques`)."""
    import gymnasium as gym
    import numpy as np

    from sim2d.bolt_frame import episode_twist_torques

    init, step = envs.LocalApproachEnv.__init__, envs.LocalApproachEnv.step

    def _init(self, *a, **k):
        init(self, *a, **k)
        self.torque_bounds = self.action_space.high.astype(float)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _step(self, action):
        return step(self, episode_twist_torques(self.episode, action, self.torque_bounds, v_max, w_max))

    envs.LocalApproachEnv.__init__, envs.LocalApproachEnv.step = _init, _step


def adaptive_starts() -> dict:
    """Training envs: start distances from an adaptive reverse curriculum (see the module doc)."""
    import collections

    reset, step = envs.LocalApproachEnv.reset, envs.LocalApproachEnv.step

    def apply(env, value):
        env.adaptive, env.d_max, env.outcomes, env.episodes = value, 0.01, collections.deque(maxlen=20), 0

    def _reset(self, *, seed=None, options=None):
        if self.adaptive:
            self.start_distance = (0.005, self.d_max)
        return reset(self, seed=seed, options=options)

    def _step(self, action):
        out = step(self, action)
        if self.adaptive and (out[2] or out[3]):
            self.outcomes.append(bool(out[4]["success"]))
            self.episodes += 1
            if len(self.outcomes) == self.outcomes.maxlen:
                rate = sum(self.outcomes) / len(self.outcomes)
                if rate >= 0.6 or rate <= 0.2:
                    self.d_max = min(0.10, max(0.01, self.d_max * (1.2 if rate >= 0.6 else 1 / 1.2)))
                    self.outcomes.clear()
            if self.episodes % 50 == 0:
                print(f"episode {self.episodes}: d_max {self.d_max:.3f} m", flush=True)
        return out

    envs.LocalApproachEnv.reset, envs.LocalApproachEnv.step = _reset, _step
    env_kwarg("adaptive", False, apply)
    return {"adaptive": True}


def along_across(v, axis) -> tuple[float, float]:
    """The head -> tip vector ``v`` in the bolt's frame: (along the outward axis, across it, signed)."""
    return float(v @ axis), float(v[0] * axis[1] - v[1] * axis[0])


def outcome_of(info: dict) -> str:
    return "success" if info["success"] else "collision" if info["collision"] else "time limit"


def axis_aware(k: float, scale: float | None = None):
    def dense(env, e, m, effort, r):
        axial, lateral = along_across(-e.e_tp_head, env.episode.world.damper_now(env.episode.world.target).axis_out)
        lateral = abs(lateral)
        w, th = env.episode.params.rewards, env.episode.params.thresholds
        return w.a_a * math.exp(-(abs(axial) + k * lateral) / (scale or th.metric_scale_tp_local)) + w.b_a * m.m_ta
    return dense


def coaxiality(c: float):
    return lambda env, e, m, effort, r: r + c * m.m_tc


def effort_penalty(c: float):
    return lambda env, e, m, effort, r: r - c * effort / 4.0


def weights(a_a: float, b_a: float):
    return lambda env, e, m, effort, r: a_a * m.m_tp_local + b_a * m.m_ta


def scaled_rewards(f: float) -> dict:
    """Training envs: every reward times ``f``; returns train_env_kwargs."""
    step = envs.LocalApproachEnv.step

    def _step(self, action):
        obs, r, term, trunc, info = step(self, action)
        return obs, r * self.reward_scale, term, trunc, info

    envs.LocalApproachEnv.step = _step
    env_kwarg("reward_scale", 1.0, lambda env, v: setattr(env, "reward_scale", v))
    return {"reward_scale": f}


LEADING_TRAIN_ENV_KWARGS: dict = {}


def temporal_smoothness(lam: float) -> None:
    """The DDPG actor loss of eq. 4 plus lam * mean |mu(S') - mu(S)|^2 in normalised action units (the temporal
    term of CAPS, Mysore et al. 2021), S' the next state of the same sampled transition; gradients by autograd,
    then the package's per-parameter clipping and Adam step. Replaces the hand-written actor step."""
    import torch

    from agents.ddpg import DDPG, _f32
    from agents.fused import linear_stack

    update, actor_update = DDPG.update, DDPG._actor_update

    def _update(self, batch):
        self._next_obs = _f32(batch.next_obs)
        return update(self, batch)

    def _actor_update(self, obs, critic_in, step):
        if not step:
            return actor_update(self, obs, critic_in, step)
        with torch.enable_grad():
            with torch.no_grad():
                state = linear_stack(self._critic_state, critic_in)
            mu = self._actor_forward(self.actor, self._actor_layers, obs)
            mu_next = self._actor_forward(self.actor, self._actor_layers, self._next_obs)
            q_mean = self._critic_head(self.critic, state, mu).mean()
            scale = self.actor.action_scale
            smooth = torch.mean(torch.sum(((mu_next - mu) / scale) ** 2, dim=1))
            self._actor_step(-q_mean + lam * smooth)
        return q_mean.detach()

    DDPG.update, DDPG._actor_update = _update, _actor_update


def smoothness_penalty(c: float) -> dict:
    """Training envs: reward minus c * sum_i ((a_i - a_prev_i) / a_lim,i)^2 / 4, a penalty on the change of the
    action from the previous step (zero before the first); returns train_env_kwargs. The previous action is
    in the observation (the arm is rate-controlled: V_j = u / b)."""
    import numpy as np

    reset, step = envs.LocalApproachEnv.reset, envs.LocalApproachEnv.step

    def _reset(self, *, seed=None, options=None):
        self.previous_action = None
        return reset(self, seed=seed, options=options)

    def _step(self, action):
        obs, r, term, trunc, info = step(self, action)
        if self.smoothness:
            a = np.clip(np.asarray(action, dtype=float), self.action_space.low, self.action_space.high) / self.action_space.high
            prev = np.zeros_like(a) if self.previous_action is None else self.previous_action
            r -= self.smoothness * float(np.sum((a - prev) ** 2)) / 4.0
            self.previous_action = a
        return obs, r, term, trunc, info

    envs.LocalApproachEnv.reset, envs.LocalApproachEnv.step = _reset, _step
    env_kwarg("smoothness", 0.0, lambda env, v: setattr(env, "smoothness", v))
    return {"smoothness": c}


def bolt_frame_observations(gain: float = 1.0) -> None:
    """Observe r_t* - r_t (elements 1-2 of the M_tp_a indicator) in the bolt frame (see the module doc), the
    across-axis offset and the signed posture error (element 1 of M_ta) times ``gain``: the package's
    :func:`sim2d.bolt_frame.to_bolt_frame` (the same floating-point operations as this script's first version),
    applied to every full state vector."""
    from sim2d.bolt_frame import to_bolt_frame

    full_state_vector = Episode._full_state_vector

    def _vector(self, rng):
        return to_bolt_frame(full_state_vector(self, rng), self._evaluate()[0].axis_out, gain)

    Episode._full_state_vector = _vector


def train(config: str, out: str, steps: int, overrides: str | None, train_env_kwargs: dict | None = None) -> None:
    extra = literal_eval(overrides) if overrides else {}
    tek = {**LEADING_TRAIN_ENV_KWARGS, **(train_env_kwargs or {}), **extra.pop("train_env_kwargs", {})}
    cfg = make_config(config, {"steps": steps, "seed": 0, **extra, **({"train_env_kwargs": tek} if tek else {})})
    print(build_trainer(cfg, out, quiet=True).run().get("final_eval"))


def sway() -> None:
    import numpy as np

    import sim2d

    for difficulty in ("low", "high"):
        env = sim2d.make_env("approach", difficulty=difficulty)
        per_step, per_episode = [], []
        for i in range(20):
            env.reset(seed=10**6 + i)
            ep = env.unwrapped.episode
            heads = []
            for _ in range(100):
                heads.append(ep.world.damper_now(ep.world.target).bolt_head.copy())
                _, _, term, trunc, _ = env.step(np.zeros(4))
                if term or trunc:
                    break
            h = np.array(heads)
            per_step += np.linalg.norm(np.diff(h, axis=0), axis=1).tolist()
            per_episode.append(float(np.ptp(h, axis=0).max()))
        s = 1000 * np.array(per_step)
        print(f"{difficulty}: head motion per 0.1 s step (mm): median {np.median(s):.2f}, p95 {np.percentile(s, 95):.2f}, "
              f"max {s.max():.2f}; peak to peak per episode (mm): median {1000 * np.median(per_episode):.1f}, "
              f"max {1000 * max(per_episode):.1f}")


def rollout(agent_path: str, n: int = 10) -> None:
    import sim2d
    from agents.checkpoint import load_agent

    agent = load_agent(agent_path)[0]
    env = sim2d.make_env("approach")
    outcomes = []
    for i in range(n):
        obs, _ = env.reset(seed=10**6 + i)
        ep, rows = env.unwrapped.episode, []
        while True:
            t, e, _ = ep.errors()
            along, across = along_across(-e.e_tp_head, t.axis_out)
            rows.append((1000 * along, 1000 * across, float(e.e_ta)))
            obs, _, term, trunc, info = env.step(agent.predict(obs, deterministic=True))
            if term or trunc:
                break
        outcome = outcome_of(info)
        outcomes.append(outcome)
        last = "  ".join("%+.0f/%+.0f/%+.2f" % row for row in rows[-4:])
        print(f"episode {i}: {outcome} after {len(rows)} steps; start {rows[0][0]:+.0f}/{rows[0][1]:+.0f} mm; last 4: {last}")
    print(f"{outcomes.count('success')} successes, {outcomes.count('collision')} collisions in {n} episodes")


def task_space_advance() -> None:
    import numpy as np

    import sim2d

    env = sim2d.make_env("approach")
    for speed in (1.0, 0.5, 0.2):
        outcomes = []
        for i in range(40):
            env.reset(seed=10**6 + i)
            while True:
                _, _, term, trunc, info = env.step(np.array([speed, 0.0, 0.0]))
                if term or trunc:
                    outcomes.append(outcome_of(info))
                    break
        print(f"advance at {speed} of V: {outcomes.count('success')} successes, {outcomes.count('collision')} collisions, "
              f"{outcomes.count('time limit')} time limits in 40 episodes")


def funnel() -> None:
    import numpy as np

    import sim2d
    from sim2d import geometry

    env = sim2d.make_env("approach")
    env.reset(seed=10**6)
    ep = env.unwrapped.episode
    world, state, robot, th = ep.world, ep.state, ep.params.robot, ep.params.thresholds
    damper = world.damper_now(world.target)
    axis = damper.axis_out
    normal = np.array([-axis[1], axis[0]])
    angle = math.atan2(-axis[1], -axis[0])
    scene = world.scene_geometry(state, 0.0)
    offsets = (-0.012, -0.008, -0.006, -0.004, -0.002, 0.0, 0.002, 0.004, 0.006, 0.008, 0.012)
    print("lateral offsets (mm):", " ".join(f"{1000 * y:+.0f}" for y in offsets))
    for angle_error in (0.0, 0.04, 0.08):
        print(f"tool-angle error {angle_error} rad")
        for s_ax in (0.03, 0.02, 0.015, 0.01, 0.005, 0.0):
            row = ""
            for y in offsets:
                sols = geometry.inverse_kinematics(damper.bolt_head + s_ax * axis + y * normal, angle + angle_error,
                                                   state.platform, robot, float(state.q[0]))
                if not sols:
                    row += "?"
                    continue
                q = min(sols, key=lambda z: float(np.abs(z - state.q).sum()))
                points, tool_left, tool_angle = geometry.arm_chain(q, state.platform, robot)
                row += "X" if geometry.chain_collides(points, tool_left, tool_angle, scene, robot, margin=0.0,
                                                      coax_tol=th.engage_coax_tol,
                                                      ang_tol=th.engage_ang_tol) else "."
            print(f"  tip {100 * s_ax:4.1f} cm in front: {row}")


def apply_leading_flags(argv: list[str]) -> list[str]:
    """Apply the leading ``--bolt-frame``, ``--bolt-frame-gain G``, ``--task-space V W``, ``--action-scale F``, ``--smoothness C``, ``--caps L``, ``--collision-reward P`` and ``--reward-scale F``
    (any order, see the module doc); returns the rest of argv."""
    while argv and argv[0].startswith("--"):
        flag = argv.pop(0)
        if flag == "--bolt-frame":
            bolt_frame_observations()
        elif flag == "--bolt-frame-gain":
            bolt_frame_observations(float(argv.pop(0)))
        elif flag == "--task-space":
            task_space_actions(float(argv.pop(0)), float(argv.pop(0)))
        elif flag == "--action-scale":
            envs.LocalApproachEnv.action_scale = float(argv.pop(0))
        elif flag == "--caps":
            temporal_smoothness(float(argv.pop(0)))
        elif flag == "--smoothness":
            LEADING_TRAIN_ENV_KWARGS.update(smoothness_penalty(float(argv.pop(0))))
        elif flag == "--collision-reward":
            LEADING_TRAIN_ENV_KWARGS.update(collision_reward(float(argv.pop(0))))
        elif flag == "--reward-scale":
            LEADING_TRAIN_ENV_KWARGS.update(scaled_rewards(float(argv.pop(0))))
        else:
            raise SystemExit(f"flag {flag!r}: allowed --bolt-frame, --bolt-frame-gain G, --task-space V W, --action-scale F, --smoothness C, --caps L, --collision-reward P, --reward-scale F")
    return argv


sys.argv[1:] = apply_leading_flags(sys.argv[1:])
mode, args = sys.argv[1], sys.argv[2:]
if mode == "collision-free":
    ignore_collisions()
    train(args[0], args[1], int(args[2]), args[3] if len(args) > 3 else None)
elif mode == "collision-free-axis":
    ignore_collisions()
    train(args[1], args[2], int(args[3]), args[4] if len(args) > 4 else None, training_reward(axis_aware(float(args[0]))))
elif mode == "switch":
    src, out, steps = args[0], args[1], int(args[2])
    shutil.copytree(src, out)
    cfg = make_config(f"{out}/config.toml", {"steps": steps})
    print(build_trainer(cfg, out, resume=True, quiet=True).run().get("final_eval"))
elif mode == "switch-reward":
    p, shift = float(args[0]), float(args[1])
    reward, init = envs.PlanarLineEnv._reward, envs.LocalApproachEnv.__init__

    def _shifted(self, e, m, effort):
        r, success = reward(self, e, m, effort)
        return (r if success else r + shift), success

    def _init_p(self, *a, **k):
        init(self, *a, **k)
        params = self.episode.params
        self.episode.params = dataclasses.replace(params, rewards=dataclasses.replace(params.rewards, collision=p))

    envs.PlanarLineEnv._reward, envs.LocalApproachEnv.__init__ = _shifted, _init_p
    src, out, steps = args[2], args[3], int(args[4])
    shutil.copytree(src, out)
    cfg = make_config(f"{out}/config.toml", {"steps": steps})
    print(build_trainer(cfg, out, resume=True, quiet=True).run().get("final_eval"))
elif mode in ("coax", "axis", "effort"):
    dense = {"coax": coaxiality, "axis": axis_aware, "effort": effort_penalty}[mode](float(args[0]))
    train(args[1], args[2], int(args[3]), args[4] if len(args) > 4 else None, training_reward(dense))
elif mode == "axis-scale":
    dense = axis_aware(float(args[0]), float(args[1]))
    train(args[2], args[3], int(args[4]), args[5] if len(args) > 5 else None, training_reward(dense))
elif mode == "weights":
    dense = weights(float(args[0]), float(args[1]))
    train(args[2], args[3], int(args[4]), args[5] if len(args) > 5 else None, training_reward(dense))
elif mode == "task-space":
    task_space_actions(float(args[0]), float(args[1]))
    train(args[2], args[3], int(args[4]), args[5] if len(args) > 5 else None)
elif mode == "task-space-axis":
    task_space_actions(float(args[0]), float(args[1]))
    train(args[3], args[4], int(args[5]), args[6] if len(args) > 6 else None, training_reward(axis_aware(float(args[2]))))
elif mode == "funnel":
    funnel()
elif mode == "sway":
    sway()
elif mode == "task-space-advance":
    task_space_actions(float(args[0]), float(args[1]))
    task_space_advance()
elif mode == "rollout":
    rollout(args[0], int(args[1]) if len(args) > 1 else 10)
elif mode == "action-scale":
    envs.LocalApproachEnv.action_scale = float(args[0])
    train(args[1], args[2], int(args[3]), args[4] if len(args) > 4 else None)
elif mode == "penalty":
    train(args[1], args[2], int(args[3]), args[4] if len(args) > 4 else None, collision_reward(float(args[0])))
elif mode == "spread":
    train(args[2], args[3], int(args[4]), args[5] if len(args) > 5 else None,
          start_spread(float(args[0]), int(args[1])))
elif mode == "adaptive":
    train(args[0], args[1], int(args[2]), args[3] if len(args) > 3 else None, adaptive_starts())
elif mode == "soft":
    train(args[1], args[2], int(args[3]), args[4] if len(args) > 4 else None, soft_contacts(float(args[0])))
else:
    raise SystemExit(f"mode {mode!r}: allowed adaptive, collision-free, collision-free-axis, switch, switch-reward, coax, effort, weights, axis, axis-scale, soft, penalty, spread, action-scale, task-space, task-space-axis, task-space-advance, rollout, funnel, sway")

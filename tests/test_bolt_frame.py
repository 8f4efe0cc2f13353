"""The local approach in the bolt's frame (departure A22) and the adaptive start curriculum (A23)."""
import math

import numpy as np
import pytest

import sim2d
from sim2d.bolt_frame import BOLT_FRAME_GAIN, TOOL_SPEED, TOOL_TURN_RATE, to_bolt_frame, tool_twist_torques
from sim2d.curriculum import AdaptiveStartDistance
from sim2d.params import RobotParams
from sim2d.tasks import INDICATOR_SLICES, policy_index


def test_bolt_frame_rotates_the_tool_error_and_amplifies_the_funnel_inputs():
    x = np.zeros(40)
    i, j = INDICATOR_SLICES["M_tp_a"].start + 1, INDICATOR_SLICES["M_ta"].start + 1
    x[i:i + 2] = (0.03, 0.04)  # head - tip, world frame
    x[j] = 0.02
    axis = np.array([0.6, 0.8])  # unit outward bolt axis; across = (-0.8, 0.6)
    out = to_bolt_frame(x.copy(), axis)
    assert out[i] == pytest.approx(0.03 * 0.6 + 0.04 * 0.8)  # along: 0.05 (the tip is 5 cm out, on the axis)
    assert out[i + 1] == pytest.approx(BOLT_FRAME_GAIN * (0.03 * 0.8 - 0.04 * 0.6))  # across: 0 here
    assert out[j] == pytest.approx(BOLT_FRAME_GAIN * 0.02)
    off = x.copy()
    off[i:i + 2] = (-0.8 * 0.01, 0.6 * 0.01)  # 1 cm across, on the other side
    assert to_bolt_frame(off, axis)[i + 1] == pytest.approx(-BOLT_FRAME_GAIN * 0.01)
    others = np.delete(np.arange(40), [i, i + 1, j])
    assert np.array_equal(out[others], x[others])


def _tip_twist(q, platform_angle, rates, robot):
    """Numerical tip velocity and tool turn rate of the planar chain for joint rates ``rates``."""
    def tip(qq):
        theta = platform_angle + np.cumsum(qq)
        return np.array([np.sum(np.array(robot.link_lengths) * np.cos(theta)),
                         np.sum(np.array(robot.link_lengths) * np.sin(theta))])
    h = 1e-6
    v = (tip(q + h * rates) - tip(q - h * rates)) / (2 * h)
    return np.array([*v, np.sum(rates)])


def test_tool_twist_is_resolved_into_the_commanded_tip_velocity():
    robot = RobotParams()
    q = np.array([0.3, -0.7, 1.1, 0.4])
    axis = np.array([math.cos(0.4), math.sin(0.4)])
    bounds = np.array(robot.torque_limits) * 10.0  # loose: no scaling
    action = np.array([0.5, -0.3, 0.2])
    u = tool_twist_torques(action, q, 0.05, axis, robot, bounds)
    rates = u / np.array(robot.joint_damping)
    assert rates[0] == 0.0  # base joint held
    across = np.array([-axis[1], axis[0]])
    want = [*(TOOL_SPEED * (-0.5 * axis - 0.3 * across)), TOOL_TURN_RATE * 0.2]
    np.testing.assert_allclose(_tip_twist(q, 0.05, rates, robot), want, atol=1e-6)


def test_tool_twist_is_scaled_down_together_at_the_torque_limits():
    robot = RobotParams()
    q = np.array([0.3, -0.7, 1.1, 0.4])
    axis = np.array([1.0, 0.0])
    loose = tool_twist_torques(np.array([1.0, 1.0, 1.0]), q, 0.0, axis, robot, np.full(4, 1e9))
    bounds = np.abs(loose) / 2 + 1e-9
    bounds[0] = 1.0
    tight = tool_twist_torques(np.array([1.0, 1.0, 1.0]), q, 0.0, axis, robot, bounds)
    assert np.all(np.abs(tight) <= bounds + 1e-12)
    np.testing.assert_allclose(tight * 2, loose, rtol=1e-6)  # same direction, half the size
    nan = tool_twist_torques(np.array([np.nan, 5.0, -5.0]), q, 0.0, axis, robot, np.full(4, 1e9))
    np.testing.assert_allclose(nan, tool_twist_torques(np.array([0.0, 1.0, -1.0]), q, 0.0, axis, robot,
                                                       np.full(4, 1e9)))


def test_bolt_frame_env_sees_the_same_state_in_the_bolts_frame():
    world, bolt = sim2d.make_env("approach"), sim2d.make_env("approach", frame="bolt")
    assert bolt.action_space.shape == (3,) and world.action_space.shape == (4,)
    ow, _ = world.reset(seed=3)
    ob, _ = bolt.reset(seed=3)
    idx = list(policy_index("approach"))
    i = idx.index(INDICATOR_SLICES["M_tp_a"].start + 1)
    j = idx.index(INDICATOR_SLICES["M_ta"].start + 1)
    axis = bolt.unwrapped.episode.targets().axis_out
    np.testing.assert_allclose(ob[i], ow[i] * axis[0] + ow[i + 1] * axis[1], atol=1e-6)
    np.testing.assert_allclose(ob[i + 1], BOLT_FRAME_GAIN * (ow[i] * axis[1] - ow[i + 1] * axis[0]), atol=1e-6)
    np.testing.assert_allclose(ob[j], BOLT_FRAME_GAIN * ow[j], atol=1e-6)
    same = [k for k in range(len(idx)) if k not in (i, i + 1, j)]
    np.testing.assert_array_equal(ob[same], ow[same])
    with pytest.raises(ValueError, match="frame 'task'"):
        sim2d.make_env("approach", frame="task")


def test_advancing_along_the_axis_in_the_bolt_frame_closes_on_the_head():
    env = sim2d.make_env("approach", frame="bolt")
    env.reset(seed=0, options={"standoff": 0.05})
    before = env.unwrapped.episode.errors()[1].eps_tp_head
    for _ in range(3):
        env.step(np.array([0.5, 0.0, 0.0], np.float32))
    after = env.unwrapped.episode.errors()[1].eps_tp_head
    assert after < before - 0.01, (before, after)  # ~0.005 m per step towards the head


def test_adaptive_start_distance_grows_shrinks_and_stays_within_bounds():
    c = AdaptiveStartDistance()
    assert c.d_max == c.d_start == 0.01
    for _ in range(19):
        c.record(True)
    assert c.d_max == 0.01  # the window is not full yet
    c.record(True)
    assert c.d_max == pytest.approx(0.012)
    for _ in range(20):
        c.record(False)
    assert c.d_max == pytest.approx(0.01)  # shrinks, not below d_start
    for _ in range(20):
        c.record(False)
    assert c.d_max == pytest.approx(0.01)
    for _ in range(400):
        c.record(True)
    assert c.d_max == c.d_cap == 0.10
    for _ in range(20):  # 40 % success: inside the band, no change
        for s in (True, False, False, True, False):
            c.record(s)
    assert c.d_max == 0.10
    rng = np.random.default_rng(0)
    assert all(c.lo <= c.draw(rng) <= c.d_max for _ in range(100))


def test_adaptive_env_counts_time_limits_as_failures_and_reports_the_start():
    env = sim2d.make_env("approach", start_distance="adaptive")
    curriculum = env.unwrapped.curriculum
    expected = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        assert 0.005 <= info["start_distance"] <= 0.01
        for _ in range(2):  # two zero-torque steps, then abandoned: a termination counts as it ended
            _, _, terminated, _, info = env.step(np.zeros(4, np.float32))
            if terminated:
                expected.append(info["success"])
                break
        else:
            expected.append(False)
    env.reset(seed=9)
    assert list(curriculum.outcomes) == expected and False in expected
    assert sim2d.make_env("approach").unwrapped.curriculum is None
    _, info = sim2d.make_env("approach").reset(seed=0)
    assert info["start_distance"] == 0.10


class _Advance:
    """A bolt-frame approach policy that always advances along the axis (and records what it saw)."""

    trained_env_kwargs = {"frame": "bolt"}

    def __init__(self):
        self.seen = []

    def predict(self, obs, deterministic=True):
        self.seen.append(np.asarray(obs))
        return np.array([0.5, 0.0, 0.0], np.float32)


def test_master_env_runs_a_bolt_frame_approach_policy_through_the_resolved_rate_layer():
    from sim2d.envs import sub_policy_frame

    policy = _Advance()
    zero = type("Zero", (), {"predict": lambda self, obs, deterministic=True: np.zeros(4)})()
    assert sub_policy_frame(policy) == "bolt" and sub_policy_frame(zero) == "joint"
    env = sim2d.make_env("master", sub_policies={"global": zero, "approach": policy, "tighten": zero})
    full, _ = env.reset(seed=0)
    ep = env.unwrapped.episode
    axis = ep.targets().axis_out
    q0 = ep.state.q.copy()
    info = env.step(0)[4]  # one decision of the approach policy: up to 10 control steps
    assert len(policy.seen) == len(info["trace"]) >= 1 and policy.seen[0].shape == (31,)
    idx = list(policy_index("approach"))
    i = idx.index(INDICATOR_SLICES["M_tp_a"].start + 1)
    world = full[INDICATOR_SLICES["M_tp_a"].start + 1:INDICATOR_SLICES["M_tp_a"].start + 3]
    assert policy.seen[0][i] == pytest.approx(world[0] * axis[0] + world[1] * axis[1], abs=1e-6)
    q1 = np.array(info["trace"][0]["q"])
    assert q1[0] == pytest.approx(q0[0]) and not np.allclose(q1[1:], q0[1:])  # base held, the others move


def test_load_policy_carries_the_checkpoints_env_kwargs(tmp_path):
    from agents.checkpoint import load_policy, save_agent
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    env = sim2d.make_env("approach", frame="bolt")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed=0)
    save_agent(tmp_path / "a.pt", agent, policy="approach", env_id="plmr/LocalApproach-v0",
               env_kwargs={"frame": "bolt"}, config=agent.config)
    assert load_policy(tmp_path / "a.pt").trained_env_kwargs == {"frame": "bolt"}
    factory = {"policy": "approach", "damper": "FD-5", "difficulty": "low", "env_id": None,
               "env_kwargs": {"frame": "bolt"}, "sub_policies": {}}  # what agents.trainer stores
    save_agent(tmp_path / "b.pt", agent, policy="approach", env_id="plmr/LocalApproach-v0",
               env_kwargs=factory, config=agent.config)
    assert load_policy(tmp_path / "b.pt").trained_env_kwargs == {"frame": "bolt"}


def test_target_policy_acts_with_the_target_actor():
    """TargetActorPolicy (A25) is mu'(S): it follows the target actor, not the online one."""
    import torch

    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    env = sim2d.make_env("approach", frame="bolt")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed=0)
    obs, _ = env.reset(seed=0)
    with torch.no_grad():
        for p in agent.actor.body[-1].parameters():
            p.add_(0.5)  # the online actor moves, the target does not (yet)
    policy = agent.target_policy()
    assert not np.allclose(agent.predict(obs), policy.predict(obs))
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    np.testing.assert_array_equal(agent.predict(obs), policy.predict(obs))

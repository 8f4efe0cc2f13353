"""The compiled step (sim2d.kernel) gives the Python step's numbers, bit for bit (issue #17 item 2).

Speed is measured by ``plmr bench env``; these tests only check that the fast paths change nothing.
"""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

import sim2d
from sim2d import kernel

CASES = [  # (policy, env keyword arguments), wind on and off, both dampers, every start kind
    ("global", {"damper": "FD-5", "difficulty": "high", "wind": 5.4}),
    ("approach", {"damper": "FDZ-5F", "difficulty": "high", "frame": "bolt", "tightening": "spin",
                  "start": "handover"}),
    ("approach", {"damper": "FD-5", "difficulty": "low"}),
    ("tighten", {"damper": "FDZ-5F", "difficulty": "low", "frame": "bolt", "tightening": "spin", "start": "seated"}),
    ("tighten", {"damper": "FD-5", "difficulty": "high", "wind": 0.0}),
    ("single", {"damper": "FD-5", "difficulty": "high", "wind": 5.4}),
]


def _rollout(policy: str, kwargs: dict, mode: str, steps: int = 150, seed: int = 11) -> str:
    env = sim2d.make_env(policy, **kwargs)
    env.action_space.seed(seed)
    h = hashlib.sha256()

    def record(obs, info):
        w = env.unwrapped.episode.world
        if mode == "split" and w._rig.kernel is not None:
            w._rig.kernel.whole_steps = False  # the relative wind in Python between the two C halves
        h.update(np.asarray(obs, np.float32).tobytes())
        bodies = (w.platform, *w.conductors, *w.links)
        h.update(repr([(tuple(b.position), b.angle, tuple(b.velocity), b.angular_velocity) for b in bodies]).encode())
        h.update(repr((info["progress"], info["tool_path_length"], info["contacts"])).encode())

    obs, info = env.reset(seed=seed)
    record(obs, info)
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        h.update(np.float64(reward).tobytes() + bytes([term, trunc]))
        record(obs, info)
        if term or trunc:
            obs, info = env.reset()
            record(obs, info)
    env.close()
    return h.hexdigest()


needs_kernel = pytest.mark.skipif(kernel.load() is None, reason="no C compiler: the Python step only")


@needs_kernel
@pytest.mark.parametrize("policy,kwargs", CASES, ids=[f"{p}-{i}" for i, (p, _) in enumerate(CASES)])
def test_compiled_step_matches_the_python_step_bit_for_bit(policy, kwargs, monkeypatch):
    fast = _rollout(policy, kwargs, "c")
    split = _rollout(policy, kwargs, "split")
    monkeypatch.setenv("PLMR_PURE_PYTHON", "1")
    assert kernel.load() is None
    slow = _rollout(policy, kwargs, "python")
    assert fast == slow
    assert split == slow


@needs_kernel
def test_settle_in_one_call_matches_step_by_step(monkeypatch):
    """A settle's ten steps run in one C call with the wind drawn at once: the same state as ten steps."""
    def settled(one_call: bool):
        env = sim2d.make_env("approach", damper="FD-5", difficulty="high", wind=5.4)
        env.reset(seed=3)
        w = env.unwrapped.episode.world
        if not one_call:
            w._rig.kernel.whole_steps = False  # settle then steps one by one
        w.set_q(w.q + 0.01)
        w.settle()
        return w._snapshot()[:6], w.wind.state(), env.unwrapped.np_random.random()

    assert settled(True) == settled(False)


@needs_kernel
def test_the_relative_wind_angle_is_libm_s_in_every_path():
    """The compiled step's atan2 / hypot are libm's, as ``math.atan2`` and numpy's hypot in the Python step, on
    relative winds of every scale, signed zeros included (numpy's own SIMD arctan2 may differ in the last bit)."""
    import math

    k = kernel.load()
    rng = np.random.default_rng(20261217)
    n = 6000
    scale = 10.0 ** rng.uniform(-8, 2, n)
    x, y = rng.standard_normal(n) * scale, rng.standard_normal(n) * scale
    x[:8], y[:8] = [0.0, -0.0, 1.0, -1.0, 0.0, 3.0, -2.0, 1e-300], [0.0, 0.0, 0.0, -0.0, -1.0, 4.0, 1e-300, -2.0]
    a, h = np.empty(n), np.empty(n)
    ptr = lambda v: k.ffi.from_buffer("double[]", v)  # noqa: E731
    k.lib.plmr_relwind_test(ptr(x), ptr(y), ptr(a), ptr(h), n)
    bits = lambda v: np.asarray(v, np.float64).view(np.int64)  # noqa: E731 (signed zeros count)
    assert np.array_equal(bits(a), bits(list(map(math.atan2, y.tolist(), x.tolist()))))
    assert np.array_equal(bits(h), bits(np.hypot(x, y)))


@needs_kernel
@pytest.mark.parametrize("policy", ["global", "tighten"])
def test_compiled_collision_check_agrees_with_geometry(policy):
    """The start sampler's and the scripted controller's compiled collision checks decide as geometry._collisions,
    hits and misses alike."""
    from sim2d import geometry

    env = sim2d.make_env(policy, damper="FDZ-5F", difficulty="high", wind=5.4)
    rng = np.random.default_rng(0)
    outcomes = set()
    for seed in range(4):
        env.reset(seed=seed)
        ep = env.unwrapped.episode
        robot, th = ep.params.robot, ep.params.thresholds
        scene = ep.scene()
        for _ in range(300):
            q = ep.state.q + rng.normal(0.0, 0.6, 4)
            points, tool_left, tool_angle = geometry.arm_chain(q, ep.state.platform, robot)
            for margin in (0.0, 0.01):
                expected = geometry.chain_collides(points, tool_left, tool_angle, scene, robot, margin=margin,
                                                   coax_tol=th.engage_coax_tol, ang_tol=th.engage_ang_tol)
                (bx, by), (sx, sy), (ex, ey), (wx, wy), (tx, ty) = points
                lx, ly = tool_left
                r = robot.link_radius
                caps = {"base_link": (bx, by, sx, sy, r), "upper_arm": (sx, sy, ex, ey, r),
                        "forearm": (ex, ey, wx, wy, r), "wrist_link": (wx, wy, lx, ly, r),
                        "tool": (lx, ly, tx, ty, robot.tool_radius)}
                assert ep._collides(caps, tool_angle, scene, margin) == expected
                # the scripted controller's check (Episode.config_collides): the same, from q
                pose = geometry.forward_kinematics(q, ep.state.platform, robot)
                assert geometry.collides(pose, scene, robot, margin=margin) == expected
                assert ep.config_collides(q, scene, margin) == expected
                outcomes.add(expected)
    assert outcomes == {True, False}


def _inverse_kinematics_before(tip, tool_angle, platform, robot, base_angle):
    """sim2d.geometry.inverse_kinematics as it was before issue #17 (the reference of the leaner one)."""
    import math

    from sim2d.geometry import _wrap

    l0, l1, l2, l3 = robot.link_lengths
    px, py, pa = float(platform[0]), float(platform[1]), float(platform[2])
    base_angle, tool_angle = float(base_angle), float(tool_angle)
    wx, wy = float(tip[0]) - l3 * math.cos(tool_angle), float(tip[1]) - l3 * math.sin(tool_angle)
    a0 = pa + base_angle
    bm = robot.base_mount
    sx, sy = (px - math.sin(pa) * bm) + l0 * math.cos(a0), (py + math.cos(pa) * bm) + l0 * math.sin(a0)
    d = np.array((wx - sx, wy - sy))
    r2 = float(d @ d)
    cos_e = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if abs(cos_e) > 1.0:
        return []
    dx, dy = d.tolist()
    lo, hi = robot.joint_lower, robot.joint_upper
    sols = []
    for sign in (1.0, -1.0):
        q2 = sign * math.acos(cos_e)
        a1 = math.atan2(dy, dx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
        q = (base_angle, _wrap(a1 - a0), q2, _wrap(tool_angle - a1 - q2))
        if all(v >= low - 1e-9 for v, low in zip(q, lo)) and all(v <= up + 1e-9 for v, up in zip(q, hi)):
            sols.append(np.array(q))
    return sols


def test_inverse_kinematics_gives_the_same_solutions_as_before():
    from sim2d import geometry
    from sim2d.params import SceneParams

    robot = SceneParams().robot
    rng = np.random.default_rng(1)
    found = 0
    for _ in range(5000):
        tip = rng.uniform(-0.3, 0.3, 2)
        platform = np.array([rng.normal(0, 0.01), rng.normal(-0.2, 0.05), rng.normal(0, 0.05)])
        ang, base = rng.uniform(-4, 4), rng.uniform(-3.5, 0.5)
        new = geometry.inverse_kinematics(tip, ang, platform, robot, base)
        old = _inverse_kinematics_before(tip, ang, platform, robot, base)
        assert len(new) == len(old) and all(np.array_equal(a, b) for a, b in zip(new, old))
        found += len(new)
    assert found > 500

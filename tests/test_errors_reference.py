"""Eq. 10-11 and the metrics: the readable reference (tasks.targets, errors, metrics) equals the float path
the envs run (Episode -> tasks._evaluate), with the paper's feed tightening and with the seated socket (A26)."""
from __future__ import annotations

import numpy as np
import pytest

import sim2d
from sim2d import tasks


@pytest.mark.parametrize("tightening", ["feed", "spin"])
def test_reference_errors_equal_the_fast_path(tightening):
    env = sim2d.make_env("tighten", tightening=tightening)
    env.action_space.seed(0)  # the test's own draws are seeded too
    ep = env.unwrapped.episode
    checked = 0
    for seed in range(8):
        env.reset(seed=seed)
        for _ in range(15):
            action = env.action_space.sample() * 0.3
            if tightening == "spin":
                action[4] = env.action_space.high[4]
            _, _, term, trunc, _ = env.step(action)
            damper = ep.world.damper_now(ep.world.target)
            t_ref = tasks.targets(damper, ep.progress, ep.params.robot, ep.params.thresholds)
            e_ref = tasks.errors(ep.state.pose, t_ref, seated=tightening == "spin")
            m_ref = tasks.metrics(e_ref, ep.params.thresholds)
            t, e, m = ep.errors()
            for name in ("head", "bottom", "standoff_tip", "standoff_wrist", "axis_l"):
                np.testing.assert_allclose(getattr(t, name), getattr(t_ref, name), atol=1e-12)
            for name in ("e_wp", "e_tp_standoff", "e_tp_head", "e_tp_bottom"):
                np.testing.assert_allclose(getattr(e, name), getattr(e_ref, name), atol=1e-12)
            assert e.e_ta == pytest.approx(e_ref.e_ta, abs=1e-12) and e.eps_tc == pytest.approx(e_ref.eps_tc, abs=1e-12)
            for name in ("m_wp", "m_tp_global", "m_tp_local", "m_tp_bottom", "m_ta", "m_tc"):
                assert getattr(m, name) == pytest.approx(getattr(m_ref, name), abs=1e-12)
            checked += 1
            if term or trunc:
                break
    assert checked >= 8

"""Proximity sensing of the global policy (sim2d.proximity, departure A32), the mode-seeking refits of its clone,
and recipes that extend other recipes."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import sim2d
from sim2d import geometry
from sim2d.proximity import CLIP, PROXIMITY_SIZE, clearances, proximity_features


def _rollout(env, seed, steps=8):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(0.3 * env.action_space.high * rng.uniform(-1, 1, 4).astype(np.float32))
        out.append(obs)
        if term or trunc:
            break
    return out


def test_proximity_appends_features_and_leaves_the_table1_state_and_the_episode_unchanged():
    plain = sim2d.make_env("global", damper="FD-5", difficulty="low")
    sensed = sim2d.make_env("global", damper="FD-5", difficulty="low", proximity=True)
    assert sensed.observation_space.shape == (plain.observation_space.shape[0] + PROXIMITY_SIZE,)
    a, b = _rollout(plain, 5), _rollout(sensed, 5)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert y.shape == (34,)
        np.testing.assert_array_equal(x, y[:25])
        assert np.all(y[25:30] >= 0) and np.all(y[25:30] <= 1) and np.all(np.abs(y[30:]) <= 1)


def test_a_free_start_reads_at_least_the_start_samplers_margin_clear():
    env = sim2d.make_env("global", damper="FDZ-5F", difficulty="high", proximity=True)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        # the start sampler keeps 1 cm from every obstacle; settling the line may take a little of it
        assert obs[25:30].min() * CLIP > 0.005


def test_moving_along_the_gradient_opens_the_smallest_clearance():
    env = sim2d.make_env("global", damper="FD-5", difficulty="low", proximity=True)
    checked = 0
    for seed in range(30):
        env.reset(seed=seed)
        ep = env.unwrapped.episode
        f = proximity_features(ep)
        if f[:5].min() >= 1.0 or np.linalg.norm(f[5:]) < 1e-3:
            continue
        st, robot = ep.state, ep.params.robot
        scene = ep.world.scene_geometry(st, ep.progress)
        platform = tuple(st.platform.tolist())
        q = np.asarray(st.q, float)

        def smallest(qq):
            pts, tl, _ = geometry.arm_chain(qq, platform, robot)
            return clearances(pts, tl, scene, robot)[0].min()

        step = 2e-3 * f[5:] / np.linalg.norm(f[5:])
        assert smallest(q + step) > smallest(q) > smallest(q - step)
        checked += 1
    assert checked >= 5


def _clearances_without_the_cull(points, tool_left, scene, robot):
    """The per-capsule clearances and the closest pair by testing every pair, in the same order (the definition
    that the bounding-box cull speeds up)."""
    from sim2d.proximity import _LINKS, _pair_distance

    caps = geometry.chain_capsules(points, tool_left, robot)
    out = dict.fromkeys(_LINKS, CLIP)
    best, pair = CLIP, None
    for name in _LINKS:
        for obstacle in geometry._scene_obstacles_cached(scene, robot):
            if not (name == "base_link" and obstacle[0] == "platform"):
                d = _pair_distance(caps[name], obstacle)
                out[name] = min(out[name], d)
                if d < best:
                    best, pair = d, (name, obstacle)
    for one, other in geometry.NON_ADJACENT:
        d = _pair_distance(caps[one], caps[other])
        out[one], out[other] = min(out[one], d), min(out[other], d)
        if d < best:
            best, pair = d, (one, other)
    return np.clip(np.array([out[n] for n in _LINKS]), 0.0, CLIP), pair


def _random_poses(seeds: int, per_seed: int, spread: float, rng):
    """(episode, scene, q, arm points, tool-left point): poses scattered (std ``spread`` rad) about the free starts
    of ``seeds`` global episodes per damper."""
    for damper, difficulty in (("FD-5", "low"), ("FDZ-5F", "high")):
        env = sim2d.make_env("global", damper=damper, difficulty=difficulty)
        for seed in range(seeds):
            env.reset(seed=seed)
            ep = env.unwrapped.episode
            st, robot = ep.state, ep.params.robot
            scene = ep.world.scene_geometry(st, ep.progress)
            platform = tuple(st.platform.tolist())
            for _ in range(per_seed):
                q = np.asarray(st.q, float) + rng.normal(0.0, spread, 4)
                pts, tl, _ = geometry.arm_chain(q, platform, robot)
                yield ep, scene, q, pts, tl


def test_the_bounding_box_cull_gives_the_clearances_of_every_pair():
    near = 0
    for ep, scene, _q, pts, tl in _random_poses(12, 20, 0.4, np.random.default_rng(0)):
        robot = ep.params.robot
        got, pair = clearances(pts, tl, scene, robot)
        want, want_pair = _clearances_without_the_cull(pts, tl, scene, robot)
        np.testing.assert_array_equal(got, want)
        assert pair == want_pair  # the gradient's pair
        near += int(got.min() < CLIP)
    assert near > 50  # the poses come close to obstacles, where the cull must not drop the nearest one


def test_the_compiled_clearances_are_the_python_ones_bit_for_bit():
    """sim2d.kernel's plmr_clearances and plmr_proximity against the Python loop, on poses near and in every kind
    of obstacle and link pair, on both dampers (FDZ-5F's polygons included), the sensor's gradient included."""
    from sim2d import kernel as kernel_mod

    k = kernel_mod.load()
    if k is None:
        pytest.skip("no compiled kernel here (no C compiler, or PLMR_PURE_PYTHON=1)")
    compiled, graded, pairs = 0, 0, set()
    for ep, scene, q, pts, tl in _random_poses(10, 40, 0.6, np.random.default_rng(1)):
        robot = ep.params.robot
        want, want_pair = clearances(pts, tl, scene, robot)
        got, pair = clearances(pts, tl, scene, robot, k)
        assert got.tobytes() == want.tobytes() and pair == want_pair
        for engaged in (False, True):  # the compiled packing: the same records
            bolt = f"bolt{scene.target_damper().conductor}"
            packed = np.array(kernel_mod.pack_obstacles(geometry._scene_obstacles(scene, robot), bolt, engaged))
            flat, n_obs = kernel_mod.pack_scene(k, scene, robot, engaged)
            assert np.array(k.ffi.unpack(flat, n_obs * kernel_mod.OBST_SIZE)).tobytes() == packed.tobytes()
        ep.world.set_q(q)  # the whole sensor on this pose
        ep.state = ep.world.read()
        for progress in (ep.progress, 0.37):  # the world's own numbers for the packing: the scene's, bit for bit
            want_raw = kernel_mod.scene_numbers(ep.world.scene_geometry(ep.state, progress), robot)
            assert np.array(ep.world.scene_numbers(ep.state, progress)).tobytes() == want_raw.tobytes()
        features = proximity_features(ep)
        ep._kernel = None
        assert features.tobytes() == proximity_features(ep).tobytes()
        ep._kernel = k
        compiled += 1
        graded += int(np.any(features[5:] != 0.0))
        if pair is not None:
            pairs.add(pair[1] if isinstance(pair[1], str) else pair[1][1])
    assert compiled == 800 and graded > 200 and {"circle", "poly", "bolt"} <= pairs
    assert pairs & {"forearm", "wrist_link", "tool"}  # a self pair


def test_proximity_is_refused_where_it_means_nothing():
    with pytest.raises(ValueError, match="proximity 'yes'"):
        sim2d.make_env("global", proximity="yes")
    with pytest.raises(TypeError, match="proximity"):
        sim2d.make_env("tighten", proximity=True)


def test_the_bolt_frame_approach_senses_proximity_after_its_own_observation():
    plain = sim2d.make_env("approach", frame="bolt", tightening="spin")
    sensed = sim2d.make_env("approach", frame="bolt", tightening="spin", proximity=True)
    assert sensed.observation_space.shape == (plain.observation_space.shape[0] + PROXIMITY_SIZE,)
    for seed in range(3):
        a, _ = plain.reset(seed=seed)
        b, _ = sensed.reset(seed=seed)
        np.testing.assert_array_equal(a, b[:a.size])
        np.testing.assert_array_equal(b[a.size:], proximity_features(sensed.unwrapped.episode))
    from agents.obsnorm import policy_obs_scale

    _, scale = policy_obs_scale("approach", sensed.unwrapped.extra_indicators, proximity=True)
    assert scale.shape == sensed.observation_space.shape and np.all(scale[-PROXIMITY_SIZE:] == 1.0)


def test_the_master_feeds_a_proximity_trained_global_policy_its_features():
    seen = []

    class Probe:
        trained_env_kwargs = {"proximity": True}

        def predict(self, obs, deterministic=True):
            seen.append(np.asarray(obs))
            return np.zeros(4, np.float32)

    env = sim2d.make_env("master", damper="FD-5", difficulty="low",
                         sub_policies={"global": Probe(), "approach": Probe(), "tighten": Probe()})
    env.reset(seed=3)
    at_start = proximity_features(env.unwrapped.episode)
    env.step(-1)  # eq. 9: -1 is the global policy
    assert seen and all(o.shape == (34,) for o in seen)
    np.testing.assert_array_equal(seen[0][25:], at_start)


def test_new_settings_at_their_defaults_leave_the_cache_keys_unchanged():
    from agents.expert.dataset import DatasetConfig
    from agents.imitation_config import ImitationConfig
    from agents.io import config_hash

    cfg = ImitationConfig()
    assert not {"proximity", "mode_refits", "mode_sigma", "clearance_weight"} & set(cfg.model_dump())
    ds = DatasetConfig(damper="FD-5", difficulty="low", episodes=800, action_noise=0.2, planner=cfg.planner)
    assert "proximity" not in ds.model_dump()
    assert config_hash(ds) != config_hash(ds.model_copy(update={"proximity": True}))
    assert ImitationConfig(mode_refits=2).model_dump()["mode_refits"] == 2


def test_clearance_weights_fit_the_tight_states_closer():
    from agents.imitation import behaviour_clone, clearance_weights
    from agents.imitation_config import ImitationConfig
    from agents.networks import Actor

    rng = np.random.default_rng(0)
    n = 2000
    x = np.zeros((n, 2 + PROXIMITY_SIZE), np.float32)
    x[:, :2] = rng.uniform(-1, 1, (n, 2))
    x[:, 2:7] = 1.0
    x[n // 2:, 4] = 0.05  # the second half passes an obstacle 5 mm from the forearm
    freq = np.where(np.arange(n) < n // 2, 2.0, 5.0)[:, None]  # the tight half's labels vary faster
    y = (0.5 * np.sin(freq * x[:, :1]) * np.ones((1, 2))).astype(np.float32)
    assert clearance_weights(x, ImitationConfig(proximity=True)) is None
    w = clearance_weights(x, ImitationConfig(proximity=True, clearance_weight=8.0))
    assert w.mean() == pytest.approx(1.0) and w[-1] / w[0] == pytest.approx(1 + 8 * 0.95 ** 2)
    with pytest.raises(ValueError, match="clearance_weight 8.0"):
        clearance_weights(x, ImitationConfig(clearance_weight=8.0))
    errors = {}
    for name, weights in (("plain", None), ("ones", np.ones(n, np.float32)), ("tight", w)):
        torch.manual_seed(0)
        actor = Actor(x.shape[1], 2, [-1, -1], [1, 1], hidden=(8,))
        behaviour_clone(actor, x, y, epochs=5, batch_size=64, lr=3e-3, seed=0, weights=weights)
        with torch.no_grad():
            err = ((actor(torch.as_tensor(x)).numpy() - y) ** 2).sum(1)
        errors[name] = (err[: n // 2].mean(), err[n // 2:].mean())
    assert errors["ones"] == errors["plain"]  # unit weights are eq. 5 as written, bit for bit
    assert errors["tight"][1] < 0.9 * errors["plain"][1]  # the tight half is fitted closer
    assert errors["tight"][0] > errors["plain"][0]  # at the open half's expense


def test_mode_seeking_refits_pick_one_way_round_instead_of_the_average():
    from agents.imitation import behaviour_clone, mode_seeking_refits
    from agents.imitation_config import ImitationConfig
    from agents.networks import Actor

    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (2000, 3)).astype(np.float32)
    # two experts: +0.8 or -0.8 on the first joint for the same states (one way round or the other), 60:40
    y = np.where(rng.random((2000, 1)) < 0.6, 0.8, -0.8) * np.ones((1, 2))
    y = y.astype(np.float32)
    torch.manual_seed(0)
    actor = Actor(3, 2, [-1, -1], [1, 1], hidden=(32, 32))
    behaviour_clone(actor, x, y, epochs=5, batch_size=128, lr=1e-3, seed=0)
    with torch.no_grad():
        before = np.abs(actor(torch.as_tensor(x)).numpy()[:, 0]).mean()
    mode_seeking_refits(actor, x, y, ImitationConfig(mode_refits=4, mode_sigma=0.3, dagger_epochs=5,
                                                     normalise_inputs=False), seed=0)
    with torch.no_grad():
        after = np.abs(actor(torch.as_tensor(x)).numpy()[:, 0]).mean()
    assert before < 0.4  # eq. 5 alone averages the two ways (0.6 * 0.8 - 0.4 * 0.8 = 0.16)
    assert after > 0.6  # the refits follow the larger mode


def test_a_recipe_extends_another_and_says_only_what_differs(tmp_path):
    from agents.run_config import ConfigError, make_config
    from reproductions.recipes import load_recipe

    base, transfer = load_recipe("tighten"), load_recipe("tighten_transfer")
    assert "extends" not in transfer and transfer["init_from"].endswith("FD-5-low-s{seed}.pt")
    assert (transfer["damper"], transfer["ddpg"]["actor_lr"], transfer["ddpg"]["actor_warmup_updates"]) == ("FDZ-5F", 1e-4, 5000)
    assert transfer["steps"] == base["steps"] and transfer["env_kwargs"] == base["env_kwargs"]
    assert transfer["ddpg"]["gamma"] == base["ddpg"]["gamma"]
    (tmp_path / "a.toml").write_text('extends = "b.toml"\nsteps = 5\n')
    (tmp_path / "b.toml").write_text('policy = "global"\nsteps = 9\nseed = 4\n')
    cfg = make_config(tmp_path / "a.toml")
    assert (cfg.steps, cfg.seed) == (5, 4)
    (tmp_path / "loop.toml").write_text('extends = "loop.toml"\n')
    with pytest.raises(ConfigError, match="levels of extends"):
        make_config(tmp_path / "loop.toml")
    (tmp_path / "bad.toml").write_text("extends = 3\n")
    with pytest.raises(ConfigError, match="extends 3"):
        make_config(tmp_path / "bad.toml")

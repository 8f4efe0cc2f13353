"""The imitation expert of the global policy: collision checker, RRT-forest planner, dataset, random
forest, behaviour cloning (eq. 5), CLI. Fast tests only, unless marked slow."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch

import sim2d
from agents.expert.checker import SceneChecker, edge_samples
from agents.expert.planner import PlannerConfig, PlannerExpert, RRTForestPlanner, rate_to_torque
from sim2d import geometry


@pytest.fixture(scope="module")
def scene_env():
    env = sim2d.make_env("global", damper="FD-5", difficulty="low", wind=0.0)
    env.reset(seed=6)  # a start from which no straight segment reaches a goal (needs the roadmap / forest)
    yield env
    env.close()


def _parts(env):
    ep = env.unwrapped.episode
    return ep, ep.scene(), ep.params.robot


def _collides(q, scene, robot, margin=0.0) -> bool:
    return bool(geometry.collisions(geometry.forward_kinematics(q, scene.platform, robot), scene, robot, margin=margin))


@pytest.mark.parametrize(("damper", "difficulty", "seed"), [("FD-5", "low", 0), ("FDZ-5F", "high", 1)])
def test_batched_checker_agrees_with_geometry_collisions(damper, difficulty, seed):
    env = sim2d.make_env("global", damper=damper, difficulty=difficulty)
    env.reset(seed=seed)
    ep, scene, robot = _parts(env)
    checker = SceneChecker(scene, robot)
    q = np.random.default_rng(seed).uniform(robot.joint_lower, robot.joint_upper, (250, 4))
    for margin in (0.0, 0.01):
        ref = np.array([_collides(x, scene, robot, margin) for x in q])
        assert 0.2 < ref.mean() < 0.95  # both outcomes are exercised
        np.testing.assert_array_equal(checker.hits(q, margin), ref)
    env.close()


def test_planner_path_is_collision_free_at_fine_interpolation(scene_env):
    ep, scene, robot = _parts(scene_env)
    planner = RRTForestPlanner(robot, ep.params.thresholds, PlannerConfig(), np.random.default_rng(0))
    q0 = ep.state.q.copy()
    plan = planner.plan(q0, scene, ep.world.scene_geometry(ep.state, 0.0))
    assert plan is not None and plan.kind in ("roadmap", "forest")
    pts = [q0] + plan.waypoints
    for a, b in zip(pts[:-1], pts[1:]):
        for q in edge_samples(a, b, robot, 0.003):  # <= 3 mm of arm motion between checks
            assert not _collides(q, scene, robot), (a, b, q)
            assert geometry.within_limits(q, robot)
    # the end is the global sub-goal: tool tip at the stand-off point, on the bolt axis
    t = ep.targets()
    pose = geometry.forward_kinematics(pts[-1], scene.platform, robot)
    assert np.hypot(*(pose.tool_tip - t.standoff_tip)) < 1e-6
    assert abs(float(geometry.wrap_angle(pose.tool_angle - t.tool_angle))) < 1e-6


def test_segment_through_an_obstacle_is_rejected(scene_env):
    ep, scene, robot = _parts(scene_env)
    checker = SceneChecker(scene, robot)
    planner = RRTForestPlanner(robot, ep.params.thresholds)
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(3000):
        a, b = rng.uniform(robot.joint_lower, robot.joint_upper, (2, 4))
        if _collides(a, scene, robot, 0.02) or _collides(b, scene, robot, 0.02):
            continue
        mid = 0.5 * (a + b)
        if not _collides(mid, scene, robot):
            continue
        assert not checker.edge_free(a, b, margin=0.0, resolution=0.01)
        assert not planner.path_free(a, [b], checker, 0.0, from_current=False)
        assert checker.free_fraction(a, b, 0.0, 0.01) < 0.5 + 1e-9
        found += 1
        if found >= 5:
            break
    assert found >= 5


def test_expert_torques_respect_the_action_space():
    env = sim2d.make_env("global")
    robot = env.unwrapped.episode.params.robot
    for dq in (np.array([3.0, -2.0, 1.0, 0.5]), np.array([1e-3, 0.0, -2e-3, 0.0])):
        u = rate_to_torque(dq, robot, env.action_space)
        assert env.action_space.contains(u)
        rates = u / np.array(robot.joint_damping)
        # uniform scaling: the commanded rates point along dq
        np.testing.assert_allclose(rates / np.linalg.norm(rates), dq / np.linalg.norm(dq), atol=1e-6)
    u = rate_to_torque(np.array([1e-3, 0.0, -2e-3, 0.0]), robot, env.action_space)
    np.testing.assert_allclose(u / np.array(robot.joint_damping) * 0.1, [1e-3, 0.0, -2e-3, 0.0], atol=1e-7)
    env.close()


def test_planner_expert_is_a_deterministic_policy():
    rows = []
    for _ in range(2):
        env = sim2d.make_env("global", wind=0.0)
        expert = PlannerExpert(env, seed=0)
        obs, _ = env.reset(seed=0)
        acts = []
        for _ in range(5):
            u = expert.predict(obs, deterministic=True)
            assert env.action_space.contains(u)
            acts.append(u)
            obs, *_ = env.step(u)
        rows.append(np.array(acts))
        env.close()
    np.testing.assert_array_equal(rows[0], rows[1])


def test_dataset_is_saved_atomically_and_reused(tmp_path):
    from agents.expert.dataset import collect_dataset

    ds = collect_dataset("FD-5", "low", 1, 0, wind=0.0, cache_dir=tmp_path)
    assert ds.path is not None and ds.path.is_file() and len(ds) > 0
    meta = json.loads(ds.path.with_suffix(".json").read_text())
    assert meta["config"]["episodes"] == 1 and "config_hash" in meta and "git_commit" in meta
    assert ds.obs.shape == (len(ds), 25) and ds.actions.shape == (len(ds), 4)
    assert not list(tmp_path.rglob("*.tmp"))
    mtime = ds.path.stat().st_mtime_ns
    again = collect_dataset("FD-5", "low", 1, 0, wind=0.0, cache_dir=tmp_path)
    assert again.path.stat().st_mtime_ns == mtime  # loaded, not recomputed
    np.testing.assert_array_equal(again.obs, ds.obs)
    np.testing.assert_array_equal(again.actions, ds.actions)


def _synthetic(n_episodes=30, steps=20, seed=0):
    """A dataset with a smooth, learnable expert: u* = clip(K (g - q)) in torque units."""
    from agents.expert.dataset import Dataset

    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n_episodes * steps, 25)).astype(np.float32)
    high = np.array([40.0, 40.0, 20.0, 5.0], np.float32)
    act = np.clip(high * np.tanh(obs[:, 3:7] - 0.5 * obs[:, 15:19]), -high, high).astype(np.float32)
    ep = np.repeat(np.arange(n_episodes), steps).astype(np.int32)
    z = np.zeros(len(obs), np.float32)
    eps = {"success": np.ones(n_episodes, bool), "collision": np.zeros(n_episodes, bool)}
    return Dataset(obs, act, ep, np.tile(np.arange(steps), n_episodes).astype(np.int32), z, z.astype(bool), act,
                   eps, {"synthetic": seed}), -high, high


def test_forest_predicts_within_the_action_space(tmp_path):
    from agents.expert.forest import ForestConfig, ForestExpert, fit_forest

    ds, low, high = _synthetic()
    ds.actions[::7] *= 3.0  # labels outside the bounds must not leak out of predict
    forest = fit_forest(ds, low, high, ForestConfig(n_estimators=10))
    one = forest.predict(ds.obs[0])
    many = forest.predict(ds.obs[:50] * 5.0)
    assert one.shape == (4,) and many.shape == (50, 4) and one.dtype == np.float32
    assert np.all(many >= low) and np.all(many <= high)
    assert forest.metrics["heldout"]["r2"] > 0.5
    path = forest.save(tmp_path / "f.joblib")
    np.testing.assert_array_equal(ForestExpert.load(path).predict(ds.obs[:5]), forest.predict(ds.obs[:5]))


def test_behaviour_cloning_lowers_eq5_loss_on_heldout_states():
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG
    from agents.imitation import behaviour_clone, eq5_loss

    torch.set_num_threads(1)
    ds, low, high = _synthetic(40)
    env = sim2d.make_env("global")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed=0)
    env.close()
    train, test = ds.split(0.25, 0)
    before = eq5_loss(agent.actor, ds.obs[test], ds.actions[test], high)
    behaviour_clone(agent.actor, ds.obs[train], ds.actions[train], epochs=20, batch_size=64, lr=2e-3)
    after = eq5_loss(agent.actor, ds.obs[test], ds.actions[test], high)
    assert after["normalised"] < 0.3 * before["normalised"]
    assert after["nm2"] < before["nm2"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["expert", "collect", "--damper", "XX"], "--damper"),
    (["expert", "collect", "--episodes", "0"], "--episodes"),
    (["expert", "collect", "--out", "{tmp}/d.txt"], ".npz"),
    (["expert", "fit", "--data", "{tmp}/missing.npz"], "no dataset"),
    (["expert", "evaluate", "--policy", "forest"], "--forest"),
    (["expert", "evaluate", "--policy", "forest", "--forest", "{tmp}/nope.joblib"], "no such file"),
    (["expert", "evaluate", "--difficulty", "extreme"], "--difficulty"),
])
def test_cli_bad_values_exit_2_with_one_line(argv, needle, tmp_path, capsys):
    main = pytest.importorskip("plmr_cli.main").main
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and needle in err, err


# ----------------------------------------------------------------------------------- slow checks
@pytest.mark.slow
def test_planner_expert_solves_most_low_difficulty_episodes():
    from agents.evaluate import evaluate_policy

    env = sim2d.make_env("global", damper="FD-5", difficulty="low")
    result = evaluate_policy(PlannerExpert(env, seed=0), lambda: env, 10, 1_000_000)
    assert result["success_rate"] >= 0.8 and result["collision_rate"] <= 0.1


@pytest.mark.slow
def test_imitation_on_real_data_lowers_eq5_loss(tmp_path):
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG
    from agents.imitation import ImitationConfig, pretrain_global_actor

    env = sim2d.make_env("global")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(), seed=0)
    env.close()
    cfg = ImitationConfig(episodes=30, dagger_rounds=1, dagger_episodes=3, dagger_epochs=5, critic_steps=50)
    info = pretrain_global_actor(agent, "FD-5", "low", imitation=cfg, seed=0, cache_dir=tmp_path)
    assert info["eq5_heldout_after_bc"]["normalised"] < 0.8 * info["eq5_heldout_before"]["normalised"]
    assert len(info["dagger"]) == 1 and info["aggregated_samples"] > info["dataset_samples"] * 0.5
    again = pretrain_global_actor(DDPG(agent.obs_space, agent.action_space, DDPGConfig(), seed=0), "FD-5", "low",
                                  imitation=cfg, seed=0, cache_dir=tmp_path)
    assert again["cached"]


def test_trainer_hook_calls_init_actor_from_expert(tmp_path, monkeypatch):
    """``plmr train --init imitation`` reaches agents.imitation.init_actor_from_expert with the run's
    damper, difficulty and seed, and the info lands in out_dir/imitation.json (pretraining stubbed)."""
    import agents.imitation as imitation
    from agents.run_config import make_config
    from agents.trainer import EnvFactory, build_agent, init_from_expert

    seen = {}

    def fake(agent, damper, difficulty, *, imitation=None, seed=0, cache_dir=None, **_):
        seen.update(damper=damper, difficulty=difficulty, seed=seed)
        return {"stub": True}

    monkeypatch.setattr(imitation, "pretrain_global_actor", fake)
    cfg = make_config(None, {"policy": "global", "damper": "FDZ-5F", "difficulty": "high", "init": "imitation",
                             "seed": 3, "steps": 10})
    factory = EnvFactory.from_config(cfg)
    env = factory()
    agent = build_agent(cfg, env)
    env.close()
    info = init_from_expert(agent, cfg, factory, tmp_path)
    assert info == {"stub": True}
    assert seen == {"damper": "FDZ-5F", "difficulty": "high", "seed": 3}
    assert json.loads((tmp_path / "imitation.json").read_text()) == {"stub": True}


def test_cli_evaluates_the_cloned_actor_beside_the_planner_on_the_same_episodes(tmp_path, monkeypatch, capsys):
    """``plmr expert evaluate --policy planner --policy bc``: both on the same seeded episodes, the cloned
    actor's success given relative to the planner's (a tiny imitation config keeps it fast)."""
    import agents.imitation as imitation

    main = pytest.importorskip("plmr_cli.main").main
    small = imitation.ImitationConfig(episodes=4, epochs=2, critic_steps=5, dagger_rounds=1, dagger_episodes=1, dagger_epochs=1)
    monkeypatch.setattr(imitation, "ImitationConfig", lambda: small)
    argv = ["expert", "evaluate", "--policy", "planner", "--policy", "bc", "--episodes", "2", "--json",
            "--cache", str(tmp_path), "--out", str(tmp_path / "r.json")]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["policies"]) == {"planner", "bc"} and out["episodes"] == 2
    planner, bc = out["policies"]["planner"], out["policies"]["bc"]
    assert [r["seed"] for r in planner["rows"]] == [r["seed"] for r in bc["rows"]]
    assert 0.0 <= bc["success_rate"] <= 1.0 and bc["imitation"]["dataset_samples"] > 0
    if planner["success_rate"] > 0:
        assert bc["success_vs_planner"] == pytest.approx(bc["success_rate"] / planner["success_rate"])
    assert json.loads((tmp_path / "r.json").read_text()) == out


def test_demonstrations_are_consistent_replay_transitions(tmp_path):
    """D's transitions for the replay buffer (E14): S' is the next sample of the episode, terminal steps
    keep S' = S, truncated last steps are left out."""
    from agents.imitation import ImitationConfig, demonstrations

    cfg = ImitationConfig(episodes=3, action_noise=0.0)
    demos = demonstrations("FD-5", "low", cfg, cache_dir=tmp_path)
    from agents.expert.dataset import collect_dataset

    ds = collect_dataset("FD-5", "low", 3, 0, planner=cfg.planner, cache_dir=tmp_path, action_noise=0.0)
    ends = int(sum(1 for i in range(len(ds)) if i + 1 == len(ds) or ds.episode[i + 1] != ds.episode[i]))
    assert len(ds) - ends <= len(demos) <= len(ds)
    for k, t in enumerate(demos[:-1]):
        if not t.terminated and np.array_equal(demos[k + 1].obs, t.next_obs):
            break
    else:
        pytest.fail("no transition is followed by its successor state")
    assert all(np.array_equal(t.next_obs, t.obs) for t in demos if t.terminated)


def test_actor_warmup_keeps_the_actor_until_the_critic_has_trained():
    from agents.base import Batch
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    env = sim2d.make_env("global")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(actor_warmup_updates=3), seed=0)
    env.close()
    g = torch.Generator().manual_seed(0)
    n = agent.obs_dim
    batch = Batch(torch.randn(64, n, generator=g), torch.randn(64, 4, generator=g), torch.randn(64, generator=g),
                  torch.randn(64, n, generator=g), torch.zeros(64))
    actor0 = [p.detach().clone() for p in agent.actor.parameters()]
    critic0 = [p.detach().clone() for p in agent.critic.parameters()]
    for _ in range(3):
        agent.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(critic0, agent.critic.parameters()))
    agent.update(batch)
    assert not all(torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))


def test_bc_term_pulls_the_fine_tuned_actor_towards_the_expert():
    """``[ddpg] bc_alpha`` (A17): with expert data set, DDPG updates lower eq. 5 on that data."""
    from agents.base import Batch
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    env = sim2d.make_env("global")
    agent = DDPG(env.observation_space, env.action_space, DDPGConfig(bc_alpha=2.5, actor_lr=1e-3), seed=0)
    g = torch.Generator().manual_seed(1)
    n = agent.obs_dim
    s_d = torch.randn(256, n, generator=g).numpy()
    u_d = (0.5 * env.action_space.high * np.sign(s_d[:, :4])).astype(np.float32)
    env.close()
    agent.set_bc_data(s_d, u_d)
    before = agent._bc_loss(256).item()
    batch = Batch(torch.randn(64, n, generator=g), torch.randn(64, 4, generator=g), torch.randn(64, generator=g),
                  torch.randn(64, n, generator=g), torch.zeros(64))
    for _ in range(150):
        agent.update(batch)
    assert agent._bc_loss(256).item() < 0.5 * before
    with pytest.raises(ValueError, match="bc data"):
        agent.set_bc_data(s_d[:, :3], u_d)


def test_scripted_demonstrations_fill_the_replay_of_a_local_policy(tmp_path):
    """``demos = "scripted"`` (A18): the scripted controller's transitions, within the action bounds, are in
    the buffer before the first env step; refused where the scripted controller does not apply."""
    from agents.demos import scripted_demonstrations
    from agents.run_config import ConfigError, make_config
    from agents.trainer import build_trainer

    transitions, states, actions = scripted_demonstrations("approach", "FD-5", "low", 2, seed=0)
    env = sim2d.make_env("approach")
    assert len(transitions) == len(states) == len(actions) > 0
    assert np.all(actions <= env.action_space.high + 1e-6) and np.all(actions >= env.action_space.low - 1e-6)
    env.close()
    assert any(t.reward > 50 for t in transitions)  # the scripted approach succeeds (+100 on completion)
    cfg = make_config(overrides={"policy": "approach", "interface": "paper", "steps": 5, "demos": "scripted",
                                 "demo_episodes": 2, "eval_every": 0, "eval_episodes": 0, "ddpg": {"bc_alpha": 1.0}})
    trainer = build_trainer(cfg, tmp_path / "run", quiet=True)
    assert len(trainer.initial_transitions) == len(transitions) and trainer.agent.bc_data is not None
    trainer.run()
    assert len(trainer.buffer) == len(transitions) + 5
    with pytest.raises(ConfigError, match="demos"):
        make_config(overrides={"policy": "global", "init": "imitation", "demos": "scripted"})
    with pytest.raises(ConfigError, match="interface = 'paper'"):  # the clone acts in joint torques
        make_config(overrides={"policy": "approach", "demos": "scripted"})


def test_dagger_keep_best_loads_the_iterate_with_the_highest_rollout_success():
    """``dagger_keep = "best"``: the kept actor is the iterate whose own roll-outs succeeded most; ties keep the later."""
    from agents.imitation import ImitationConfig, _keep_best_iterate
    from agents.run_config import TrainConfig
    from agents.trainer import build_agent

    env = sim2d.make_env("global")
    agent = build_agent(TrainConfig(policy="global", steps=1), env)
    env.close()
    actor = agent.actor
    states = []
    for k in range(3):
        with torch.no_grad():
            for p in actor.parameters():
                p.fill_(0.01 * k)
        states.append(copy.deepcopy(actor.state_dict()))
    cfg = ImitationConfig(dagger_episodes=1)
    actor.load_state_dict(states[2])  # the last iterate, measured inside (a constant actor: no success)
    kept = _keep_best_iterate(actor, [(states[0], 0.2), (states[1], 0.5)], "FD-5", "low", cfg, seed=0)
    assert kept["iterate"] == 1 and kept["successes"][:2] == [0.2, 0.5]
    assert all(torch.equal(a, b) for a, b in zip(actor.state_dict().values(), states[1].values()))
    actor.load_state_dict(states[2])
    kept = _keep_best_iterate(actor, [(states[0], 0.0), (states[1], 0.0)], "FD-5", "low", cfg, seed=0)
    assert kept["iterate"] == 2  # the last iterate ties at 0 % or beats 0 %: the later one is kept


def test_cli_collect_builds_the_dataset_that_init_imitation_reuses(tmp_path, capsys):
    """``plmr expert collect`` defaults to the D of ``plmr train --init imitation`` (same config hash)."""
    from agents.imitation import ImitationConfig, expert_dataset
    from plmr_cli import expert_cmd
    from plmr_cli.main import main

    cfg = ImitationConfig()
    assert (expert_cmd.DATASET_EPISODES, expert_cmd.DATASET_SEED, expert_cmd.DATASET_NOISE) == \
        (cfg.episodes, cfg.data_seed, cfg.action_noise)
    assert main(["expert", "collect", "--episodes", "1", "--cache", str(tmp_path), "--json"]) == 0
    collected = json.loads(capsys.readouterr().out)
    reused = expert_dataset("FD-5", "low", ImitationConfig(episodes=1), tmp_path)
    assert str(reused.path) == collected["path"]

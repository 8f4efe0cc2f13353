"""The bolt interface (sim2d.interface): the socket's own spin (A26), the hand-over starts (A27), the mapping."""
from __future__ import annotations

import math

import numpy as np
import pytest

import sim2d
from sim2d.envs import LocalTightenEnv
from sim2d.interface import interface_kwargs
from sim2d.params import SocketParams
from sim2d.scripted import ScriptedController


def _bolt_frame_servo(obs: np.ndarray, spin: float) -> np.ndarray:
    """A P-controller on the bolt-frame tightening observation: hold the socket 1.5 mm onto the head, on the axis."""
    along, across, posture = obs[27], obs[28] / 5.0, obs[33] / 5.0
    return np.array([np.clip((0.0015 - along) * 30, -1, 1), np.clip(-across * 30, -1, 1),
                     np.clip(posture * 4, -1, 1), spin], dtype=np.float32)


def _run(env, policy, seed: int, steps: int = 100):
    obs, _ = env.reset(seed=seed)
    info = {}
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            break
    return info, env.unwrapped.episode.progress


def test_interface_kwargs_per_policy():
    assert interface_kwargs("approach", "paper") == {}
    assert interface_kwargs("tighten", "bolt") == {"frame": "bolt", "tightening": "spin", "period": "subgoal"}
    assert interface_kwargs("master", "bolt") == {"tightening": "spin", "period": "subgoal"}
    assert interface_kwargs("single", "bolt") == {"tightening": "spin", "proximity": True}
    assert interface_kwargs("global", "bolt") == {"tightening": "spin", "proximity": True}
    assert interface_kwargs("global", "paper") == {}
    with pytest.raises(ValueError, match="interface 'x'"):
        interface_kwargs("global", "x")


def test_train_config_defaults_to_the_bolt_interface():
    from agents.run_config import make_config
    from agents.trainer import EnvFactory

    assert EnvFactory.from_config(make_config(overrides={"policy": "tighten"})).env_kwargs == \
        {"frame": "bolt", "tightening": "spin", "period": "subgoal"}
    assert EnvFactory.from_config(make_config(overrides={"policy": "tighten", "interface": "paper"})).env_kwargs == {}
    cfg = make_config(overrides={"policy": "approach", "env_kwargs": {"frame": "joint"}})
    assert EnvFactory.from_config(cfg).env_kwargs == {"frame": "joint", "tightening": "spin", "period": "subgoal",
                                                      "proximity": True}


def test_bolt_frame_tightening_needs_a_rising_spin_torque():
    """Full spin seats the bolt; half of it (1 N*m) stalls where the resisting torque reaches it; none never turns it."""
    env = LocalTightenEnv(frame="bolt", tightening="spin", start="seated")
    assert env.observation_space.shape == (34,) and env.action_space.shape == (4,)
    info, progress = _run(env, lambda o: _bolt_frame_servo(o, 1.0), seed=3)
    assert info["success"] and progress == 1.0
    sp = SocketParams()
    stall = math.sqrt((0.5 * sp.spin_torque_limit - sp.running_torque) / (sp.seating_torque - sp.running_torque))
    info, progress = _run(env, lambda o: _bolt_frame_servo(o, 0.0), seed=3)
    assert not info["success"] and not info["collision"] and progress == pytest.approx(stall, abs=0.02)
    info, progress = _run(env, lambda o: _bolt_frame_servo(o, -1.0), seed=3, steps=30)
    assert progress == 0.0


def test_pushing_does_not_tighten_with_the_spin_mechanic():
    """With tightening='spin' the approach's axial push no longer screws the bolt down (it does with 'feed'),
    and eq. 15's tip error is measured from the seated socket, so pushing past the head earns nothing."""
    results = {}
    for mode in ("feed", "spin"):
        env = LocalTightenEnv(tightening=mode, start="engaged")
        ctrl = ScriptedController(env)
        obs, _ = env.reset(seed=5)
        for _ in range(15):  # the scripted servo's torques only: no spin torque
            obs, _, term, trunc, info = env.step(np.asarray(ctrl.predict(obs))[:4].tolist() + ([0.0] if mode == "spin" else []))
            if term or trunc:
                break
        results[mode] = env.episode.progress
    assert results["feed"] > 0.5 and results["spin"] == 0.0
    env = LocalTightenEnv(tightening="spin", start="engaged")
    env.reset(seed=5)
    _, e, _ = env.episode.errors()
    assert e.eps_tp_bottom >= 0.9 * env.episode.world.dampers[env.episode.world.target].travel


@pytest.mark.parametrize("policy", ["tighten", "master"])
def test_scripted_controller_completes_with_the_spin_mechanic(policy):
    env = sim2d.make_env(policy, tightening="spin")
    if policy == "master":
        from sim2d.scripted import ScriptedMaster

        master = ScriptedMaster(env)
        info, progress = _run(env, master.predict, seed=1)
    else:
        ctrl = ScriptedController(env)
        assert env.action_space.shape == (5,) and env.action_space.low[4] == 0.0
        info, progress = _run(env, ctrl.predict, seed=1)
    assert info["success"] and progress == 1.0


def test_handover_and_seated_starts_cover_the_sub_goal_regions():
    app = sim2d.make_env("approach", start="handover")
    th = app.unwrapped.episode.params.thresholds
    for seed in range(8):
        app.reset(seed=seed)
        _, e, _ = app.unwrapped.episode.errors()
        assert e.eps_tp_standoff < 0.04 + 0.005 and e.eps_ta < 0.25 + 0.05
    tig = sim2d.make_env("tighten", start="seated", frame="bolt", tightening="spin")
    for seed in range(8):
        tig.reset(seed=seed)
        _, e, _ = tig.unwrapped.episode.errors()
        assert e.eps_tp_head < th.approach_pos_tol + 0.004
    with pytest.raises(ValueError, match="start 'nowhere'"):
        sim2d.make_env("approach", start="nowhere")


def test_reseat_starts_mix_seated_and_slipped_sockets():
    """A34: about half of the "reseat" starts lie beyond the seated region (the socket slipped off the head)."""
    tig = sim2d.make_env("tighten", start="reseat", frame="bolt", tightening="spin")
    th = tig.unwrapped.episode.params.thresholds
    gaps = []
    for seed in range(24):
        tig.reset(seed=seed)
        _, e, _ = tig.unwrapped.episode.errors()
        gaps.append(e.eps_tp_head)
        assert e.eps_tp_head < 0.02 + 0.012 and abs(e.e_ta) < 0.12 + 0.05
    beyond = sum(g > th.approach_pos_tol for g in gaps)
    assert 3 <= beyond <= 18


def test_presets_default_to_the_bolt_interface_and_paper_interface_keeps_the_letter():
    from reproductions.hierarchy import train_config
    from reproductions.preset import load_preset

    for name, interface in (("quick", "bolt"), ("smoke", "bolt"), ("paper", "bolt"), ("paper-interface", "paper"),
                            ("assisted", "paper")):
        preset = load_preset(name)
        assert preset.train.interface == interface
        cfg = train_config(preset, "tighten", "FD-5", "low", 0, 10)
        assert cfg["interface"] == interface


def test_recipes_validate_and_a_preset_can_name_them():
    from agents.run_config import make_config
    from reproductions.hierarchy import train_config
    from reproductions.preset import load_preset
    from reproductions.recipes import recipe_names

    assert {"approach", "tighten", "master"} <= set(recipe_names())
    for name in recipe_names():
        make_config(f"reproductions/recipes/{name}.toml")
    reseat = make_config("reproductions/recipes/tighten_reseat.toml")  # the second stage of the tightening (A34)
    assert reseat.train_env_kwargs == {"start": "reseat"} and reseat.init_from and reseat.steps == 30000
    preset = load_preset("smoke")
    preset = preset.model_copy(update={"train": preset.train.model_copy(update={"recipes": {"approach": "approach"}})})
    cfg = train_config(preset, "approach", "FDZ-5F", "high", 2, 123)
    assert (cfg["damper"], cfg["difficulty"], cfg["seed"], cfg["steps"]) == ("FDZ-5F", "high", 2, 123)
    assert cfg["env_kwargs"] == {"start": "handover"} and cfg["ddpg"]["gamma"] == 0.8


def test_the_sub_policy_tuple_has_one_definition():
    """sim2d.tasks.SUBTASKS is it; the CLI keeps a copy so that `plmr --help` does not import sim2d."""
    from agents.run_config import SUB_POLICY_NAMES
    from plmr_cli.train_cmd import SUB_POLICIES as CLI
    from reproductions.hierarchy import SUB_POLICIES as HIER
    from reproductions.shipped import SUB_POLICIES as SHIPPED
    from sim2d.envs import SUB_POLICIES as ENVS
    from sim2d.tasks import SUBTASKS

    assert SUB_POLICY_NAMES is HIER is SHIPPED is ENVS is SUBTASKS
    assert CLI == SUBTASKS

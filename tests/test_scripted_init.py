"""``init = "scripted"`` (departure A19): behaviour cloning + DAgger of the scripted controller."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import sim2d


def _eq5(actor: torch.nn.Module, states: np.ndarray, labels: np.ndarray) -> float:
    with torch.no_grad():
        pred = actor(torch.as_tensor(states))
    scale = actor.action_scale
    return float(torch.mean(torch.sum(((pred - torch.as_tensor(labels)) / scale) ** 2, dim=1)))


def test_scripted_labels_follow_the_driver_and_label_every_visited_state():
    from agents.demos import scripted_labels
    from sim2d.scripted import ScriptedController

    env = sim2d.make_env("approach")

    class Still:
        def predict(self, obs, deterministic=True):
            return np.zeros(4, np.float32)

    states, labels, success = scripted_labels(env, ScriptedController(env), Still(), 1, seed=7)
    env.close()
    assert len(states) == len(labels) == 100  # the zero-torque driver neither succeeds nor collides: a full episode
    assert success == 0.0
    assert np.abs(labels).max() > 0  # the scripted controller would move from there
    assert not np.array_equal(states[0], states[-1])  # the line sways


def test_init_scripted_clones_the_controller_keeps_its_data_and_resumes(tmp_path):
    from agents.run_config import ConfigError, make_config
    from agents.trainer import build_trainer

    overrides = {"policy": "approach", "interface": "paper", "steps": 6, "init": "scripted", "demo_episodes": 4, "eval_every": 0,
                 "eval_episodes": 0, "checkpoint_every": 3, "ddpg": {"bc_alpha": 1.0},
                 "imitation": {"epochs": 30, "dagger_rounds": 1, "dagger_episodes": 2, "dagger_epochs": 5}}
    cfg = make_config(overrides=overrides)
    fresh = build_trainer(make_config(overrides={**overrides, "init": "none"}), tmp_path / "none", quiet=True)
    trainer = build_trainer(cfg, tmp_path / "run", quiet=True)
    info = trainer.extra_meta["imitation"]
    states, labels = (t.numpy() for t in trainer.agent.bc_data)
    assert info["aggregated_samples"] == len(states) > info["demo_samples"]  # demos + one DAgger round
    assert _eq5(trainer.agent.actor, *_unscaled(trainer.agent, states, labels)) < \
        0.5 * _eq5(fresh.agent.actor, *_unscaled(fresh.agent, states, labels))
    assert len(trainer.initial_transitions) == info["demo_samples"]  # replay_demos
    assert (tmp_path / "run" / "imitation.json").is_file() and (tmp_path / "run" / "scripted_bc.npz").is_file()
    for p, q in zip(trainer.agent.actor.parameters(), trainer.agent.actor_target.parameters()):
        assert torch.equal(p, q)
    trainer.run()
    resumed = build_trainer(cfg, tmp_path / "run", resume=True, quiet=True)
    assert torch.equal(resumed.agent.bc_data[0], trainer.agent.bc_data[0])
    with pytest.raises(ConfigError, match="init 'scripted'"):
        make_config(overrides={"policy": "master", "init": "scripted",
                                     "sub_policies": {k: "x.pt" for k in ("global", "approach", "tighten")}})
    with pytest.raises(ConfigError, match="demos"):
        make_config(overrides={**overrides, "demos": "scripted"})


def _unscaled(agent, states: np.ndarray, labels_normalised: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """bc_data holds labels in the actor's normalised units; back to torques for :func:`_eq5`."""
    bias, scale = agent.actor.action_bias.numpy(), agent.actor.action_scale.numpy()
    return states, (labels_normalised * scale + bias).astype(np.float32)

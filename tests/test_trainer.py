"""Trainer: reproducible logs, config refusal in one line, exact resume, evaluation aggregates."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.evaluate import evaluate_policy, summarize
from agents.run_config import ConfigError, TrainConfig, config_to_toml, load_train_config, make_config
from agents.trainer import ResumeError, build_trainer

TINY = {"env_id": "Pendulum-v1", "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 0,
        "ddpg": {"learning_starts": 150, "buffer_size": 5000}}


def _rows(path: Path, drop: tuple[str, ...] = ("wall_time_s",)) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def _train(out: Path, steps: int, resume: bool = False, **over) -> dict:
    cfg = make_config(overrides={**TINY, "steps": steps, **over})
    return build_trainer(cfg, out, resume=resume, quiet=True).run()


def test_same_seed_one_worker_identical_logs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    sa, sb = _train(a, 420), _train(b, 420)
    assert sa["env_steps"] == sb["env_steps"] == 420 and sa["updates"] == 270
    assert _rows(a / "episodes.csv") == _rows(b / "episodes.csv")
    assert len(_rows(a / "episodes.csv")) == 2
    assert _rows(a / "eval.csv") == _rows(b / "eval.csv")
    assert [int(r["env_steps"]) for r in _rows(a / "eval.csv")] == [0, 200, 400, 420]  # step 0 = initial policy
    for name in ("config.toml", "config.json", "manifest.json", "agent.pt", "resume.pt", "summary.json"):
        assert (a / name).is_file()
    c = tmp_path / "c"
    _train(c, 420, seed=1, ddpg={"learning_starts": 1000, "buffer_size": 5000})
    assert _rows(c / "episodes.csv") != _rows(a / "episodes.csv")


def test_resume_continues_exactly(tmp_path):
    whole, split = tmp_path / "whole", tmp_path / "split"
    _train(whole, 420)
    _train(split, 250)  # stops mid-episode, after updates have started
    with pytest.raises(ResumeError):
        _train(split, 420)  # the folder holds a run: refused without --resume
    summary = _train(split, 420, resume=True)
    assert summary["env_steps"] == 420 and summary["updates"] == 270
    assert _rows(split / "episodes.csv") == _rows(whole / "episodes.csv")
    a = torch.load(whole / "resume.pt", weights_only=False)["agent"]["actor"]
    b = torch.load(split / "resume.pt", weights_only=False)["agent"]["actor"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ResumeError, match="seed"):
        _train(split, 500, resume=True, seed=3)
    with pytest.raises(ResumeError, match="nothing to resume"):
        _train(tmp_path / "empty", 100, resume=True)


@pytest.mark.parametrize(("text", "needles"), [
    ("workerz = 2\n", ["bad.toml", "unknown key 'workerz'", "allowed:", "workers"]),
    ("workers = 65\n", ["bad.toml", "'workers'", "65", "less than or equal to 64"]),
    ("[ddpg]\ngamma = 1.5\n", ["bad.toml", "'ddpg.gamma'", "1.5", "less than or equal to 1"]),
    ("[ddpg]\ngama = 0.9\n", ["unknown key 'ddpg.gama'", "gamma"]),
    ("algo = \"ppo\"\n", ["'algo'", "'ppo'", "'ddpg', 'dqn' or 'ddqn'"]),
    ("steps = 10\nepisodes = 3\n", ["either steps or episodes"]),
    ("policy = \"master\"\n", ["sub-policy"]),
    ("policy = \"approach\"\ninit = \"imitation\"\n", ["global policy only"]),
    ("steps = = 3\n", ["not valid TOML"]),
])
def test_bad_config_refused_in_one_line(tmp_path, text, needles):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_train_config(path)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def test_config_defaults_and_toml_roundtrip(tmp_path):
    cfg = TrainConfig()
    assert cfg.algo == "ddpg" and cfg.steps == 100_000
    master = TrainConfig(policy="master", sub_policies={"global": "g", "approach": "a", "tighten": "t"})
    assert master.algo == "ddqn" and master.dqn.double
    assert not TrainConfig(policy="master", algo="dqn", sub_policies=master.sub_policies).dqn.double
    with pytest.raises(ValueError):
        TrainConfig(policy="global", algo="ddqn")
    cfg = make_config(overrides={**TINY, "steps": 123, "workers": 3, "seed": 9})
    path = tmp_path / "config.toml"
    path.write_text(config_to_toml(cfg))
    assert load_train_config(path) == cfg
    # a budget on the command line replaces the file's budget
    assert make_config(path, {"episodes": 4}).episodes == 4


class _ScriptedTask(gym.Env):
    """Episode outcome decided by the reset seed: seed % 4 = 0 success, 1 collision, else time-out."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.kind, self.t = seed % 4, 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        done = self.t >= 3
        info = {"success": done and self.kind == 0, "collision": done and self.kind == 1, "physics_fault": False,
                "tool_path_length": 0.5 * self.t * (1 + self.kind), "time_s": 0.1 * self.t}
        terminated = done and self.kind in (0, 1)
        return np.zeros(2, np.float32), 1.0, terminated, done and not terminated, info


class _Zero:
    def predict(self, obs, deterministic=True):
        return np.zeros(1, np.float32), None  # SB3-style tuple is accepted


def test_evaluate_policy_aggregates():
    result = evaluate_policy(_Zero(), _ScriptedTask, episodes=8, seed=0)
    assert result["episodes"] == 8 and len(result["rows"]) == 8
    assert [r["seed"] for r in result["rows"]] == list(range(8))
    assert result["success_rate"] == 0.25 and result["collision_rate"] == 0.25
    assert result["physics_fault_rate"] == 0.0 and result["return_mean"] == 3.0 and result["return_std"] == 0.0
    assert result["path_length_mean"] == pytest.approx(1.5) and result["path_length_std"] == 0.0  # successes only
    assert result["completion_time_mean"] == pytest.approx(0.3)
    none = evaluate_policy(_Zero(), _ScriptedTask, episodes=1, seed=1)  # a collision only
    assert math.isnan(none["path_length_mean"]) and none["success_rate"] == 0.0
    assert summarize([])["episodes"] == 0


def _sim2d_or_skip():
    try:
        import sim2d

        sim2d.make_env("global").close()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"sim2d cannot build its envs yet ({type(exc).__name__}: {exc})")


def test_master_trains_on_frozen_sub_policies(tmp_path):
    """The whole hierarchy path on sim2d: three operation-policy checkpoints, then a DDQN master on them."""
    _sim2d_or_skip()
    paths = {}
    for name in ("global", "approach", "tighten"):
        cfg = make_config(overrides={"policy": name, "steps": 20, "eval_every": 0, "eval_episodes": 0,
                                     "ddpg": {"learning_starts": 1000, "buffer_size": 1000}})
        summary = build_trainer(cfg, tmp_path / name, quiet=True).run()
        assert summary["env_id"].startswith("plmr/")
        paths[name] = summary["agent_checkpoint"]
    cfg = make_config(overrides={"policy": "master", "steps": 15, "eval_every": 0, "eval_episodes": 1,
                                 "sub_policies": paths,
                                 "dqn": {"learning_starts": 8, "batch_size": 8, "buffer_size": 1000}})
    summary = build_trainer(cfg, tmp_path / "master", quiet=True).run()
    assert summary["algo"] == "ddqn" and summary["env_id"] == "plmr/Master-v0" and summary["updates"] > 0
    rows = _rows(tmp_path / "master" / "episodes.csv")
    assert rows and {"success", "collision", "physics_fault"} <= set(rows[0])
    bad = dict(paths, approach=paths["global"])  # a checkpoint of the wrong policy is refused
    cfg = make_config(overrides={"policy": "master", "steps": 5, "sub_policies": bad, "eval_episodes": 0})
    from agents.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="expected 'approach'"):
        build_trainer(cfg, tmp_path / "bad", quiet=True)


def test_two_worker_run_resumes_and_continues_counters(tmp_path):
    out = tmp_path / "w2"
    first = _train(out, 260, workers=2, chunk_size=16, eval_episodes=0, ddpg={"learning_starts": 250, "buffer_size": 5000})
    assert first["env_steps"] == 260 and first["workers"] == 2
    state = torch.load(out / "resume.pt", weights_only=False)["source"]
    assert state["kind"] == "process" and sum(state["worker_steps"]) == 260
    finished = [s for s in state["explorer_states"] if s is not None]
    assert all(s["noise"]["std"] < 0.2 for s in finished)  # decayed std is carried over
    second = _train(out, 420, resume=True, workers=2, chunk_size=16, eval_episodes=0,
                    ddpg={"learning_starts": 250, "buffer_size": 5000})
    assert second["env_steps"] == 420 and second["updates"] > first["updates"]
    rows = _rows(out / "episodes.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    assert {r["worker"] for r in rows} <= {"0", "1"}


def test_train_env_kwargs_reach_the_training_envs_only(tmp_path):
    """A training start distribution (departure A20) must not move the evaluation episodes."""
    cfg = make_config(overrides={"policy": "approach", "interface": "paper", "steps": 5, "eval_every": 0, "eval_episodes": 1,
                                 "train_env_kwargs": {"start_distance": [0.01, 0.02]}})
    trainer = build_trainer(cfg, tmp_path / "run", quiet=True)
    assert trainer.source.env_factory.env_kwargs == {"start_distance": [0.01, 0.02]}
    assert trainer.env_factory.env_kwargs == {}
    assert load_train_config(_written_config(trainer)) == cfg


def _written_config(trainer) -> Path:
    trainer._write_config()
    return trainer.out_dir / "config.toml"


def test_bolt_frame_approach_with_the_adaptive_curriculum_trains_and_logs_its_starts(tmp_path):
    """The bolt-frame config of results/learning (A22-A24) runs end to end: a 3-D twist agent, training
    starts from the curriculum (within its first 1 cm) logged per episode, evaluation from the stand-off."""
    cfg = make_config(overrides={"policy": "approach", "steps": 120, "eval_every": 0, "eval_episodes": 1,
                                 # without proximity (A32) the curriculum's first stage outlasts these 120 steps
                                 "env_kwargs": {"frame": "bolt", "proximity": False},
                                 "train_env_kwargs": {"start_distance": "adaptive"},
                                 "ddpg": {"learning_starts": 50, "reward_scale": 0.01, "gamma": 0.8}})
    trainer = build_trainer(cfg, tmp_path / "run", quiet=True)
    summary = trainer.run()
    assert trainer.agent.action_space.shape == (3,) and summary["updates"] > 0
    starts = [float(r["start_distance"]) for r in _rows(tmp_path / "run" / "episodes.csv")]
    assert starts and all(0.005 <= d <= 0.01 for d in starts)
    assert load_train_config(_written_config(trainer)) == cfg


def test_best_checkpoint_is_the_evaluation_with_the_highest_return(tmp_path):
    """best.pt holds the agent of the best periodic evaluation (its env_steps recorded), agent.pt the last."""
    from agents.checkpoint import load_agent

    summary = _train(tmp_path / "run", 420)
    rows = _rows(tmp_path / "run" / "eval.csv")
    best = max(rows, key=lambda r: float(r["return_mean"]))
    assert summary["best_eval_return"] == pytest.approx(float(best["return_mean"]))
    _, meta = load_agent(summary["best_checkpoint"])
    assert meta["extra"]["env_steps"] == int(best["env_steps"])
    assert load_agent(summary["agent_checkpoint"])[1]["extra"]["env_steps"] == 420

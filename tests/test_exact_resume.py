"""Exact resume at any step with one worker (issue #19 item 4), on sim2d envs.

A run of the global obstacle-avoidance policy is SIGKILLed at several random steps (its checkpoints mostly
fall inside an episode) and resumed with ``plmr train --resume`` each time; it must end with the checkpoint
tensors, episode rows and evaluation rows of the same run uninterrupted. The sim2d envs do not pickle:
mid-episode the resume replays the interrupted episode (:mod:`agents.episode_replay`). Between episodes
what an env hands to the next one (the approach's adaptive start curriculum) is restored as well.
"""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import sim2d  # noqa: F401  (registers the plmr ids)
from agents.episode_replay import RecordingFactory
from agents.run_config import config_to_toml, make_config

STEPS = 360
OVERRIDES = {"policy": "global", "steps": STEPS, "seed": 2, "eval_every": 120, "eval_episodes": 2, "checkpoint_every": 23,
             "save_buffer": True,
             "ddpg": {"learning_starts": 100, "batch_size": 32, "hidden": [32, 32], "action_hidden": 32,
                      "buffer_size": 5000}}
#: ``plmr train`` that SIGKILLs itself when the run has taken $KILL_AT env steps (an exact, real SIGKILL)
KILLER = """
import os, signal, sys
from agents.parallel import InlineSource
kill_at = int(os.environ["KILL_AT"])
poll = InlineSource.poll
def killing_poll(self, max_items, timeout=0.0):
    if self.env_steps >= kill_at:
        os.kill(os.getpid(), signal.SIGKILL)
    return poll(self, max_items, timeout)
InlineSource.poll = killing_poll
from plmr_cli.main import entry
sys.argv = ["plmr", *sys.argv[1:]]
entry()
"""


def _config(tmp_path: Path) -> Path:
    cfg = make_config(None, OVERRIDES)
    path = tmp_path / "run.toml"
    path.write_text(config_to_toml(cfg))
    return path


def _train(cfg: Path, out: Path, *, resume: bool = False, kill_at: int | None = None) -> int:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "KILL_AT": str(kill_at if kill_at is not None else 10**9)}
    args = ["train", "--config", str(cfg), "--out", str(out), "-q", *(["--resume"] if resume else [])]
    return subprocess.run([sys.executable, "-c", KILLER, *args], env=env, timeout=300).returncode


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(fh)]


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    state = torch.load(path, map_location="cpu", weights_only=False)
    flat: dict[str, torch.Tensor] = {}

    def walk(prefix: str, value) -> None:
        if isinstance(value, torch.Tensor):
            flat[prefix] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(f"{prefix}.{i}", v)

    walk("agent", state["agent"])
    return flat


def test_sigkill_at_random_steps_then_resume_matches_uninterrupted(tmp_path):
    cfg = _config(tmp_path)
    full, killed = tmp_path / "full", tmp_path / "killed"
    assert _train(cfg, full) == 0
    rng = np.random.default_rng(19)
    kills = [int(rng.integers(30, 100)), int(rng.integers(130, 230)), int(rng.integers(240, STEPS - 10))]
    resumed_from = []
    for i, kill_at in enumerate(kills):
        assert _train(cfg, killed, resume=i > 0, kill_at=kill_at) == -signal.SIGKILL
        state = torch.load(killed / "resume.pt", map_location="cpu", weights_only=False)
        resumed_from.append((state["counters"]["env_steps"], state["source"]["mid_episode"]))
    assert _train(cfg, killed, resume=True) == 0
    assert _rows(killed / "episodes.csv") == _rows(full / "episodes.csv")
    assert _rows(killed / "eval.csv") == _rows(full / "eval.csv")
    a, b = _tensors(full / "resume.pt"), _tensors(killed / "resume.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert sum(mid for _, mid in resumed_from) >= 2, resumed_from  # the replay path ran


def test_resume_between_episodes_keeps_the_start_curriculum(tmp_path):
    """The approach recipe's training envs carry an adaptive start curriculum from episode to episode."""
    from agents.trainer import build_trainer

    def run(out: Path, steps: int, resume: bool = False) -> None:
        over = {**OVERRIDES, "policy": "approach", "steps": steps, "eval_every": 0, "eval_episodes": 0}
        cfg = make_config("reproductions/recipes/approach.toml", over)
        # no shipped global policy to lead in; without proximity (A32) step 170 falls between two episodes
        cfg = cfg.model_copy(update={"env_kwargs": {"start": "handover", "proximity": False}})
        build_trainer(cfg, out, resume=resume, quiet=True).run()

    whole, split = tmp_path / "whole", tmp_path / "split"
    run(whole, 320)
    run(split, 170)
    state = torch.load(split / "resume.pt", map_location="cpu", weights_only=False)
    assert not state["source"]["mid_episode"] and state["env_replay"]["carry"] is not None
    run(split, 320, resume=True)
    rows = _rows(whole / "episodes.csv")
    assert _rows(split / "episodes.csv") == rows
    assert len({r["start_distance"] for r in rows}) > 10  # the curriculum moved the starts
    a, b = _tensors(whole / "resume.pt"), _tensors(split / "resume.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)


def _factory():
    return gym.make("plmr/LocalApproach-v0", frame="bolt", start="handover", start_distance="adaptive")


class _Factory:  # picklable
    def __call__(self):
        return _factory()


def test_recording_env_pickles_as_its_replay_mid_episode_and_between_episodes():
    import pickle

    factory = RecordingFactory(_Factory())
    env = factory()
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    for episode in range(3):  # some episodes end, one is left open: the curriculum and the generator carry
        for _ in range(int(rng.integers(1, 30))):
            obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            if term or trunc:
                obs, _ = env.reset()  # unseeded: continues from the env's generator
    copy = pickle.loads(pickle.dumps(env))
    actions = [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(150)]
    ends = 0
    for a in actions:
        x, y = env.step(a), copy.step(a)
        assert np.array_equal(x[0], y[0]) and x[1:4] == y[1:4]
        if x[2] or x[3]:
            ends += 1
            if ends == 1:  # between episodes the replay log is the carry and generator state
                copy = pickle.loads(pickle.dumps(copy))
            assert np.array_equal(env.reset()[0], copy.reset()[0])
    assert ends >= 1
    assert env.unwrapped.curriculum.outcomes == copy.unwrapped.curriculum.outcomes


def test_resume_with_two_workers_says_in_one_line_that_it_is_approximate(tmp_path, capsys):
    from agents.trainer import build_trainer

    over = {"env_id": "Pendulum-v1", "workers": 2, "chunk_size": 16, "eval_every": 0, "eval_episodes": 0,
            "checkpoint_every": 0, "ddpg": {"learning_starts": 50, "buffer_size": 2000}}
    build_trainer(make_config(overrides={**over, "steps": 100}), tmp_path / "w2", quiet=True).run()
    capsys.readouterr()
    build_trainer(make_config(overrides={**over, "steps": 150}), tmp_path / "w2", resume=True, quiet=True).run()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "approximate" in err[0] and "workers = 1" in err[0], err

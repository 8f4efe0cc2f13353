"""Seed-batched training (agents.seed_batch, agents.seed_batch_run): K seeds in one process equal K solo runs.

* the batched update (stacked parameters, one batched matmul per layer) against K solo :class:`DDPG`
  updates on the same mini-batches: parameters, targets and Adam moments after N updates, with the input
  normalisation (A14), the critic warm-up (A16) and the reward scale (A24); the batched reference (autograd)
  path against the batched fast path;
* a short ``SeedBatch`` run against the same seeds trained alone: evaluation and episode rows;
* the same seeds batched twice: identical files; a batch interrupted and resumed: the uninterrupted batch;
* ``plmr train --seeds``: bad input in one line, exit 2, nothing written; SIGINT saves every seed, ``--resume``
  then ends as the uninterrupted batch.

The comparisons with the solo runs use a tolerance (``ATOL``): ``bmm`` may round a product differently from
``mm``. On the machine this was written on they came out bit-identical (the tolerance is not needed there).
"""
from __future__ import annotations

import csv
import os
import signal
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.base import Batch, Transition
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from agents.parallel import InlineSource
from agents.replay import ReplayBuffer
from agents.run_config import ConfigError, make_config
from agents.seed_batch import NETS, BatchedDDPG
from agents.seed_batch_run import SeedAgent, SeedBatch, StackedReplay, check_batchable, seed_dir
from agents.trainer import build_trainer

pytestmark = pytest.mark.usefixtures("one_torch_thread")

OBS = gym.spaces.Box(-1.0, 1.0, (25,), np.float32)
BOX = gym.spaces.Box(np.array([-40.0, -20.0, -5.0, -1.0], np.float32), np.array([40.0, 20.0, 5.0, 1.0], np.float32))
ONE = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)  # a one-dimensional action: the one-column products
K, B, N_UPDATES, ATOL = 3, 64, 10, 1e-6
TINY = {"env_id": "Pendulum-v1", "eval_every": 150, "eval_episodes": 1, "checkpoint_every": 0,
        "ddpg": {"learning_starts": 120, "buffer_size": 2000, "hidden": [32, 32], "action_hidden": 32}}
SEEDS = [0, 3]


def _batches(n: int, space: gym.spaces.Box, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    high = torch.from_numpy(space.high)
    for _ in range(n):  # large rewards so the clipping binds on some parameters and not on others
        yield Batch(torch.rand(K, B, 25, generator=g) * 2 - 1, (torch.rand(K, B, high.numel(), generator=g) * 2 - 1) * high,
                    torch.randn(K, B, generator=g) * 5, torch.rand(K, B, 25, generator=g) * 2 - 1,
                    (torch.rand(K, B, generator=g) < 0.1).float())


def _agents(config: DDPGConfig, space: gym.spaces.Box, norm=None) -> list[DDPG]:
    return [DDPG(OBS, space, config, seed=10 + k, obs_norm=norm) for k in range(K)]


def _assert_agents_close(a: DDPG, b: DDPG, atol: float = ATOL) -> None:
    for name in NETS:
        for (pname, p), q in zip(getattr(a, name).named_parameters(), getattr(b, name).parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=0, atol=atol, msg=lambda m: f"{name}.{pname}: {m}")
    sa, sb = a.state_dict(), b.state_dict()
    assert sa["n_updates"] == sb["n_updates"]
    for opt in ("actor_opt", "critic_opt"):
        for i, st in sa[opt]["state"].items():
            assert float(st["step"]) == float(sb[opt]["state"][i]["step"])
            for key in ("exp_avg", "exp_avg_sq"):
                torch.testing.assert_close(st[key], sb[opt]["state"][i][key], rtol=0, atol=atol)


@pytest.mark.parametrize(("space", "config", "obs_norm"), [
    (BOX, DDPGConfig(), False),
    (BOX, DDPGConfig(obs_norm="indicators", actor_warmup_updates=3, reward_scale=0.1), True),
    (ONE, DDPGConfig(l2=0.0), False),
])
def test_batched_update_equals_solo_updates(space, config, obs_norm):
    g = torch.Generator().manual_seed(1)
    norm = (torch.randn(25, generator=g).numpy() * 0.3, (torch.rand(25, generator=g) * 2 + 0.2).numpy()) if obs_norm else None
    solo, learner = _agents(config, space, norm), BatchedDDPG(_agents(config, space, norm))
    for b in _batches(N_UPDATES, space):
        out = learner.update(b)
        for k, agent in enumerate(solo):
            want = agent.update(Batch(*(t[k] for t in b)))
            assert out["critic_loss"][k] == pytest.approx(want["critic_loss"], rel=1e-5)
    learner.sync_all()
    for k in range(K):
        _assert_agents_close(solo[k], learner.agents[k])


@pytest.mark.parametrize("double", [True, False])
def test_batched_dqn_update_equals_solo_updates(double):
    from agents.config import DQNConfig
    from agents.dqn import DQN
    from agents.seed_batch_dqn import BatchedDQN

    master = gym.spaces.Discrete(3, start=-1)
    make = lambda: [DQN(OBS, master, DQNConfig(double=double), seed=20 + k) for k in range(K)]  # noqa: E731
    solo, learner = make(), BatchedDQN(make())
    g = torch.Generator().manual_seed(4)
    for _ in range(N_UPDATES):
        b = Batch(torch.rand(K, B, 25, generator=g) * 2 - 1, torch.randint(-1, 2, (K, B), generator=g),
                  torch.randn(K, B, generator=g) * 5, torch.rand(K, B, 25, generator=g) * 2 - 1,
                  (torch.rand(K, B, generator=g) < 0.1).float())
        out = learner.update(b)
        for k, agent in enumerate(solo):
            assert out["q_loss"][k] == pytest.approx(agent.update(Batch(*(t[k] for t in b)))["q_loss"], rel=1e-5)
    learner.sync_all()
    for k in range(K):
        a, b = solo[k].state_dict(), learner.agents[k].state_dict()
        for net in ("qnet", "qnet_target"):
            for key in a[net]:
                torch.testing.assert_close(a[net][key], b[net][key], rtol=0, atol=ATOL)
        for i, st in a["opt"]["state"].items():
            assert float(st["step"]) == float(b["opt"]["state"][i]["step"]) == N_UPDATES
            torch.testing.assert_close(st["exp_avg_sq"], b["opt"]["state"][i]["exp_avg_sq"], rtol=0, atol=ATOL)


def test_batched_reference_path_equals_batched_fast_path():
    fast = BatchedDDPG(_agents(DDPGConfig(actor_warmup_updates=2), BOX))
    ref = BatchedDDPG(_agents(DDPGConfig(actor_warmup_updates=2, update="reference"), BOX))
    for b in _batches(8, BOX, seed=2):
        out, want = fast.update(b), ref.update(b)
        assert out["critic_loss"] == pytest.approx(want["critic_loss"], rel=1e-5)
        assert out["actor_loss"] == pytest.approx(want["actor_loss"], rel=1e-5, abs=1e-6)
    fast.sync_all()
    ref.sync_all()
    for k in range(K):
        _assert_agents_close(fast.agents[k], ref.agents[k], atol=1e-5)


def test_seed_agent_reads_synced_state_and_loads_back_into_the_stack():
    learner = BatchedDDPG(_agents(DDPGConfig(), BOX))
    view = SeedAgent(learner, 1)
    batches = list(_batches(4, BOX, seed=3))
    for b in batches[:2]:
        learner.update(b)
    state = {k: v for k, v in view.state_dict().items()}  # synced first
    assert state["n_updates"] == 2 and view.seed == 11
    x = np.zeros(25, np.float32)
    assert np.array_equal(view.predict(x), learner.agents[1].predict(x))
    fresh = BatchedDDPG(_agents(DDPGConfig(), BOX))
    for k in range(K):
        SeedAgent(fresh, k).load_state_dict(SeedAgent(learner, k).state_dict())
    for b in batches[2:]:
        learner.update(b)
        fresh.update(b)
    learner.sync_all()
    fresh.sync_all()
    for k in range(K):
        _assert_agents_close(learner.agents[k], fresh.agents[k], atol=0.0)
    with pytest.raises(RuntimeError, match="batched learner"):
        view.update(batches[0])


def test_stacked_replay_draws_what_each_buffer_draws():
    rng = np.random.default_rng(0)
    make = lambda: [ReplayBuffer(3, (2,), 50, seed=s) for s in (5, 6)]  # noqa: E731
    mine, theirs = make(), make()
    for k in range(2):
        for _ in range(40):
            t = Transition(rng.random(3, dtype=np.float32), rng.random(2, dtype=np.float32), float(rng.random()),
                           rng.random(3, dtype=np.float32), bool(rng.random() < 0.2))
            mine[k].add(t)
            theirs[k].add(t)
    stacked = StackedReplay(mine)
    for _ in range(3):
        got = stacked.sample(8)
        for k, b in enumerate(theirs):
            want = b.sample(8)
            for x, y in zip(got, want):
                assert torch.equal(x[k], y)
    mine[0].add(Transition(np.ones(3, np.float32), np.ones(2, np.float32), 2.0, np.ones(3, np.float32), True))
    assert stacked.stacked["rewards"][0, 40] == 2.0  # the buffers write into the stacked storage


def test_batchable_configs():
    cfg = make_config(overrides=TINY)
    check_batchable(cfg, [0, 1])
    for bad, match in [({"workers": 2}, "workers"), ({"ddpg": {"bc_alpha": 1.0}}, "bc_alpha")]:
        with pytest.raises(ConfigError, match=match):
            check_batchable(make_config(overrides={**TINY, **bad}), [0, 1])
    with pytest.raises(ConfigError, match="distinct"):
        check_batchable(cfg, [1, 1])


# ---- whole runs ---------------------------------------------------------------------------------------
def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(fh)]


def _batch(out: Path, steps: int, resume: bool = False) -> list[dict]:
    return SeedBatch.of_seeds(make_config(overrides={**TINY, "steps": steps}), SEEDS, out, resume=resume, quiet=True).run()


def _assert_rows_close(a: list[dict[str, str]], b: list[dict[str, str]], rel: float = 1e-4) -> None:
    assert len(a) == len(b) and [r.keys() for r in a] == [r.keys() for r in b]
    for x, y in zip(a, b):
        for key in x:
            try:
                assert float(x[key]) == pytest.approx(float(y[key]), rel=rel, abs=1e-6, nan_ok=True), key
            except ValueError:
                assert x[key] == y[key], key


@pytest.fixture(scope="module")
def batch_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "run"
    return out, _batch(out, 300)


def test_batch_run_equals_solo_runs(batch_run, tmp_path):
    out, summaries = batch_run
    assert [s["seed"] for s in summaries] == SEEDS and all(s["updates"] == 180 for s in summaries)
    for s in SEEDS:
        solo = tmp_path / f"s{s}"
        build_trainer(make_config(overrides={**TINY, "steps": 300, "seed": s}), solo, quiet=True).run()
        mine = seed_dir(out, s)
        assert sorted(p.name for p in mine.iterdir()) == sorted(p.name for p in solo.iterdir())
        assert len(_rows(mine / "eval.csv")) == 3
        _assert_rows_close(_rows(mine / "eval.csv"), _rows(solo / "eval.csv"))
        _assert_rows_close(_rows(mine / "episodes.csv"), _rows(solo / "episodes.csv"))
        assert (mine / "config.toml").read_text() == (solo / "config.toml").read_text()


def test_batch_rerun_is_identical_and_resume_continues_exactly(batch_run, tmp_path):
    out, _ = batch_run
    split = tmp_path / "split"
    _batch(split, 150)  # stops mid-episode, after updates have started, at an evaluation
    _batch(split, 300, resume=True)
    for s in SEEDS:
        assert _rows(seed_dir(split, s) / "eval.csv") == _rows(seed_dir(out, s) / "eval.csv")
        assert _rows(seed_dir(split, s) / "episodes.csv") == _rows(seed_dir(out, s) / "episodes.csv")
        a = torch.load(seed_dir(out, s) / "resume.pt", weights_only=False)["agent"]
        b = torch.load(seed_dir(split, s) / "resume.pt", weights_only=False)["agent"]
        for net in NETS:
            assert all(torch.equal(a[net][key], b[net][key]) for key in a[net])


def test_a_batch_resumes_only_in_lockstep(batch_run, tmp_path):
    """A seed folder continued on its own is at another env step than its batch: --resume refuses the batch."""
    from agents.trainer import ResumeError

    out = tmp_path / "b"
    _batch(out, 150)
    build_trainer(make_config(overrides={**TINY, "steps": 200, "seed": SEEDS[0]}), seed_dir(out, SEEDS[0]), resume=True,
                  quiet=True).run()  # a solo --resume of one seed of the batch
    with pytest.raises(ResumeError, match=r"different env steps \(s0: 200, s3: 150\)"):
        _batch(out, 300, resume=True)


def test_a_seed_that_reaches_its_episode_budget_leaves_the_batch(tmp_path):
    """A budget in episodes: the seeds end at different env steps, each as it would alone."""
    try:
        import sim2d

        sim2d.make_env("global").close()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"sim2d cannot build its envs ({type(exc).__name__}: {exc})")
    cfg = make_config(overrides={"policy": "global", "episodes": 3, "eval_every": 0, "eval_episodes": 0,
                                 "checkpoint_every": 0, "ddpg": {"learning_starts": 20, "batch_size": 16,
                                                                 "buffer_size": 500}})
    seeds = [1, 2]
    summaries = SeedBatch.of_seeds(cfg, seeds, tmp_path / "batch", quiet=True).run()
    for s, summary in zip(seeds, summaries):
        solo = build_trainer(cfg.model_copy(update={"seed": s}), tmp_path / f"s{s}", quiet=True).run()
        assert (summary["env_steps"], summary["updates"]) == (solo["env_steps"], solo["updates"])
        _assert_rows_close(_rows(seed_dir(tmp_path / "batch", s) / "episodes.csv"), _rows(tmp_path / f"s{s}" / "episodes.csv"))
    assert len({s["env_steps"] for s in summaries}) == 2  # they did end apart


def test_a_master_batch_equals_its_solo_runs(tmp_path):
    """DDQN masters on frozen sub-policies (sim2d), two seeds batched against each alone."""
    try:
        import sim2d

        sim2d.make_env("global").close()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"sim2d cannot build its envs ({type(exc).__name__}: {exc})")
    paths = {}
    for name in ("global", "approach", "tighten"):
        cfg = make_config(overrides={"policy": name, "steps": 5, "eval_every": 0, "eval_episodes": 0,
                                     "ddpg": {"learning_starts": 1000, "buffer_size": 1000}})
        paths[name] = build_trainer(cfg, tmp_path / name, quiet=True).run()["agent_checkpoint"]
    cfg = make_config(overrides={"policy": "master", "steps": 24, "eval_every": 12, "eval_episodes": 1,
                                 "sub_policies": paths, "dqn": {"learning_starts": 8, "batch_size": 8, "buffer_size": 100}})
    summaries = SeedBatch.of_seeds(cfg, [0, 1], tmp_path / "batch", quiet=True).run()
    for s, summary in zip([0, 1], summaries):
        solo = build_trainer(cfg.model_copy(update={"seed": s}), tmp_path / f"m{s}", quiet=True).run()
        assert summary["algo"] == "ddqn" and summary["updates"] == solo["updates"] > 0
        for name in ("episodes.csv", "eval.csv"):
            _assert_rows_close(_rows(seed_dir(tmp_path / "batch", s) / name), _rows(tmp_path / f"m{s}" / name))


# ---- the command line ---------------------------------------------------------------------------------
@pytest.mark.parametrize("args", [["--seeds", "1,x"], ["--seeds", "1,1"], ["--seeds", "0,1", "--seed", "2"],
                                  ["--seeds", "0,1", "--workers", "2"], ["--seeds", ""], ["--seeds", "0,-1"]])
def test_cli_refuses_bad_seed_lists(tmp_path, capsys, args):
    from plmr_cli.main import main

    out = tmp_path / "out"
    assert main(["train", "--steps", "10", "--out", str(out), *args]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("plmr: error:"), lines
    assert not out.exists()


def test_cli_trains_interrupts_and_resumes_a_batch(tmp_path, monkeypatch, capsys):
    from plmr_cli.main import main

    cfg = tmp_path / "tiny.toml"
    cfg.write_text('env_id = "Pendulum-v1"\neval_every = 50\neval_episodes = 1\ncheckpoint_every = 0\n'
                   "[ddpg]\nlearning_starts = 40\nbuffer_size = 500\nhidden = [16, 16]\naction_hidden = 16\n")
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert main(["train", "--config", str(cfg), "--seeds", "4,2", "--steps", "150", "--out", str(whole), "--quiet"]) == 0
    assert sorted(p.name for p in whole.iterdir()) == ["s2", "s4"]
    # SIGINT at env step 70 of the batch: both seeds saved, one line, exit 130; --resume ends as the whole run.
    poll = InlineSource.poll

    def poll_then_signal(self, max_items, timeout=0.0):
        polled = poll(self, max_items, timeout)
        if self.env_steps == 70 and self.seed == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return polled

    monkeypatch.setattr(InlineSource, "poll", poll_then_signal)
    capsys.readouterr()
    assert main(["train", "--config", str(cfg), "--seeds", "4,2", "--steps", "150", "--out", str(split), "--quiet"]) == 130
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--resume" in err, err
    monkeypatch.setattr(InlineSource, "poll", poll)
    assert all((seed_dir(split, s) / "resume.pt").is_file() for s in (2, 4))
    assert main(["train", "--seeds", "4,2", "--steps", "150", "--out", str(split), "--resume", "--quiet"]) == 0
    for s in (2, 4):
        for name in ("episodes.csv", "eval.csv"):
            assert _rows(seed_dir(split, s) / name) == _rows(seed_dir(whole, s) / name), (s, name)

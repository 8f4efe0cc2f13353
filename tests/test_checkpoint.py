"""Seeding, save/load round trips, and refusal of mismatched or damaged checkpoints."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.base import Policy, Transition
from agents.checkpoint import CheckpointError, load_agent, load_meta, load_policy, save_agent
from agents.config import DDPGConfig, DQNConfig
from agents.ddpg import DDPG
from agents.dqn import DQN
from agents.replay import ReplayBuffer

OBS = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
BOX = gym.spaces.Box(np.array([-40.0, -20.0, -5.0], np.float32), np.array([40.0, 20.0, 5.0], np.float32))
MASTER = gym.spaces.Discrete(3, start=-1)
X = np.random.default_rng(0).uniform(-1, 1, (16, 5)).astype(np.float32)


class FakeEnv:
    def __init__(self, obs_space, action_space):
        self.observation_space, self.action_space = obs_space, action_space


def _trained_a_little(agent, action_space, steps=80):
    """Update a few times so weights, targets and optimiser states are non-trivial."""
    buffer = ReplayBuffer.for_spaces(OBS, action_space, 1000, seed=0)
    rng = np.random.default_rng(1)
    action_space.seed(1)
    for _ in range(steps):
        buffer.add(Transition(rng.uniform(-1, 1, 5).astype(np.float32), np.asarray(action_space.sample()),
                              float(rng.normal()), rng.uniform(-1, 1, 5).astype(np.float32), bool(rng.random() < 0.1)))
    for _ in range(10):
        agent.update(buffer.sample(32))
    return agent


def meta_policy(kind):
    return "approach" if kind == "ddpg" else "master"


def _ddpg(seed=1):
    return DDPG(OBS, BOX, DDPGConfig(), seed)


def _ddqn(seed=1):
    return DQN(OBS, MASTER, DQNConfig(), seed)


def test_same_seed_same_initial_predictions():
    np.testing.assert_array_equal(_ddpg(1).predict(X), _ddpg(1).predict(X))
    assert not np.array_equal(_ddpg(1).predict(X), _ddpg(2).predict(X))
    a, b = _ddqn(1), _ddqn(1)
    torch.testing.assert_close(a.qnet(torch.from_numpy(X)), b.qnet(torch.from_numpy(X)), rtol=0, atol=0)


def test_predict_shapes_and_bounds():
    agent = _trained_a_little(_ddpg(), BOX)
    single, batch = agent.predict(X[0]), agent.predict(X)
    assert single.shape == (3,) and single.dtype == np.float32
    assert batch.shape == (16, 3) and np.all(batch >= BOX.low) and np.all(batch <= BOX.high)
    explorer = agent.make_explorer(0)
    for _ in range(20):
        assert BOX.contains(explorer.act(X[0]))
    master = _ddqn()
    assert isinstance(master.predict(X[0]), int) and MASTER.contains(master.predict(X[0]))
    assert set(master.predict(X).tolist()) <= {-1, 0, 1}
    assert isinstance(master, Policy)


@pytest.mark.parametrize("kind", ["ddpg", "ddqn"])
def test_save_load_identical_predictions(tmp_path, kind):
    agent = _trained_a_little(_ddpg(), BOX) if kind == "ddpg" else _trained_a_little(_ddqn(), MASTER)
    space = BOX if kind == "ddpg" else MASTER
    path = save_agent(tmp_path / "a.ckpt", agent, policy=meta_policy(kind),
                      env_id="plmr/Toy-v0", env_kwargs={"difficulty": "low", "sub_policies": {"global": tmp_path / "g.ckpt"}},
                      config=agent.config, extra={"episodes": 3, "x": np.float32(0.5)})
    loaded, meta = load_agent(path, expect_policy=meta_policy(kind), expect_env_id="plmr/Toy-v0",
                              env=FakeEnv(OBS, space))
    assert meta["algo"] == kind and meta["extra"] == {"episodes": 3, "x": 0.5}
    assert meta["env_kwargs"] == {"difficulty": "low", "sub_policies": {"global": str(tmp_path / "g.ckpt")}}
    assert loaded.algo == agent.algo and loaded.n_updates == agent.n_updates
    np.testing.assert_array_equal(np.asarray(loaded.predict(X)), np.asarray(agent.predict(X)))
    # Full state resumes: one more identical update gives identical parameters.
    batch = ReplayBuffer.for_spaces(OBS, space, 10, seed=0)
    for i in range(10):
        batch.add(Transition(X[i], np.asarray(space.sample()), 1.0, X[i + 1], False))
    b = batch.sample(8)
    agent.update(b)
    loaded.update(b)
    np.testing.assert_array_equal(np.asarray(loaded.predict(X)), np.asarray(agent.predict(X)))
    assert isinstance(load_policy(path), Policy)
    assert load_meta(path)["config_hash"] == meta["config_hash"]


def test_mismatched_policy_env_or_spaces_refused(tmp_path):
    path = save_agent(tmp_path / "g.ckpt", _ddpg(), policy="global", env_id="plmr/Global-v0", env_kwargs={},
                      config=DDPGConfig())
    with pytest.raises(CheckpointError, match=r"g\.ckpt.*'global'.*expected 'tightening'"):
        load_agent(path, expect_policy="tightening")
    with pytest.raises(CheckpointError, match=r"g\.ckpt.*'plmr/Global-v0'.*expected 'plmr/Local-v0'"):
        load_agent(path, expect_env_id="plmr/Local-v0")
    half = gym.spaces.Box(BOX.low / 2, BOX.high / 2)
    with pytest.raises(CheckpointError, match=r"g\.ckpt.*action_space"):
        load_agent(path, env=FakeEnv(OBS, half))
    with pytest.raises(CheckpointError, match=r"g\.ckpt.*obs_space"):
        load_agent(path, env=FakeEnv(gym.spaces.Box(-1.0, 1.0, (6,), np.float32), BOX))


def test_missing_truncated_and_corrupt_files_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"nope\.ckpt.*cannot be read"):
        load_agent(tmp_path / "nope.ckpt")
    path = save_agent(tmp_path / "m.ckpt", _ddqn(), policy="master", env_id="plmr/Master-v0", env_kwargs={},
                      config=DQNConfig())
    raw = path.read_bytes()
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match=r"truncated\.ckpt.*truncated or corrupt"):
        load_agent(truncated)
    corrupt = tmp_path / "corrupt.ckpt"
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0xFF
    corrupt.write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match=r"corrupt\.ckpt.*truncated or corrupt"):
        load_agent(corrupt)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state": {}}, foreign)
    with pytest.raises(CheckpointError, match=r"foreign\.ckpt.*not a plmr agent checkpoint"):
        load_agent(foreign)


def test_compressed_checkpoint_loads_the_same_tensors_and_refuses_damage(tmp_path):
    """Shipped policy checkpoints are zlib-compressed (MAGIC_ZLIB): the same payload, bit for bit, and a damaged
    or crafted stream is refused with a one-line CheckpointError, never unpickled."""
    import hashlib
    import zlib

    from agents.checkpoint import MAGIC_ZLIB, _read_payload, write_payload

    plain = save_agent(tmp_path / "m.ckpt", _ddqn(), policy="master", env_id="plmr/Master-v0", env_kwargs={},
                       config=DQNConfig())
    payload = _read_payload(plain)
    packed = write_payload(tmp_path / "z.ckpt", payload, compress=True)
    assert packed.read_bytes().startswith(MAGIC_ZLIB) and packed.stat().st_size < plain.stat().st_size
    again = _read_payload(packed)
    assert again.keys() == payload.keys()
    for name, tensor in payload["state"]["qnet"].items():
        assert torch.equal(again["state"]["qnet"][name], tensor)
    assert load_policy(packed).predict(np.zeros(5, np.float32)) == \
        load_policy(plain).predict(np.zeros(5, np.float32))
    raw = packed.read_bytes()
    flipped = bytearray(raw)
    flipped[-5] ^= 0xFF
    (tmp_path / "flip.ckpt").write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match=r"flip\.ckpt.*truncated or corrupt"):
        load_agent(tmp_path / "flip.ckpt")
    cut = zlib.compress(b"x" * 100)[:-4]  # a valid digest over a cut stream
    (tmp_path / "cut.ckpt").write_bytes(MAGIC_ZLIB + hashlib.sha256(cut).digest() + cut)
    with pytest.raises(CheckpointError, match=r"cut\.ckpt.*(cannot be decompressed|cut short)"):
        load_agent(tmp_path / "cut.ckpt")


def test_format_version_mismatch_refused(tmp_path, monkeypatch):
    import agents.checkpoint as ckpt

    monkeypatch.setattr(ckpt, "FORMAT_VERSION", 999)
    path = save_agent(tmp_path / "future.ckpt", _ddqn(), policy="master", env_id="E", env_kwargs={}, config=DQNConfig())
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match=r"future\.ckpt.*format_version 999"):
        load_agent(path)


def test_replay_state_round_trip_continues_identically():
    buffer = ReplayBuffer.for_spaces(OBS, MASTER, 50, seed=3)
    for i in range(70):  # wraps around the ring
        buffer.add(Transition(X[i % 16], np.asarray(i % 3 - 1), float(i), X[(i + 1) % 16], i % 7 == 0))
    assert len(buffer) == 50 and buffer.sample(4).actions.dtype == torch.int64
    state = buffer.state_dict()
    other = ReplayBuffer.for_spaces(OBS, MASTER, 50, seed=0)
    other.load_state_dict(state)
    for x, y in zip(buffer.sample(8), other.sample(8)):
        torch.testing.assert_close(x, y, rtol=0, atol=0)


@pytest.mark.parametrize("kind", ["ddpg", "ddqn"])
def test_explorer_state_round_trip_continues_identically(kind):
    agent = _ddpg() if kind == "ddpg" else _ddqn()
    explorer = agent.make_explorer(5)
    for x in X[:4]:
        explorer.act(x)
    state = torch.load(_to_bytes(explorer.state_dict()), weights_only=True)  # plain types only
    expected = [np.asarray(explorer.act(x)) for x in X]
    other = agent.make_explorer(123)
    other.load_state_dict(state)
    np.testing.assert_array_equal(np.stack([np.asarray(other.act(x)) for x in X]), np.stack(expected))


def _to_bytes(obj):
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    buf.seek(0)
    return buf

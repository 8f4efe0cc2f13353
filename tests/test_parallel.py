"""APCE experience sources: determinism of the in-process worker, delivery and broadcasts of processes."""
from __future__ import annotations

import functools
import time

import gymnasium as gym
import numpy as np
import pytest

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from agents.parallel import InlineSource, ProcessSource, WorkerError, episode_seed, worker_seeds

pendulum = functools.partial(gym.make, "Pendulum-v1")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _agent(**cfg) -> DDPG:
    env = pendulum()
    return DDPG(env.observation_space, env.action_space, DDPGConfig(**cfg), seed=0)


def _collect(source: InlineSource, n: int) -> list:
    return source.poll(n).transitions


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(x.obs, y.obs) and np.array_equal(x.action, y.action) and x.reward == y.reward
        and np.array_equal(x.next_obs, y.next_obs) and x.terminated == y.terminated
        for x, y in zip(a, b)
    )


def test_seeds_are_distinct_and_stable():
    seeds = worker_seeds(0, 4)
    assert len({s.explorer for s in seeds}) == 4 and len({s.env for s in seeds}) == 4
    assert seeds == worker_seeds(0, 4)
    assert worker_seeds(0, 4, generation=1) != seeds
    assert episode_seed(5, 0) != episode_seed(5, 1) and episode_seed(5, 1) == episode_seed(5, 1)


def test_inline_same_seed_same_transitions():
    agent = _agent()
    runs = []
    for seed in (3, 3, 4):
        source = InlineSource(pendulum, agent, seed)
        source.start(agent.actor_state())
        polled = source.poll(450)
        runs.append(polled)
        source.close()
        assert source.env_steps == 450
    assert _same(runs[0].transitions, runs[1].transitions)
    assert not _same(runs[0].transitions, runs[2].transitions)
    # Pendulum truncates at 200 steps: two finished episodes, bootstrapping kept (terminated False)
    assert [e.length for e in runs[0].episodes] == [200, 200]
    assert not any(t.terminated for t in runs[0].transitions)
    assert runs[0].episodes[0].episode_return == pytest.approx(sum(t.reward for t in runs[0].transitions[:200]))


def test_inline_state_dict_resumes_exactly_mid_episode():
    agent = _agent()
    whole = InlineSource(pendulum, agent, 1)
    whole.start(agent.actor_state())
    reference = _collect(whole, 330)
    first = InlineSource(pendulum, agent, 1)
    first.start(agent.actor_state())
    head = _collect(first, 250)  # mid-episode: the env is pickled into the state
    state = first.state_dict()
    first.close()
    second = InlineSource(pendulum, agent, 1)
    second.load_state_dict(state)
    second.start(agent.actor_state())
    tail = _collect(second, 80)
    assert _same(head + tail, reference)
    assert second.env_steps == 330


def test_process_source_two_workers_deliver_and_take_broadcasts():
    agent = _agent(ou_std=0.0)  # no noise: actions are exactly the actor's
    source = ProcessSource(pendulum, agent, workers=2, seed=0, chunk_size=16)
    source.start(agent.actor_state())
    try:
        deadline = time.monotonic() + 60
        while min(source.worker_steps) == 0 or source.env_steps < 64:
            assert time.monotonic() < deadline, "workers delivered nothing"
            polled = source.poll(64, timeout=0.5)
            assert len(polled.transitions) <= 64
        assert any(np.abs(t.action).max() > 0 for t in polled.transitions)
        # Broadcast an actor whose output layer is zero: every later action must be exactly 0.
        state = agent.actor_state()
        last_w, last_b = [k for k in state if k.startswith("body.")][-2:]
        state[last_w].zero_()
        state[last_b].zero_()
        source.broadcast(state)
        before = list(source.worker_steps)
        zeros_in_a_row = 0
        while zeros_in_a_row < 200 or any(a <= b for a, b in zip(source.worker_steps, before)):
            assert time.monotonic() < deadline, "broadcast never reached the workers"
            for t in source.poll(64, timeout=0.5).transitions:
                zeros_in_a_row = zeros_in_a_row + 1 if not np.any(t.action) else 0
        assert source.env_steps == sum(source.worker_steps)
        procs = list(source._procs)
    finally:
        source.close()
    assert all(not p.is_alive() for p in procs)
    source.close()  # idempotent


def _broken_env() -> gym.Env:
    raise RuntimeError("this env cannot be built")


def test_worker_failure_is_reported():
    agent = _agent()
    source = ProcessSource(_broken_env, agent, workers=1, seed=0)
    source.start()
    try:
        with pytest.raises(WorkerError, match="cannot be built"):
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                source.poll(8, timeout=0.5)
    finally:
        source.close()


def test_poll_before_start_is_an_error():
    agent = _agent()
    with pytest.raises(RuntimeError):
        InlineSource(pendulum, agent, 0).poll(1)

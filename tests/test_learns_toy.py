"""Each algorithm learns a tiny toy task within a few thousand steps (a cheap proof that it learns).

The loop is the trainer's in miniature: explorer.act -> env.step -> buffer.add -> agent.update, with
fresh actor parameters pushed to the explorer after every update. Thresholds are set so that the random
policy does not reach them (asserted too), so the tests can fail.
"""
from __future__ import annotations


import gymnasium as gym
import numpy as np
import pytest

from agents.base import Transition
from agents.config import DDPGConfig, DQNConfig
from agents.ddpg import DDPG
from agents.dqn import DQN
from agents.replay import ReplayBuffer


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class PointMass1D(gym.Env):
    """Move a point on [-1, 1] to 0. obs (x,), action a in [-2, 2], x <- clip(x + 0.25 a, -1, 1).

    Reward -|x'|, 8 steps then truncation (no termination), start x ~ U(-1, 1). Optimal return about
    -0.15 (one or two steps to reach 0); doing nothing gets about -4.4, a uniform-random policy -4.4.
    """

    HORIZON = 8

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        self.t = 0
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.25 * float(np.asarray(action).reshape(-1)[0]), -1.0, 1.0))
        self.t += 1
        return np.array([self.x], np.float32), -abs(self.x), False, self.t >= self.HORIZON, {}


class Chain(gym.Env):
    """A 6-state chain, one-hot obs, actions Discrete(3, start=-1) = move left / stay / move right.

    Reward = progress (+1 right, -1 left, 0 at a wall) - 0.05 per step, +1 and termination on reaching
    the right end; truncation after 10 steps. Optimal return 5*0.95 + 1 = 5.75; uniform-random about 1.5.
    The start=-1 action space exercises the master's {-1, 0, 1} index mapping.
    """

    N = 6
    HORIZON = 10

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.N,), np.float32)
        self.action_space = gym.spaces.Discrete(3, start=-1)

    def _obs(self):
        o = np.zeros(self.N, np.float32)
        o[self.pos] = 1.0
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        assert self.action_space.contains(action), action
        new = int(np.clip(self.pos + int(action), 0, self.N - 1))
        reward = (new - self.pos) - 0.05
        self.pos, self.t = new, self.t + 1
        done = self.pos == self.N - 1
        if done:
            reward += 1.0
        return self._obs(), reward, done, (not done) and self.t >= self.HORIZON, {}


def evaluate(env: gym.Env, act, episodes: int, seed: int) -> float:
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def train(env: gym.Env, agent, buffer: ReplayBuffer, steps: int, learning_starts: int, batch_size: int, seed: int) -> None:
    explorer = agent.make_explorer(seed)
    obs, _ = env.reset(seed=seed)
    explorer.reset()
    for step in range(steps):
        action = explorer.act(obs)
        next_obs, r, term, trunc, _ = env.step(action)
        buffer.add(Transition(obs, np.asarray(action), float(r), next_obs, bool(term)))
        obs = next_obs
        if term or trunc:
            obs, _ = env.reset()
            explorer.reset()
        if step >= learning_starts:
            agent.update(buffer.sample(batch_size))
            explorer.load_actor_state(agent.actor_state())


def test_ddpg_learns_point_mass():
    env = PointMass1D()
    # Paper lr/gamma/tau/clipping/L2/OU; only the warmup is shortened for a 2500-step budget.
    config = DDPGConfig(learning_starts=200, buffer_size=10_000)
    agent = DDPG(env.observation_space, env.action_space, config, seed=0)
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, config.buffer_size, seed=0)
    rng = np.random.default_rng(0)
    random_return = evaluate(env, lambda o: rng.uniform(-2, 2, 1).astype(np.float32), 50, seed=1000)
    untrained = evaluate(env, agent.predict, 50, seed=1000)
    train(env, agent, buffer, steps=1200, learning_starts=config.learning_starts, batch_size=config.batch_size, seed=0)
    learned = evaluate(env, agent.predict, 50, seed=1000)
    threshold = -1.5
    assert random_return < threshold, random_return
    assert untrained < threshold, untrained
    assert learned > threshold, (learned, random_return)


@pytest.mark.parametrize("double", [False, True], ids=["dqn", "ddqn"])
def test_dqn_learns_chain(double):
    env = Chain()
    config = DQNConfig(double=double, learning_starts=200, buffer_size=10_000)
    agent = DQN(env.observation_space, env.action_space, config, seed=0)
    assert agent.algo == ("ddqn" if double else "dqn")
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, config.buffer_size, seed=0)
    rng = np.random.default_rng(0)
    random_return = evaluate(env, lambda o: int(rng.integers(-1, 2)), 50, seed=1000)
    untrained = evaluate(env, agent.predict, 5, seed=1000)
    train(env, agent, buffer, steps=800, learning_starts=config.learning_starts, batch_size=config.batch_size, seed=0)
    learned = evaluate(env, agent.predict, 5, seed=1000)
    threshold = 5.0
    assert random_return < threshold, random_return
    assert untrained < threshold, untrained
    assert learned > threshold, (learned, random_return)

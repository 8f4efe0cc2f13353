"""Exact mid-episode resume by replay: an env is rebuilt where it was by replaying its episode.

The sim2d envs do not pickle (pymunk's cffi handles, and Chipmunk's warm-start impulses would not survive a
pickle anyway). Their episodes are deterministic functions of what their reset draws from and of the
actions taken since, and the envs are built so that an env reset again gives the numbers of a fresh one
(``tests/test_sim_determinism.py``). So :class:`RecordingEnv` records, for the current episode:

* the env's *carry state* (``env.unwrapped.carry_state()`` when it has one: what one episode hands to the
  next, e.g. an adaptive start curriculum, :meth:`sim2d.envs.PlanarLineEnv.carry_state`), before the reset;
* the state of the env's generator (``env.unwrapped.np_random.bit_generator.state``) before the reset, and
  the reset's ``seed`` and ``options`` (a seeded reset re-seeds anyway; an unseeded one continues from it);
* every action passed to ``step`` since;
* a digest of the last observation, to check the replay.

Pickling a :class:`RecordingEnv` stores that log and the (picklable) env factory instead of the env;
unpickling builds a new env, restores the carry and generator states, resets it the same way and replays the
actions (numpy's and torch's global generators are put back afterwards, so the replay draws nothing from the
caller's). :class:`agents.parallel.InlineSource` pickles its env mid-episode, so with a
:class:`RecordingFactory` as its env factory (the trainer sets one, ``workers = 1``) a resume continues the
interrupted episode exactly. Between episodes the source builds a new env instead: ``RecordingFactory.pending``
then hands it the carry and generator states (:meth:`RecordingEnv.replay_log` at a boundary has no reset).
"""
from __future__ import annotations

import copy
import hashlib
import pickle
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np


class ReplayMismatch(RuntimeError):
    """The replayed episode did not reach the recorded observation."""


def _digest(obs: Any) -> str:
    arr = np.ascontiguousarray(np.asarray(obs))
    return hashlib.sha256(str(arr.dtype).encode() + str(arr.shape).encode() + arr.tobytes()).hexdigest()


def _carry(env: gym.Env) -> bytes | None:
    get = getattr(env.unwrapped, "carry_state", None)
    return pickle.dumps(get()) if callable(get) else None  # pickled: a copy that later steps cannot change


def _rng_state(env: gym.Env) -> dict[str, Any] | None:
    rng = getattr(env.unwrapped, "_np_random", None)
    return copy.deepcopy(rng.bit_generator.state) if rng is not None else None


def _restore(env: gym.Env, carry: bytes | None, rng_state: dict[str, Any] | None) -> None:
    if carry is not None:
        load = getattr(env.unwrapped, "load_carry_state", None)
        if not callable(load):
            raise ReplayMismatch(f"{type(env.unwrapped).__name__} recorded a carry state but cannot load one")
        load(pickle.loads(carry))
    if rng_state is not None:
        bit_generator = getattr(np.random, rng_state["bit_generator"])()
        bit_generator.state = rng_state
        env.unwrapped.np_random = np.random.Generator(bit_generator)


class RecordingEnv(gym.Wrapper):
    """Passes everything through unchanged and records what a replay of the current episode needs."""

    def __init__(self, env: gym.Env, factory: RecordingFactory) -> None:
        super().__init__(env)
        self._factory = factory
        self._log: dict[str, Any] | None = None  #: the current episode's log; None between episodes

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        log = {"carry": _carry(self.env), "rng": _rng_state(self.env),
               "reset": {"seed": seed, "options": copy.deepcopy(options)}, "actions": [], "obs": None}
        obs, info = self.env.reset(seed=seed, options=options)
        log["obs"] = _digest(obs)
        self._log = log
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        if self._log is not None:
            self._log["actions"].append(copy.deepcopy(action))
            self._log["obs"] = _digest(out[0])
            if out[2] or out[3]:
                self._log = None  # the episode is over: the next one starts from the env's state now
        return out

    def replay_log(self) -> dict[str, Any]:
        """The log of the current episode, or between episodes the env's carry and generator states now."""
        if self._log is not None:
            return {**self._log, "actions": list(self._log["actions"])}
        return {"carry": _carry(self.env), "rng": _rng_state(self.env), "reset": None, "actions": [], "obs": None}

    def replay(self, log: dict[str, Any]) -> None:
        """Bring this (new) env to where the env that recorded ``log`` was; global generators untouched."""
        np_state = np.random.get_state()
        torch = sys.modules.get("torch")
        torch_state = torch.get_rng_state() if torch is not None else None
        try:
            _restore(self.env, log["carry"], log["rng"])
            if log["reset"] is None:
                return
            self.reset(**log["reset"])
            for action in log["actions"]:
                self.step(copy.deepcopy(action))
        finally:
            np.random.set_state(np_state)
            if torch is not None:
                torch.set_rng_state(torch_state)
        got = self._log["obs"] if self._log is not None else None
        if got != log["obs"]:
            raise ReplayMismatch(f"replaying {len(log['actions'])} actions did not reach the recorded observation")

    def __reduce__(self):
        try:
            pickle.dumps(self._factory)
        except Exception:  # noqa: BLE001 - an unpicklable factory: pickle the env itself, if it can be
            return (_identity, (self.env,))
        return (_rebuild, (self._factory, self.replay_log()))


def _identity(env: gym.Env) -> gym.Env:
    return env


def _rebuild(factory: RecordingFactory, log: dict[str, Any]) -> RecordingEnv:
    factory.pending = log
    return factory()


class RecordingFactory:
    """Wraps an env factory: every env it builds is a :class:`RecordingEnv`; the first one built after
    ``pending`` is set replays that log (:meth:`RecordingEnv.replay_log`). Other attributes are the
    wrapped factory's."""

    def __init__(self, factory: Callable[[], gym.Env]) -> None:
        self.factory = factory
        self.pending: dict[str, Any] | None = None

    def __call__(self) -> RecordingEnv:
        log, self.pending = self.pending, None
        env = RecordingEnv(self.factory(), self)
        if log is not None:
            try:
                env.replay(log)
            except ReplayMismatch as exc:
                print(f"resume: {exc}; the run continues from the replayed state and is no longer exact",
                      file=sys.stderr, flush=True)
        return env

    def __getattr__(self, name: str) -> Any:
        if name in ("factory", "pending") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.factory, name)

    def __getstate__(self) -> dict[str, Any]:
        return {"factory": self.factory, "pending": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

"""The asynchronous parallel computing environment (APCE) of Sect. 2.2.2.

"When training an agent using parallel computing, the algorithm sends copies of the agent and the
environment to each parallel worker. Each worker simulates the agent's activity in the environment and
sends its experiential data back to the master agent. The master agent learns from the data sent by the
worker and sends updated policy parameters back to the worker."

The learner side sees only :class:`ExperienceSource`::

    source.start(agent.actor_state())
    while training:
        polled = source.poll(max_items=64, timeout=0.05)  # whatever any worker has sent, never waits for all
        buffer.add_many(polled.transitions); log(polled.episodes)
        ...gradient updates...
        source.broadcast(agent.actor_state())             # latest-wins: a slow worker skips stale versions
    source.close()

Two implementations:

* :class:`InlineSource` — one worker in the learner's process; ``poll(k)`` steps the env exactly ``k``
  times, so a run is a pure function of its seed (same seed -> same transitions, same numbers) and
  can be checkpointed and resumed exactly (:meth:`InlineSource.state_dict`).
* :class:`ProcessSource` — N ``multiprocessing`` workers (``forkserver`` with torch preloaded, else
  ``spawn``; never a plain ``fork`` of the threaded learner), each with its own env built from a *picklable* env factory and its own
  :class:`~agents.base.Explorer` from ``agent.make_explorer(seed_i)`` (pickled to the worker: "copies
  of the agent and the environment"). Workers run ``torch.set_num_threads(1)``, stream transitions in
  chunks (one pickled set of stacked arrays per chunk, never per step) over one bounded queue, and
  read fresh actor parameters from a shared-memory block with a version counter (the learner writes
  it under a lock; a worker copies it when the version changed; latest wins, no backlog). The bounded
  queue throttles workers that run ahead of the learner instead of growing memory without limit.

Seeds: worker ``i`` gets explorer and env seeds from ``numpy.random.SeedSequence(seed).spawn(n)[i]``,
and its ``e``-th episode is reset with :func:`episode_seed` ``(env_seed_i, e)``, so episodes do not
depend on when a worker was scheduled.

**A Ray backend** (``pip install 'plmr[ray]'``; not a dependency) implements the same four methods
without touching any algorithm code: make each worker a ``@ray.remote`` actor class holding the
env (from the same picklable factory) and the explorer, with a method ``collect(n, params_ref)`` that
loads ``params_ref`` if it is newer and returns one packed chunk (:func:`pack_chunk`) plus the
finished :class:`EpisodeRecord` s; ``start`` creates the actors and launches one ``collect`` per
actor; ``poll`` calls ``ray.wait(pending, num_returns=1, timeout=timeout)``, unpacks whatever finished
and immediately relaunches ``collect`` on those actors only (so the learner never waits for the
slowest); ``broadcast`` does ``ray.put(actor_state)`` once and hands the ``ObjectRef`` to the next
``collect`` calls; ``close`` kills the actors. Workers on other machines then need only the
picklable env factory and the explorer, exactly what :class:`ProcessSource` already sends.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import pickle
import queue
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from agents.base import Explorer, OffPolicyAgent, Transition

EnvFactory = Callable[[], gym.Env]  #: builds one env; must be picklable for ProcessSource


# --------------------------------------------------------------------------------------------------
# Records, seeds, env-action conversion
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeRecord:
    """One finished training episode, as reported by the worker that ran it."""

    worker: int  #: worker id (0..N-1)
    episode: int  #: worker-local episode index (also decides the reset seed)
    episode_return: float  #: undiscounted sum of rewards
    length: int  #: control steps
    success: bool  #: info["success"] of the last step (False if the env does not report it)
    collision: bool  #: info["collision"] of the last step
    physics_fault: bool  #: info["physics_fault"] of the last step
    tool_path_length: float  #: m, cumulative end-tool path (NaN if the env does not report it)
    time_s: float  #: s, simulated episode time (NaN if the env does not report it)
    terminated: bool  #: True for a real termination, False for a time-limit truncation
    start_distance: float = float("nan")  #: m, info["start_distance"] of the last step (the approach env's start)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class Polled(NamedTuple):
    """What one :meth:`ExperienceSource.poll` returns."""

    transitions: list[Transition]
    episodes: list[EpisodeRecord]


class WorkerSeeds(NamedTuple):
    explorer: int  #: seed handed to ``agent.make_explorer``
    env: int  #: base of the per-episode reset seeds


def worker_seeds(seed: int, n: int, generation: int = 0) -> list[WorkerSeeds]:
    """Independent explorer/env seeds for ``n`` workers from the run seed (``SeedSequence.spawn``).

    ``generation`` > 0 gives fresh, still deterministic, seeds for workers restarted on resume.
    """
    root = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(generation),) if generation else ())
    out = []
    for child in root.spawn(n):
        a, b = child.generate_state(2, dtype=np.uint32)
        out.append(WorkerSeeds(int(a), int(b)))
    return out


def episode_seed(env_seed: int, episode: int) -> int:
    """The ``reset(seed=...)`` of a worker's ``episode``-th episode."""
    return int(np.random.SeedSequence(entropy=(int(env_seed), int(episode))).generate_state(1, np.uint32)[0])


def to_env_action(space: gym.Space, action: Any) -> Any:
    """An agent's action in the form ``env.step`` expects (a Python int for ``Discrete``)."""
    if isinstance(space, gym.spaces.Discrete):
        return int(np.asarray(action).reshape(-1)[0])
    return np.asarray(action, dtype=space.dtype).reshape(space.shape)


def _info_bool(info: dict[str, Any], key: str) -> bool:
    return bool(info.get(key, False))


def _info_float(info: dict[str, Any], key: str) -> float:
    value = info.get(key)
    return float(value) if value is not None else math.nan


class Rollout:
    """Steps one env with one explorer, episode after episode (shared by every source and worker)."""

    def __init__(self, env: gym.Env, explorer: Explorer, worker: int, env_seed: int, episode: int = 0) -> None:
        self.env = env
        self.explorer = explorer
        self.worker = worker
        self.env_seed = env_seed
        self.episode = episode  #: index of the current (or next) episode
        self.obs: np.ndarray | None = None  #: None between episodes
        self.ep_return = 0.0
        self.ep_length = 0

    def _begin(self) -> None:
        self.obs, _ = self.env.reset(seed=episode_seed(self.env_seed, self.episode))
        self.explorer.reset()
        self.ep_return = 0.0
        self.ep_length = 0

    def step(self) -> tuple[Transition, EpisodeRecord | None]:
        if self.obs is None:
            self._begin()
        obs = self.obs
        action = np.asarray(self.explorer.act(obs))
        next_obs, reward, terminated, truncated, info = self.env.step(to_env_action(self.env.action_space, action))
        reward = float(reward)
        transition = Transition(obs, action, reward, next_obs, bool(terminated))
        self.ep_return += reward
        self.ep_length += 1
        record = None
        if terminated or truncated:
            record = EpisodeRecord(
                worker=self.worker,
                episode=self.episode,
                episode_return=self.ep_return,
                length=self.ep_length,
                success=_info_bool(info, "success"),
                collision=_info_bool(info, "collision"),
                physics_fault=_info_bool(info, "physics_fault"),
                tool_path_length=_info_float(info, "tool_path_length"),
                time_s=_info_float(info, "time_s"),
                terminated=bool(terminated),
                start_distance=_info_float(info, "start_distance"),
            )
            self.episode += 1
            self.obs = None
        else:
            self.obs = next_obs
        return transition, record


# --------------------------------------------------------------------------------------------------
# Chunk packing (one pickle per chunk, not per step)
# --------------------------------------------------------------------------------------------------
def pack_chunk(transitions: list[Transition]) -> tuple[np.ndarray, ...]:
    """Stack transitions into five arrays (obs, actions, rewards, next_obs, terminated)."""
    return (
        np.stack([t.obs for t in transitions]),
        np.stack([np.asarray(t.action) for t in transitions]),
        np.fromiter((t.reward for t in transitions), dtype=np.float64, count=len(transitions)),
        np.stack([t.next_obs for t in transitions]),
        np.fromiter((t.terminated for t in transitions), dtype=bool, count=len(transitions)),
    )


def unpack_chunk(chunk: tuple[np.ndarray, ...], start: int = 0, stop: int | None = None) -> list[Transition]:
    obs, actions, rewards, next_obs, term = chunk
    stop = len(rewards) if stop is None else stop
    return [
        Transition(obs[i], actions[i], float(rewards[i]), next_obs[i], bool(term[i])) for i in range(start, stop)
    ]


# --------------------------------------------------------------------------------------------------
# The interface
# --------------------------------------------------------------------------------------------------
class ExperienceSource(ABC):
    """Where the learner gets experience from; the worker/learner boundary of the APCE."""

    #: transitions delivered to the learner so far (by :meth:`poll`)
    env_steps: int = 0

    @abstractmethod
    def start(self, actor_state: dict[str, torch.Tensor] | None = None) -> None:
        """Build envs and explorers and begin collecting, acting with ``actor_state`` if given."""

    @abstractmethod
    def poll(self, max_items: int, timeout: float = 0.0) -> Polled:
        """Up to ``max_items`` transitions (and the episodes they finished) available now.

        Waits at most ``timeout`` seconds for the first item; never waits for a particular worker.
        """

    @abstractmethod
    def broadcast(self, actor_state: dict[str, torch.Tensor]) -> None:
        """Hand fresh actor parameters to every worker (latest wins)."""

    @abstractmethod
    def close(self) -> None:
        """Stop the workers and release their resources (idempotent)."""

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint needs to continue collecting (see each implementation)."""
        return {"env_steps": self.env_steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; call before :meth:`start`."""
        self.env_steps = int(state["env_steps"])

    @property
    def num_workers(self) -> int:
        return 1

    def __enter__(self) -> ExperienceSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InlineSource(ExperienceSource):
    """One worker in the learner's process; fully deterministic for a given seed.

    ``poll(k)`` steps the env exactly ``k`` times (``timeout`` is ignored), so the interleaving of
    acting and learning depends only on counts, never on timing.
    """

    def __init__(self, env_factory: EnvFactory, agent: OffPolicyAgent, seed: int) -> None:
        self.env_factory = env_factory
        self.agent = agent
        self.seed = int(seed)
        self.env_steps = 0
        self.rollout: Rollout | None = None
        self._restore: dict[str, Any] | None = None
        self.dropped_partial_episodes = 0

    def start(self, actor_state: dict[str, torch.Tensor] | None = None) -> None:
        seeds = worker_seeds(self.seed, 1)[0]
        env = self.env_factory()
        restore = self._restore
        if restore is not None:
            explorer = pickle.loads(restore["explorer"])
            rollout = Rollout(env, explorer, 0, seeds.env, episode=int(restore["episode"]))
            if restore.get("mid_episode"):
                if restore.get("env") is not None:
                    rollout.env.close()
                    rollout.env = pickle.loads(restore["env"])
                    rollout.obs = restore["obs"]
                    rollout.ep_return = float(restore["ep_return"])
                    rollout.ep_length = int(restore["ep_length"])
                else:  # the env could not be pickled: the partial episode is lost, a new one starts
                    rollout.episode += 1
                    self.dropped_partial_episodes += 1
        else:
            explorer = self.agent.make_explorer(seeds.explorer)
            rollout = Rollout(env, explorer, 0, seeds.env)
        if actor_state is not None and restore is None:
            explorer.load_actor_state(actor_state)
        self.rollout = rollout

    def poll(self, max_items: int, timeout: float = 0.0) -> Polled:
        if self.rollout is None:
            raise RuntimeError("InlineSource.poll() before start()")
        transitions: list[Transition] = []
        episodes: list[EpisodeRecord] = []
        for _ in range(max_items):
            transition, record = self.rollout.step()
            transitions.append(transition)
            if record is not None:
                episodes.append(record)
        self.env_steps += len(transitions)
        return Polled(transitions, episodes)

    def broadcast(self, actor_state: dict[str, torch.Tensor]) -> None:
        if self.rollout is not None:
            self.rollout.explorer.load_actor_state(actor_state)

    def close(self) -> None:
        if self.rollout is not None:
            self.rollout.env.close()
            self.rollout = None

    @property
    def at_episode_boundary(self) -> bool:
        return self.rollout is None or self.rollout.obs is None

    def state_dict(self) -> dict[str, Any]:
        """Explorer (pickled, with its noise and RNG state), episode counters and, mid-episode, the env.

        The env is pickled when possible (pymunk spaces and Gymnasium's classic-control envs pickle),
        which makes a resume exact even mid-episode; if it does not pickle, resuming starts a fresh
        episode instead (counted in ``dropped_partial_episodes``).
        """
        r = self.rollout
        if r is None:
            raise RuntimeError("InlineSource.state_dict() before start()")
        mid = r.obs is not None
        env_bytes = None
        if mid:
            try:
                env_bytes = pickle.dumps(r.env)
            except Exception:  # noqa: BLE001 - any pickling failure means "not restorable"
                env_bytes = None
        return {
            "kind": "inline",
            "env_steps": self.env_steps,
            "episode": r.episode,
            "explorer": pickle.dumps(r.explorer),
            "mid_episode": mid,
            "env": env_bytes,
            "obs": r.obs,
            "ep_return": r.ep_return,
            "ep_length": r.ep_length,
            "dropped_partial_episodes": self.dropped_partial_episodes,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("kind") != "inline":
            raise ValueError(f"not an InlineSource state (kind={state.get('kind')!r})")
        self.env_steps = int(state["env_steps"])
        self.dropped_partial_episodes = int(state.get("dropped_partial_episodes", 0))
        self._restore = state


# --------------------------------------------------------------------------------------------------
# Process workers
# --------------------------------------------------------------------------------------------------
class SharedParams:
    """A shared-memory copy of a state_dict with a version counter (latest-wins broadcast)."""

    def __init__(self, ctx: Any, template: dict[str, torch.Tensor]) -> None:
        layout = []
        offset = 0
        for key, tensor in template.items():
            arr = tensor.detach().cpu().numpy()
            offset = (offset + 7) // 8 * 8  # 8-byte alignment for every dtype we meet
            layout.append((key, arr.shape, arr.dtype.str, offset, arr.size))
            offset += arr.nbytes
        self.layout = layout
        self.buffer = ctx.RawArray("B", max(offset, 1))
        self.lock = ctx.Lock()
        self.version = ctx.RawValue("q", 0)

    def _views(self) -> dict[str, np.ndarray]:
        raw = np.frombuffer(self.buffer, dtype=np.uint8)
        out = {}
        for key, shape, dtype, offset, size in self.layout:
            dt = np.dtype(dtype)
            out[key] = raw[offset : offset + size * dt.itemsize].view(dt).reshape(shape)
        return out

    def write(self, state: dict[str, torch.Tensor]) -> None:
        keys = [entry[0] for entry in self.layout]
        if list(state.keys()) != keys:
            raise ValueError(f"broadcast state has keys {list(state)}, workers expect {keys}")
        with self.lock:
            views = self._views()
            for key, tensor in state.items():
                views[key][...] = tensor.detach().cpu().numpy()
            self.version.value += 1

    def read(self) -> dict[str, torch.Tensor]:
        with self.lock:
            return {key: torch.from_numpy(view.copy()) for key, view in self._views().items()}


class WorkerError(RuntimeError):
    """A worker process raised; the message carries its traceback."""


def _put(q: Any, item: Any, stop: Any) -> bool:
    while True:
        try:
            q.put(item, timeout=0.1)
            return True
        except queue.Full:
            if stop.is_set():
                return False


def _explorer_state(explorer: Explorer) -> dict[str, Any] | None:
    """``explorer.state_dict()`` if the explorer has one (DDPG's and DQN's do; not in the base contract)."""
    fn = getattr(explorer, "state_dict", None)
    return fn() if callable(fn) else None


def _worker_main(
    worker: int,
    env_factory: EnvFactory,
    explorer: Explorer,
    env_seed: int,
    first_episode: int,
    data_q: Any,
    params: SharedParams,
    stop: Any,
    chunk_size: int,
) -> None:
    """The loop of one worker process: act, step, send chunks, pick up fresh parameters."""
    torch.set_num_threads(1)
    env = None
    try:
        env = env_factory()
        rollout = Rollout(env, explorer, worker, env_seed, episode=first_episode)
        version = 0
        chunk: list[Transition] = []
        records: list[EpisodeRecord] = []
        while not stop.is_set():
            latest = params.version.value
            if latest != version:
                explorer.load_actor_state(params.read())
                version = latest
            transition, record = rollout.step()
            chunk.append(transition)
            if record is not None:
                records.append(record)
            if len(chunk) >= chunk_size or record is not None:
                # At an episode end the explorer's own state (noise, its RNG, decayed std) rides along,
                # so a resumed run can continue each worker's exploration where it was.
                exp_state = _explorer_state(explorer) if record is not None else None
                if not _put(data_q, ("data", worker, pack_chunk(chunk), records, exp_state), stop):
                    break
                chunk, records = [], []
    except BaseException:  # noqa: BLE001 - report everything, including KeyboardInterrupt
        _put(data_q, ("error", worker, traceback.format_exc()), stop)
    finally:
        if env is not None:
            try:
                env.close()
            except Exception:  # noqa: BLE001
                pass


#: modules the fork server imports once, so every worker forked from it starts in milliseconds
FORKSERVER_PRELOAD = ["numpy", "torch", "gymnasium", "agents.base", "agents.parallel", "agents.ddpg",
                      "agents.dqn", "sim2d"]


def worker_context(start_method: str | None = None) -> Any:
    """The multiprocessing context for workers: ``forkserver`` (preloaded) where available, else spawn.

    Both start workers from a clean, single-threaded process (never ``fork`` a learner whose torch
    thread pools are running). ``forkserver`` imports torch, gymnasium and sim2d once in its server;
    each worker is then forked from it, which takes milliseconds instead of the seconds a spawned
    interpreter needs to import torch, and exits without interpreter teardown.
    """
    if start_method is None:
        start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(start_method)
    if start_method == "forkserver":
        ctx.set_forkserver_preload(FORKSERVER_PRELOAD)  # missing modules are skipped by the server
    return ctx


def drain_chunks(source: WorkerPoolSource, max_items: int, timeout: float) -> Polled:
    """The ``poll`` of a :class:`WorkerPoolSource` (:class:`ProcessSource`, ``agents.ray_source.RaySource``):
    up to ``max_items`` transitions from ``source._pending`` (entries ``[worker, chunk, next row, records]``),
    calling ``source._receive(wait)`` for more until ``timeout`` s have passed or something arrived; a chunk's
    episode records are released with its last row."""
    transitions: list[Transition] = []
    episodes: list[EpisodeRecord] = []
    deadline = time.monotonic() + timeout
    while len(transitions) < max_items:
        if not source._pending:
            wait = deadline - time.monotonic() if not transitions else 0.0
            if not source._receive(max(wait, 0.0)):
                break
            continue
        entry = source._pending[0]
        worker, chunk, row, records = entry
        n = len(chunk[2])
        take = min(n - row, max_items - len(transitions))
        transitions.extend(unpack_chunk(chunk, row, row + take))
        source.worker_steps[worker] += take
        entry[2] = row + take
        if entry[2] >= n:
            source._pending.popleft()
            for record in records:
                source.next_episode[worker] = max(source.next_episode[worker], record.episode + 1)
            episodes.extend(records)
    source.env_steps += len(transitions)
    return Polled(transitions, episodes)


class WorkerPoolSource(ExperienceSource):
    """What the sources of N workers sending packed chunks share (:class:`ProcessSource`,
    ``agents.ray_source.RaySource``): the checks of ``workers`` and ``chunk_size``, the per-worker
    counters that :func:`drain_chunks` keeps and the checkpoint state (:meth:`state_dict`).

    A subclass sets :attr:`state_kind`, starts its workers, implements :meth:`_receive` and, in its
    :meth:`load_state_dict`, checks the state's ``kind`` before :meth:`_load_counters`.
    """

    #: the ``kind`` that :meth:`state_dict` writes
    state_kind: str

    def __init__(self, env_factory: EnvFactory, agent: OffPolicyAgent, workers: int, seed: int,
                 chunk_size: int) -> None:
        if not 1 <= workers <= 64:
            raise ValueError(f"workers must be in 1..64, got {workers!r}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size!r}")
        self.env_factory = env_factory
        self.agent = agent
        self.workers = int(workers)
        self.seed = int(seed)
        self.chunk_size = int(chunk_size)
        self.env_steps = 0
        self.generation = 0  #: bumped on every resume, so restarted workers get fresh seeds
        self.next_episode = [0] * self.workers  #: per worker: first episode index not yet used
        self.worker_steps = [0] * self.workers  #: transitions delivered, per worker
        #: per worker: its explorer's state at its last finished episode (None until one finished)
        self.explorer_states: list[dict[str, Any] | None] = [None] * self.workers
        self._pending: deque[list[Any]] = deque()  # [worker, chunk, next_row, records]

    @property
    def num_workers(self) -> int:
        return self.workers

    @abstractmethod
    def _receive(self, timeout: float) -> bool:
        """Move one worker's chunk to ``_pending``; False if none arrived in ``timeout`` seconds."""

    def state_dict(self) -> dict[str, Any]:
        """Counters and each worker's explorer state at its last finished episode.

        On resume the episodes in flight are lost; every worker restarts on episode indices never
        used before, with an explorer rebuilt from the next ``generation`` of seeds and then loaded
        with its saved state when the explorer supports ``load_state_dict`` (DDPG: OU state, RNG and
        decayed std; DQN: epsilon and RNG), so exploration continues instead of starting over.
        Not bit-identical to an uninterrupted run (worker timing is not reproducible anyway).
        """
        return {
            "kind": self.state_kind,
            "env_steps": self.env_steps,
            "workers": self.workers,
            "generation": self.generation,
            "next_episode": [n + 1 for n in self.next_episode],  # skip the episode in flight
            "worker_steps": list(self.worker_steps),
            "explorer_states": list(self.explorer_states),
        }

    def _load_counters(self, state: dict[str, Any]) -> None:
        """The :meth:`load_state_dict` of a state whose ``kind`` the subclass has checked."""
        if int(state["workers"]) != self.workers:
            raise ValueError(f"checkpoint was collected with {state['workers']} workers, not {self.workers}")
        self.env_steps = int(state["env_steps"])
        self.generation = int(state["generation"]) + 1
        self.next_episode = [int(n) for n in state["next_episode"]]
        self.worker_steps = [int(n) for n in state["worker_steps"]]
        self.explorer_states = list(state.get("explorer_states") or [None] * self.workers)


class ProcessSource(WorkerPoolSource):
    """N worker processes streaming experience to this (learner) process.

    ``chunk_size`` transitions per message (a finished episode flushes early); ``queue_chunks`` bounds
    the messages in flight (default ``4 * workers``), so workers that run ahead of the learner block
    instead of piling up stale experience.
    """

    state_kind = "process"

    def __init__(
        self,
        env_factory: EnvFactory,
        agent: OffPolicyAgent,
        workers: int,
        seed: int,
        *,
        chunk_size: int = 32,
        queue_chunks: int | None = None,
        start_method: str | None = None,
    ) -> None:
        super().__init__(env_factory, agent, workers, seed, chunk_size)
        self.queue_chunks = int(queue_chunks or 4 * workers)
        self.ctx = worker_context(start_method)
        self._procs: list[Any] = []
        self._queue: Any = None
        self._stop: Any = None
        self._params: SharedParams | None = None

    def start(self, actor_state: dict[str, torch.Tensor] | None = None) -> None:
        if self._procs:
            raise RuntimeError("ProcessSource already started")
        template = actor_state if actor_state is not None else self.agent.actor_state()
        self._params = SharedParams(self.ctx, template)
        if actor_state is not None:
            self._params.write(actor_state)
        self._queue = self.ctx.Queue(maxsize=self.queue_chunks)
        self._stop = self.ctx.Event()
        for worker, seeds in enumerate(worker_seeds(self.seed, self.workers, self.generation)):
            explorer = self.agent.make_explorer(seeds.explorer)
            saved = self.explorer_states[worker]
            if saved is not None and callable(getattr(explorer, "load_state_dict", None)):
                explorer.load_state_dict(saved)  # resume: continue this worker's noise / epsilon
            proc = self.ctx.Process(
                target=_worker_main,
                args=(worker, self.env_factory, explorer, seeds.env, self.next_episode[worker], self._queue,
                      self._params, self._stop, self.chunk_size),
                name=f"plmr-worker-{worker}",
                daemon=True,
            )
            proc.start()
            self._procs.append(proc)

    def _receive(self, timeout: float) -> bool:
        """Move one message from the queue to ``_pending``; False if none arrived in ``timeout``."""
        try:
            msg = self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            self._check_alive()
            return False
        if msg[0] == "error":
            raise WorkerError(f"worker {msg[1]} failed:\n{msg[2]}")
        _, worker, chunk, records, exp_state = msg
        if exp_state is not None:
            self.explorer_states[worker] = exp_state
        self._pending.append([worker, chunk, 0, records])
        return True

    def _check_alive(self) -> None:
        for i, proc in enumerate(self._procs):
            if not proc.is_alive() and not self._stop.is_set():
                raise WorkerError(f"worker {i} exited unexpectedly with code {proc.exitcode}")

    def poll(self, max_items: int, timeout: float = 0.0) -> Polled:
        if not self._procs:
            raise RuntimeError("ProcessSource.poll() before start()")
        return drain_chunks(self, max_items, timeout)

    def broadcast(self, actor_state: dict[str, torch.Tensor]) -> None:
        if self._params is not None:
            self._params.write(actor_state)

    def close(self, timeout: float = 5.0) -> None:
        if not self._procs:
            return
        self._stop.set()
        deadline = time.monotonic() + timeout
        # Drain the queue while workers exit, so none blocks flushing a chunk into a full pipe.
        while any(p.is_alive() for p in self._procs) and time.monotonic() < deadline:
            try:
                self._queue.get(timeout=0.05)
            except (queue.Empty, OSError, EOFError):
                pass
        for proc in self._procs:
            proc.join(timeout=max(deadline - time.monotonic(), 0.1))
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
        self._queue.close()
        self._queue.cancel_join_thread()
        self._procs = []
        self._pending.clear()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("kind") != "process":
            raise ValueError(f"not a ProcessSource state (kind={state.get('kind')!r})")
        self._load_counters(state)


def make_source(
    env_factory: EnvFactory, agent: OffPolicyAgent, workers: int, seed: int, **kwargs: Any
) -> ExperienceSource:
    """InlineSource for one worker (deterministic), ProcessSource otherwise."""
    if workers == 1:
        return InlineSource(env_factory, agent, seed)
    return ProcessSource(env_factory, agent, workers, seed, **kwargs)

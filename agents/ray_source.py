"""The APCE workers as Ray actors: :class:`RaySource`, an :class:`~agents.parallel.ExperienceSource`.

``plmr train --workers N --backend ray`` (``pip install 'plmr[ray]'``). The learner stays in the driver;
each worker is one actor (``num_cpus=1``) holding its env (built from the same picklable factory as
:class:`~agents.parallel.ProcessSource`'s) and its explorer (``agent.make_explorer(seed_i)``, pickled to
the actor), so workers may sit on other machines of the cluster:

* ``start`` creates the actors and launches one ``collect`` per actor;
* ``collect(n, version, [params])`` loads the actor parameters if their version is newer than the
  actor's (the reference is nested in a list, so Ray does not resolve, i.e. send, it on every call),
  steps at most ``n`` times (an episode end flushes early, with the explorer's state, as the process
  workers do) and returns one packed chunk (:func:`~agents.parallel.pack_chunk`) and the finished
  :class:`~agents.parallel.EpisodeRecord` s;
* ``poll`` waits (``ray.wait``, at most ``timeout``) for whichever ``collect`` finished first, unpacks it
  and relaunches ``collect`` on that actor only: the learner never waits for the slowest worker, and one
  call in flight per actor bounds the experience waiting for the learner (as the bounded queue does);
* ``broadcast`` puts the actor state into the object store once (latest wins: an actor picks up the
  newest version at its next ``collect``, skipping stale ones);
* ``close`` kills the actors (and shuts Ray down if ``start`` started it).

Seeds are those of :class:`~agents.parallel.ProcessSource` (``worker_seeds``, ``episode_seed``) and so is
the checkpoint state (``state_dict``): a run can be resumed with either backend.

Nothing here decides what a trained policy is (the reproduction's cached runs use the in-process or the
process workers), so this file is left out of :func:`reproductions.cache.code_fingerprint`.
"""
from __future__ import annotations

from typing import Any

import torch

from agents.base import OffPolicyAgent, Transition
from agents.parallel import (
    EnvFactory,
    EpisodeRecord,
    ExperienceSource,
    Polled,
    Rollout,
    WorkerError,
    WorkerPoolSource,
    _explorer_state,
    drain_chunks,
    pack_chunk,
    worker_seeds,
)

INSTALL_HINT = "pip install 'plmr[ray]'"


class RayUnavailable(RuntimeError):
    """Ray is not installed or its cluster cannot be reached; one line saying what to do."""


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def probe(address: str, timeout: float = 5.0) -> None:
    """One :class:`RayUnavailable` line unless ``address`` ([ray://]HOST:PORT) accepts a TCP connection."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    allowed = "allowed 'auto' or HOST:PORT of a running `ray start --head`"
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise RayUnavailable(f"invalid --address {address!r}: {allowed}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise RayUnavailable(f"cannot reach the Ray cluster at {address!r}: {exc.strerror or exc} ({allowed})") from None


def connect(address: str | None) -> bool:
    """Join the Ray cluster at ``address`` (None: start a local Ray); True if this call started Ray."""
    ray = require_ray()
    if ray.is_initialized():
        return False
    if address not in (None, "auto", "local"):
        probe(address)  # Ray itself retries an unreachable head for minutes, printing as it goes
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    except Exception as exc:  # noqa: BLE001 - ConnectionError, ValueError, RuntimeError, ...: one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise RayUnavailable(f"cannot connect to the Ray cluster at {address!r}: {first} (allowed 'auto', "
                             "HOST:PORT of a running `ray start --head`, or no --address for a local Ray)") from None
    return True


class _Worker:
    """One APCE worker (a Ray actor): an env and an explorer, stepped in chunks."""

    def __init__(self, worker: int, env_factory: EnvFactory, explorer: Any, env_seed: int, first_episode: int) -> None:
        torch.set_num_threads(1)
        self.explorer = explorer
        self.rollout = Rollout(env_factory(), explorer, worker, env_seed, episode=first_episode)
        self.worker = worker
        self.version = -1

    def collect(self, n: int, version: int, params: list[Any]) -> tuple[Any, ...]:
        if version != self.version and params[0] is not None:
            import ray

            self.explorer.load_actor_state(ray.get(params[0]))
            self.version = version
        chunk: list[Transition] = []
        records: list[EpisodeRecord] = []
        while len(chunk) < n:
            transition, record = self.rollout.step()
            chunk.append(transition)
            if record is not None:
                records.append(record)
                break
        exp_state = _explorer_state(self.explorer) if records else None
        return self.worker, pack_chunk(chunk), records, exp_state

    def close(self) -> None:
        self.rollout.env.close()


class RaySource(WorkerPoolSource):
    """N Ray actors streaming experience to this (learner) process; see the module doc.

    Its :meth:`state_dict` is that of :class:`~agents.parallel.ProcessSource` (episodes in flight are
    lost on resume) with ``kind = "ray"``.
    """

    state_kind = "ray"

    def __init__(self, env_factory: EnvFactory, agent: OffPolicyAgent, workers: int, seed: int, *,
                 chunk_size: int = 32, address: str | None = None) -> None:
        super().__init__(env_factory, agent, workers, seed, chunk_size)
        self.address = address
        self._actors: list[Any] = []
        self._inflight: dict[Any, int] = {}
        self._params: Any = None
        self._version = 0
        self._started_ray = False
        self._ray: Any = None

    def start(self, actor_state: dict[str, torch.Tensor] | None = None) -> None:
        if self._actors:
            raise RuntimeError("RaySource already started")
        self._started_ray = connect(self.address)
        ray = self._ray = require_ray()
        actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        if actor_state is not None:
            self.broadcast(actor_state)
        for worker, seeds in enumerate(worker_seeds(self.seed, self.workers, self.generation)):
            explorer = self.agent.make_explorer(seeds.explorer)
            saved = self.explorer_states[worker]
            if saved is not None and callable(getattr(explorer, "load_state_dict", None)):
                explorer.load_state_dict(saved)  # resume: continue this worker's noise / epsilon
            self._actors.append(actor_cls.options(name=None).remote(
                worker, self.env_factory, explorer, seeds.env, self.next_episode[worker]))
        for worker in range(self.workers):
            self._launch(worker)

    def _launch(self, worker: int) -> None:
        ref = self._actors[worker].collect.remote(self.chunk_size, self._version, [self._params])
        self._inflight[ref] = worker

    def _receive(self, timeout: float) -> bool:
        ray = self._ray
        try:
            ready, _ = ray.wait(list(self._inflight), num_returns=1, timeout=max(timeout, 0.0))
        except SystemError as exc:  # a signal's exception raised inside Ray's C++ wait comes out wrapped
            inner = exc.__cause__ or exc.__context__
            if isinstance(inner, BaseException) and not isinstance(inner, Exception):
                raise inner from None
            raise
        if not ready:
            return False
        for ref in ready:
            worker = self._inflight.pop(ref)
            try:
                _, chunk, records, exp_state = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - RayActorError, RayTaskError: the worker is gone
                raise WorkerError(f"worker {worker} failed: {type(exc).__name__}: {exc}") from None
            if exp_state is not None:
                self.explorer_states[worker] = exp_state
            self._pending.append([worker, chunk, 0, records])
            self._launch(worker)
        return True

    def poll(self, max_items: int, timeout: float = 0.0) -> Polled:
        if not self._actors:
            raise RuntimeError("RaySource.poll() before start()")
        return drain_chunks(self, max_items, timeout)

    def broadcast(self, actor_state: dict[str, torch.Tensor]) -> None:
        ray = self._ray or require_ray()
        self._ray = ray
        self._params = ray.put({k: v.detach().cpu().clone() for k, v in actor_state.items()})
        self._version += 1

    def close(self) -> None:
        if not self._actors:
            return
        ray = self._ray
        for actor in self._actors:
            try:
                ray.kill(actor)
            except Exception:  # noqa: BLE001
                pass
        self._actors, self._inflight, self._params = [], {}, None
        self._pending.clear()
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """A :class:`RaySource` or :class:`~agents.parallel.ProcessSource` state (the same fields)."""
        if state.get("kind") not in ("ray", "process"):
            raise ValueError(f"not a Ray or process workers' state (kind={state.get('kind')!r}): resume with the "
                             "workers it was collected with")
        self._load_counters(state)


def ray_source_like(source: ExperienceSource, address: str | None = None) -> RaySource:
    """A :class:`RaySource` with the env factory, agent, workers, seed and chunk size of ``source`` (the
    :class:`~agents.parallel.ProcessSource` or :class:`~agents.parallel.InlineSource` a trainer was built with)."""
    workers = getattr(source, "workers", 1)
    return RaySource(source.env_factory, source.agent, workers, source.seed,
                     chunk_size=getattr(source, "chunk_size", 32), address=address)


__all__ = ["INSTALL_HINT", "RaySource", "RayUnavailable", "connect", "probe", "ray_source_like", "require_ray"]

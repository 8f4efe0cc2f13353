"""``plmr train --seeds 0,1,2``: K seeds of one run config trained in one process, one learner for all.

Each seed keeps everything a run of its own has (:func:`agents.trainer.build_trainer` builds one
:class:`~agents.trainer.Trainer` per seed, into ``OUT/s{seed}``): its env and evaluation envs, replay buffer,
OU noise, RNG streams (its numpy/torch global states are swapped in around its building, evaluations and checkpoints), episode and
evaluation rows, checkpoints, ``resume.pt`` and summary, so ``OUT/s{seed}`` holds what
``plmr train --seed {seed} --out OUT/s{seed}`` writes. What is shared is the arithmetic: every loop
iteration steps each seed's env once (the in-process worker of the paper's APCE, Sect. 2.2.2), with the
K actors' forwards (eq. 1, before each seed's own OU noise) as one batched pass, then runs the K seeds'
updates (eq. 2-4) as one :class:`~agents.seed_batch.BatchedDDPG` update on the K mini-batches, each drawn
from its seed's buffer with that buffer's own generator (:class:`StackedReplay`).

The seeds advance in lockstep (same env steps, same update count): a budget in episodes is allowed, a
seed that reaches it leaves the batch and the others go on. A batch resumes (``--resume``) when every
seed's folder holds a checkpoint at the same env step, as an interrupted batch leaves them. One in-process
worker per seed only (``workers = 1``: exact, as a single run). The master's DQN/DDQN batches too
(:class:`agents.seed_batch_dqn.BatchedDQN`), its epsilon-greedy acting per seed.

The seeds may also differ in what they start from or drive (``init_from``, a master's ``sub_policies``) and
be written anywhere (:class:`SeedBatch` takes one config and one folder per seed): ``plmr reproduce`` batches
the seeds of a preset's policy that way, each into its own cache folder.
"""
from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.base import Batch, OffPolicyAgent
from agents.io import output_lock
from agents.replay import ReplayBuffer
from agents.run_config import ConfigError, TrainConfig
from agents.seed_batch import BatchedDDPG, NetStack, SeedStack
from agents.seed_batch_dqn import BatchedDQN
from agents.trainer import (RESUME_FILE, ResumeError, Trainer, TrainingInterrupted, _Interrupt, _Progress, _StopSignals,
                            build_trainer, progress_log_interval)


def seed_dir(out: str | Path, seed: int) -> Path:
    """The folder of ``seed`` in a batch written to ``out``."""
    return Path(out) / f"s{int(seed)}"


#: what the configs of one batch may differ in besides the seed: each seed's own start and sub-policies
PER_SEED_FIELDS = ("seed", "init_from", "sub_policies")


def check_batchable(config: TrainConfig, seeds: Sequence[int]) -> None:
    """A one-line :class:`ConfigError` for a config or seed list seed batching does not train."""
    if len(seeds) < 1 or len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds {list(seeds)}: allowed distinct seeds")
    if config.algo != "ddpg" and config.dqn.update != "fast":
        raise ConfigError("seed batching of DQN/DDQN implements dqn.update = 'fast' only: train its seeds one by one")
    if config.workers != 1:
        raise ConfigError(f"seed batching runs one in-process worker per seed, got workers = {config.workers}: "
                          "allowed workers = 1")
    if config.algo == "ddpg" and config.ddpg.bc_alpha > 0:
        raise ConfigError("seed batching does not implement ddpg.bc_alpha > 0 (TD3+BC, A17): train those seeds one by one")


class StackedReplay:
    """The K seeds' :class:`~agents.replay.ReplayBuffer` s on one ``[K, capacity, ...]`` storage.

    Each buffer keeps adding, saving and loading as ever (its arrays become views of row k); :meth:`sample`
    draws each seed's indices with that buffer's own generator, exactly :meth:`ReplayBuffer.sample`'s draw,
    and gathers the K mini-batches with one indexing op per field.
    """

    FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")

    def __init__(self, buffers: Sequence[ReplayBuffer]) -> None:
        self.buffers = list(buffers)
        self.rows = np.arange(len(buffers))[:, None]
        self.stacked = {}
        for name in self.FIELDS:
            first = getattr(buffers[0], name)
            arr = np.zeros((len(buffers), *first.shape), dtype=first.dtype)
            for k, b in enumerate(buffers):
                arr[k, :b.size] = getattr(b, name)[:b.size]
                setattr(b, name, arr[k])
            self.stacked[name] = arr

    def sample(self, batch_size: int) -> Batch:
        """Seed k's mini-batch at index k of every field, ``(K, batch_size, ...)`` float32 tensors."""
        idx = []
        for b in self.buffers:
            if batch_size > b.size:
                raise ValueError(f"cannot sample {batch_size} transitions from a buffer holding {b.size}")
            idx.append(b.rng.choice(b.size, size=batch_size, replace=False))  # = ReplayBuffer.sample's draw
        rows, cols = self.rows, np.stack(idx)
        return Batch(*(torch.from_numpy(self.stacked[name][rows, cols]) for name in self.FIELDS))


class SeedAgent(OffPolicyAgent):
    """Seed k of a batched learner (:class:`~agents.seed_batch.SeedStack`) as the Trainer sees its agent.

    Everything but :meth:`update` is the seed's own agent (attributes too), read after
    :meth:`SeedStack.sync`; a load goes into the seed's agent and is read back into the stack.
    """

    def __init__(self, learner: SeedStack, k: int) -> None:
        self.learner, self.k = learner, k
        self.agent = learner.agents[k]
        self.algo = self.agent.algo

    def __getattr__(self, name: str) -> Any:  # obs_space, action_space, seed, actor, config, ...
        self.learner.sync(self.k)
        return getattr(self.agent, name)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        self.learner.sync(self.k)
        return self.agent.predict(obs, deterministic)

    def make_explorer(self, seed: int) -> Any:
        self.learner.sync(self.k)
        return self.agent.make_explorer(seed)

    def actor_state(self) -> dict[str, torch.Tensor]:
        self.learner.sync(self.k, actor_only=True)
        return self.agent.actor_state()

    def update(self, batch: Batch) -> dict[str, float]:
        raise RuntimeError("a seed of a batch is updated by its batched learner (all seeds at once)")

    def state_dict(self) -> dict[str, Any]:
        self.learner.sync(self.k)
        return self.agent.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state)
        self.learner.restack([self.k])


class _PresetMu:
    """One step's stand-in for a seed's :class:`~agents.ddpg.DDPGExplorer`: mu(S) was computed for all seeds
    at once; this adds the seed's own OU noise and clips, as the explorer's ``act`` does after its forward."""

    def __init__(self, explorer: Any, mu: np.ndarray) -> None:
        self.explorer, self.mu = explorer, mu

    def act(self, obs: np.ndarray) -> np.ndarray:
        e = self.explorer  # the OU std is in normalised units, hence the half-range scaling (A4)
        return np.clip(self.mu + e._scale * e.noise.sample(), e.low, e.high).astype(np.float32)

    def reset(self) -> None:
        self.explorer.reset()


class _GlobalRNG:
    """One seed's numpy and torch global RNG states (``np.random.seed``, ``torch.manual_seed``), swapped in
    while that seed's run builds, resumes, evaluates and checkpoints (``resume.pt`` saves them).

    Not around every env step: a numpy state swap costs ~0.2 ms, and nothing in a plmr run draws from the
    global generators (every env, explorer and buffer has its own). An env that drew from ``np.random``'s
    global state during training would share one stream between the seeds of a batch.
    """

    def __init__(self) -> None:
        self.torch, self.numpy = torch.get_rng_state(), np.random.get_state()

    @contextlib.contextmanager
    def active(self) -> Iterator[None]:
        torch.set_rng_state(self.torch)
        np.random.set_state(self.numpy)
        try:
            yield
        finally:
            self.torch, self.numpy = torch.get_rng_state(), np.random.get_state()


def check_same_but_seed(configs: Sequence[TrainConfig]) -> None:
    """A one-line :class:`ConfigError` unless the configs differ only in :data:`PER_SEED_FIELDS`."""
    if not configs:
        raise ConfigError("a seed batch needs at least one config")
    drop = set(PER_SEED_FIELDS)
    first = configs[0].model_dump(exclude=drop)
    for c in configs[1:]:
        other = c.model_dump(exclude=drop)
        if other != first:
            key = next(k for k in sorted(set(first) | set(other)) if first.get(k) != other.get(k))
            raise ConfigError(f"configs of one seed batch differ in {key!r}: allowed only {', '.join(PER_SEED_FIELDS)}")
    check_batchable(configs[0], [c.seed for c in configs])


class SeedBatch:
    """K :class:`~agents.trainer.Trainer` s (one per seed) driven in lockstep around one :class:`BatchedDDPG`.

    ``SeedBatch(configs, folders)``: seed k trains ``configs[k]`` into ``folders[k]`` (the configs differ only in
    :data:`PER_SEED_FIELDS`); :func:`train_seeds` is the ``plmr train --seeds`` form, one config into ``OUT/s{seed}``.
    """

    def __init__(self, configs: Sequence[TrainConfig], folders: Sequence[str | Path], *, resume: bool = False,
                 quiet: bool = False, progress: bool | None = None) -> None:
        if len(configs) != len(folders):
            raise ConfigError(f"{len(configs)} configs for {len(folders)} folders: allowed one folder per seed")
        check_same_but_seed(configs)
        self.config, self.seeds = configs[0], [int(c.seed) for c in configs]
        dirs = [Path(f) for f in folders]
        self.out_dir = dirs[0].parent if len({d.parent for d in dirs}) == 1 else Path(".")
        self.trainers: list[Trainer] = [build_trainer(c, d, resume=resume, quiet=True, progress=False)
                                        for c, d in zip(configs, dirs)]
        # One progress bar (or log line) for the batch, as a Trainer decides it for one run.
        self.show_progress = (not quiet and sys.stderr.isatty()) if progress is None else progress
        self.log_progress = not quiet and progress is None and not sys.stdout.isatty()
        self.rngs: list[_GlobalRNG] = []
        self.loop_wall_s, self.loop_steps = 0.0, 0

    @classmethod
    def of_seeds(cls, config: TrainConfig, seeds: Sequence[int], out_dir: str | Path, **kwargs: Any) -> SeedBatch:
        """``config`` at each of ``seeds``, into ``out_dir/s{seed}`` (``plmr train --seeds``)."""
        configs = [config.model_copy(update={"seed": int(s)}) for s in seeds]
        return cls(configs, [seed_dir(out_dir, s) for s in seeds], **kwargs)

    # ---- top level --------------------------------------------------------------------------------
    def run(self) -> list[dict[str, Any]]:
        """Train every seed to the budget; returns their summaries (each also in its ``summary.json``)."""
        stop = _StopSignals()
        t0 = self.trainers[0]
        try:
            with contextlib.ExitStack() as stack:
                for t in self.trainers:
                    stack.enter_context(output_lock(t.out_dir))
                stack.enter_context(stop)
                return self._run(stop)
        except _Interrupt as exc:
            raise TrainingInterrupted(exc.signum, None, t0._budget_done(), t0._budget_total(), t0._budget_unit(),
                                      "interrupted again while saving or evaluating: stopped without saving"
                                      if stop.deferred else "") from None

    def _run(self, stop: _StopSignals) -> list[dict[str, Any]]:
        for t in self.trainers:  # Trainer._prepare, every seed built (or resumed) before any writes its config
            t._stop = stop
            t._seed()
            t._build()
            self.rngs.append(_GlobalRNG())
        if len({t.env_steps for t in self.trainers}) != 1:
            raise ResumeError("cannot resume a batch whose seeds are at different env steps ("
                              + ", ".join(f"s{t.config.seed}: {t.env_steps}" for t in self.trainers)
                              + "): resume each seed on its own")
        for t in self.trainers:
            t._write_config()
            t._start_clocks()
        t0 = self.trainers[0]
        log_every = progress_log_interval() if self.log_progress else None
        total = t0._budget_total() * len(self.trainers)
        progress = _Progress(self.show_progress, total, f"seed-{t0._budget_unit()}", log_every, self._done_count())
        active = [k for k, t in enumerate(self.trainers) if not t._done()]
        try:
            stop.deferred = True
            self._rebatch(active)
            for k, t in enumerate(self.trainers):
                with self.rngs[k].active():
                    t._start_source(stop)
            self._stack_explorers(active)
            loop_t0, steps0 = time.perf_counter(), t0.env_steps
            try:
                self._loop(active, progress, stop)
            except Exception:
                if stop.signum is None:
                    raise
            if stop.signum is not None:
                progress.close()
                self.learner.sync_all()
                for k, t in enumerate(self.trainers):
                    with self.rngs[k].active():
                        t._checkpoint()
                raise TrainingInterrupted(stop.signum, self.out_dir, self._done_count(), total, progress.unit,
                                          f"{RESUME_FILE} in each seed's folder")
            self.loop_wall_s = time.perf_counter() - loop_t0
            self.loop_steps = sum(t.env_steps for t in self.trainers) - steps0 * len(self.trainers)
            progress.close()
            self.learner.sync_all()
            finals = []
            for k, t in enumerate(self.trainers):
                t._end_loop()
                with self.rngs[k].active():
                    finals.append(t._final_checkpoint())
        finally:
            progress.close()
            for t in self.trainers:
                t.source.close()
        return [t._finish(f) for t, f in zip(self.trainers, finals)]

    def _done_count(self) -> int:
        return sum(t._budget_done() for t in self.trainers)

    # ---- the batch ---------------------------------------------------------------------------------
    def _rebatch(self, active: list[int]) -> None:
        """One learner, replay and proxy agents for the seeds in ``active`` (after a seed left: its own agent)."""
        old = getattr(self, "learner", None)
        if old is not None:
            old.sync_all()
        for t in self.trainers:  # every trainer back on its own agent, then the active ones on the batch
            t.agent = t.agent.agent if isinstance(t.agent, SeedAgent) else t.agent
            t.source.agent = t.agent
        if not active:
            return
        learner = BatchedDDPG if self.config.algo == "ddpg" else BatchedDQN
        try:
            self.learner = learner([self.trainers[k].agent for k in active])
        except ValueError as exc:
            raise ResumeError(str(exc)) from None
        for i, k in enumerate(active):
            t = self.trainers[k]
            t.agent = t.source.agent = SeedAgent(self.learner, i)
        self.replay = StackedReplay([self.trainers[k].buffer for k in active])

    def _stack_explorers(self, active: list[int]) -> None:
        """The active seeds' explorer actors (as of their last broadcast) stacked for one forward (DDPG; a DQN
        explorer's epsilon draw decides whether it evaluates its network, so it acts on its own)."""
        self.explorers = None
        if not isinstance(self.learner, BatchedDDPG):
            return
        actors = [self.trainers[k].source.rollout.explorer.actor for k in active]
        self.explorers = NetStack(actors)
        for i, a in enumerate(actors):
            self.explorers.read(i, a, None)
        self.explorer_layers = self.explorers.layers("body", actors[0].body)

    def _loop(self, active: list[int], progress: _Progress, stop: _StopSignals) -> None:
        batch_size = self.config.agent_config.batch_size
        last_progress = time.perf_counter()
        while active and stop.signum is None:
            trainers = [self.trainers[k] for k in active]
            rngs = [self.rngs[k] for k in active]
            rollouts = [t.source.rollout for t in trainers]
            for r in rollouts:
                if r.obs is None:  # a new episode: its reset (and noise reset) before the batched forward
                    r._begin()
            new = []
            if self.explorers is None:
                new = [t._collect(1) for t in trainers]
            else:
                mu = self.learner.act_stacked(self.explorer_layers, np.stack([r.obs for r in rollouts]))
                for i, (t, r) in enumerate(zip(trainers, rollouts)):
                    explorer = r.explorer
                    r.explorer = _PresetMu(explorer, mu[i])
                    try:
                        new.append(t._collect(1))
                    finally:
                        r.explorer = explorer
            due = {t._updates_due(n) for t, n in zip(trainers, new)}
            if len(due) != 1:
                raise RuntimeError(f"seeds out of lockstep: updates due {sorted(due)}")
            for _ in range(due.pop()):
                self.learner.update(self.replay.sample(batch_size))
                for t in trainers:
                    t.n_updates += 1
            for i, (t, g) in enumerate(zip(trainers, rngs)):
                before = t.last_broadcast
                rare = t.env_steps >= t.next_eval or t.env_steps >= t.next_checkpoint
                with g.active() if rare else contextlib.nullcontext():
                    t._after_step()
                if t.last_broadcast != before and self.explorers is not None:  # so does the stacked copy
                    self.explorers.read(i, t.source.rollout.explorer.actor, None)
            if any(t._done() for t in trainers):
                active = [k for k in active if not self.trainers[k]._done()]
                self._rebatch(active)
                if active:
                    self._stack_explorers(active)
            now = time.perf_counter()
            if progress.active and now - last_progress >= 0.25:
                progress.update(self._done_count(), trainers[0]._stats_text())
                last_progress = now
        progress.update(self._done_count(), self.trainers[0]._stats_text())


def train_seeds(config: TrainConfig, seeds: Sequence[int], out_dir: str | Path, **kwargs: Any) -> list[dict[str, Any]]:
    """Build and run a :class:`SeedBatch` of ``config`` at each of ``seeds`` into ``out_dir/s{seed}``; the seeds'
    summaries."""
    return SeedBatch.of_seeds(config, seeds, out_dir, **kwargs).run()

"""Training runs: env factories, agent construction and the :class:`Trainer` (the run config: :mod:`agents.run_config`).

``Trainer.run()`` reads top to bottom (CleanRL style): seed -> build (replay buffer, logs, resume
state) -> loop (poll the experience source -> store -> ``updates_per_step`` gradient updates per env
step received -> broadcast actor parameters -> evaluate -> checkpoint) -> final checkpoint, evaluation
and summary.

Files written into ``out_dir`` (every write atomic, the folder locked for the run):

=================  ==================================================================================
``config.toml``    the run config actually used (all defaults filled in), re-loadable with ``--config``
``config.json``    the same as JSON
``manifest.json``  :func:`agents.io.manifest` (config, seed, versions, git commit, machine, wall time)
``episodes.csv``   one row per finished training episode (:data:`EPISODE_FIELDS`)
``eval.csv``       one row per evaluation (:data:`EVAL_FIELDS`), on separately seeded envs, no noise
``agent.pt``       the latest agent (:func:`agents.checkpoint.save_agent`; ``plmr evaluate`` reads it)
``best.pt``        the agent of the evaluation with the highest mean return so far (checkpoint selection
                   on the evaluation episodes: judge it on other seeds, e.g. ``plmr evaluate --seed``)
``resume.pt``      everything ``--resume`` needs, in one file (below)
``summary.json``   the final summary
=================  ==================================================================================

**What resume restores** (``resume.pt``, written every ``checkpoint_every`` env steps and at the end):
agent networks, targets and optimisers; the replay buffer with its sampling RNG (unless
``save_buffer = false``: then the buffer restarts empty and refills for ``learning_starts`` steps);
the trainer's counters and schedules; torch/numpy global RNG states; the log rows; the experience
source's state. With ``workers = 1`` (:class:`~agents.parallel.InlineSource`) the source state holds
the explorer (actor copy, OU noise state and RNG) and, mid-episode, the env as a replay log (its carry
and generator states before the episode's reset, the reset's seed and options, the actions since:
:mod:`agents.episode_replay`; between episodes ``env_replay`` holds the carry and generator states), so a
resumed run is *identical* to an uninterrupted one: SIGKILL at any step and ``--resume`` give the same
checkpoint tensors, episode and evaluation rows (``tests/test_exact_resume.py`` on a sim2d env; the
wall-clock columns differ, nothing else). If the env factory cannot be pickled and the env not either, the
interrupted episode is dropped and a fresh one starts.
With ``workers > 1`` resume is *not* exact (worker timing never is; ``--resume`` says so in one line on
stderr): episodes in flight are lost;
counters, buffer and agent are restored, and each worker's explorer continues from its state at its
last finished episode (OU noise state, RNG, decayed std; see ``ProcessSource.state_dict``). ``resume.pt`` contains pickled Python objects (the explorer): only resume from
folders you wrote yourself. Agent checkpoints (``agent.pt``) are tensors-only.

**Interrupts** (:class:`TrainingInterrupted`): SIGINT or SIGTERM during the loop stops it at its next
iteration (after an evaluation in progress), writes ``resume.pt``, ``agent.pt`` and the logs as a periodic
checkpoint does, and raises :class:`TrainingInterrupted` (``exit_code`` 130 / 143) naming the file, so that
``--resume`` continues as from any checkpoint. Before the loop (building, resuming) there is nothing to
save yet and it says so; a second signal stops at once without saving. Workers start with SIGINT blocked,
so a terminal's Ctrl-C reaches the learner alone. **Progress**: a rich bar on stderr when it is a terminal;
when stdout is not one (CI, ``nohup``, a log file) a line every ``$PLMR_PROGRESS_EVERY`` (30) seconds with
done/total, rate and ETA.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.base import OffPolicyAgent
from agents.episode_replay import RecordingEnv, RecordingFactory
from agents.evaluate import evaluate_policy
from agents.io import (
    FORMAT_VERSION,
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    config_hash,
    finite_or_none,
    manifest,
    output_lock,
)
from agents.parallel import EpisodeRecord, ExperienceSource, InlineSource, make_source
from agents.progress import LineProgress
from agents.run_config import ConfigError, TrainConfig, config_to_toml

EVAL_SEED_OFFSET = 1_000_000  #: eval episode i of a run with seed s is reset with s + EVAL_SEED_OFFSET + i
RESUME_FILE = "resume.pt"
AGENT_FILE = "agent.pt"
BEST_FILE = "best.pt"
EPISODE_FIELDS = ("episode", "env_steps", "return", "success", "collision", "physics_fault", "wall_time_s",
                  "worker", "length", "tool_path_length", "time_s", "terminated", "start_distance")
EVAL_FIELDS = ("env_steps", "episodes", "wall_time_s", "return_mean", "return_std", "success_rate",
               "collision_rate", "physics_fault_rate", "path_length_mean", "path_length_std",
               "completion_time_mean", "completion_time_std", "length_mean", "eval_episodes")
#: config keys that may change between a run and its ``--resume`` (budgets, schedules)
RESUMABLE_KEYS = frozenset({"steps", "episodes", "eval_every", "eval_episodes", "checkpoint_every"})


class ResumeError(RuntimeError):
    """``--resume`` cannot continue from the given folder (one line)."""


class TrainingInterrupted(BaseException):
    """SIGINT or SIGTERM stopped :meth:`Trainer.run`; ``saved`` is the resume file written then, or None.

    ``exit_code`` is the shell's 128 + signal number (130 for SIGINT, 143 for SIGTERM). A BaseException,
    like KeyboardInterrupt, so that a caller's ``except Exception`` (a job runner recording failures and
    going on with the next job) does not swallow the user's request to stop; it pickles (process pools)."""

    def __init__(self, signum: int, saved: Path | None, done: int, total: int, unit: str, note: str = "") -> None:
        self.signum, self.saved, self.done, self.total, self.unit, self.note = signum, saved, done, total, unit, note
        self.exit_code = 128 + int(signum)
        what = f"{signal.Signals(signum).name} at {done}/{total} {unit}"
        if saved is not None:
            text = f"{what}: saved a resumable checkpoint {str(saved)!r} (continue with --resume)"
            text += f"; {note}" if note else ""
        else:
            text = f"{what}: {note or 'nothing to save yet (stopped before the first training step)'}"
        super().__init__(text)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.signum, self.saved, self.done, self.total, self.unit, self.note))


class _Interrupt(BaseException):
    """Raised by the signal handler of :class:`_StopSignals` outside the training loop."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class _StopSignals:
    """SIGINT and SIGTERM during :meth:`Trainer.run` (main thread only; the old handlers come back after).

    While ``deferred`` (the training loop, whose state is consistent only between iterations) a signal
    only sets ``signum`` and the loop stops at its next iteration, to save a checkpoint there; a second
    signal, or one outside the loop, raises :class:`_Interrupt` at once.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.deferred = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old = signal.signal(sig, self._handle)
                self._old[sig] = signal.SIG_DFL if old is None else old
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum: int, frame: object) -> None:
        first = self.signum is None
        self.signum = signum
        if not (self.deferred and first):
            raise _Interrupt(signum)

    @staticmethod
    @contextlib.contextmanager
    def children_without_sigint() -> Iterator[None]:
        """Worker processes started inside inherit SIGINT blocked (the mask survives fork and exec): a
        terminal's Ctrl-C, sent to the whole process group, then reaches the learner alone, which saves
        and stops its workers itself. A SIGINT meanwhile waits for the block to end; it is not lost."""
        if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
            yield
            return
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


# --------------------------------------------------------------------------------------------------
# Env factories (picklable: they travel to worker processes)
# --------------------------------------------------------------------------------------------------
def lead_policy_path(template: str, config: TrainConfig, option: str = "lead_policy") -> str:
    """A ``lead_policy`` (or ``init_from``) path with ``{damper}``, ``{difficulty}`` and ``{seed}`` filled in from
    the run's config, so that one recipe names each seed's own file (e.g.
    ``results/policies/global/{damper}-{difficulty}-s{seed}.pt``)."""
    try:
        return template.format(damper=config.damper, difficulty=config.difficulty, seed=config.seed)
    except (KeyError, IndexError, ValueError):
        raise ValueError(f"{option} {template!r}: allowed a path with the fields {{damper}}, {{difficulty}}, "
                         "{seed}") from None


def with_lead_path(kwargs: Mapping[str, Any], config: TrainConfig) -> dict[str, Any]:
    """``kwargs`` with a ``lead_policy`` named by setting and seed (a recipe's, A29) filled in from ``config``."""
    out = dict(kwargs)
    if isinstance(out.get("lead_policy"), str):
        out["lead_policy"] = lead_policy_path(out["lead_policy"], config)
    return out


def init_from_checkpoint(agent: OffPolicyAgent, config: TrainConfig) -> dict[str, Any]:
    """``init_from``: the run's actor (and target actor) become those of a trained checkpoint of the same
    policy and spaces (departure A31: transfer, e.g. of a tightening policy learned on another damper). The
    critic, the optimisers and the update count start afresh, as after an imitation init (Sect. 2.2.3), so
    ``ddpg.actor_warmup_updates`` (A16) lets the new critic catch up first. Returns what the manifest records."""
    from agents.checkpoint import load_agent

    path = lead_policy_path(str(config.init_from), config, "init_from")
    spaces = SimpleNamespace(observation_space=agent.obs_space, action_space=agent.action_space)
    source, meta = load_agent(path, expect_policy=config.policy, env=spaces)
    if meta["algo"] != "ddpg":
        raise ConfigError(f"init_from {path!r} holds a {meta['algo']} agent: allowed a DDPG checkpoint")
    own = config.ddpg.model_dump(mode="json")  # as a checkpoint stores its config
    mismatch = {k: (meta["config"].get(k), own[k]) for k in ("hidden", "action_hidden", "obs_norm")
                if meta["config"].get(k) != own[k]}
    if mismatch:
        raise ConfigError(f"init_from {path!r} has another actor: " + ", ".join(
            f"ddpg.{k} {src!r} there, {mine!r} here" for k, (src, mine) in mismatch.items()) + " (allowed: the same)")
    agent.load_state_dict({"actor": source.actor.state_dict(), "n_updates": 0})
    return {"path": path, "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
            "source_damper": (meta.get("env_kwargs") or {}).get("damper"),
            "source_difficulty": (meta.get("env_kwargs") or {}).get("difficulty")}


@dataclass
class EnvFactory:
    """Builds the env of a run: ``gymnasium.make(env_id)`` or ``sim2d.make_env(policy, ...)``.

    For the master the three frozen operation policies are loaded from their checkpoints inside the
    process that builds the env (so only paths are pickled to workers); so is a local policy's
    ``lead_policy`` of a ``rollout`` start (departure A29), given by path in ``env_kwargs``.
    """

    policy: str = "global"
    damper: str = "FD-5"
    difficulty: str = "low"
    env_id: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    sub_policies: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_config(cls, config: TrainConfig) -> EnvFactory:
        """The run's env: its interface's keyword arguments (:mod:`sim2d.interface`) under its ``env_kwargs``."""
        kwargs = dict(config.env_kwargs)
        if config.env_id is None:
            from sim2d.interface import interface_kwargs

            kwargs = {**interface_kwargs(config.policy, config.interface), **kwargs}
        return cls(config.policy, config.damper, config.difficulty, config.env_id, with_lead_path(kwargs, config),
                   dict(config.sub_policies))

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("_loaded", None)
        state.pop("_lead", None)
        return state

    def registered_id(self) -> str:
        """The Gymnasium id of the env this factory builds."""
        if self.env_id is not None:
            return self.env_id
        import sim2d

        return sim2d.POLICY_ENV_IDS[self.policy]

    def __call__(self) -> gym.Env:
        if self.env_id is not None:
            if self.env_id.startswith("plmr/"):
                import sim2d  # noqa: F401  (registers the plmr/* ids in this process)
            return gym.make(self.env_id, **self.env_kwargs)
        import sim2d

        kwargs = dict(self.env_kwargs)
        if self.policy == "master":
            loaded = self.__dict__.get("_loaded")
            if loaded is None:
                from agents.checkpoint import load_policy

                loaded = {name: load_policy(path, expect_policy=name) for name, path in self.sub_policies.items()}
                self.__dict__["_loaded"] = loaded
            kwargs["sub_policies"] = loaded
        if isinstance(kwargs.get("lead_policy"), str):  # a rollout start's lead sub-policy, by path (A29)
            lead = self.__dict__.get("_lead")
            if lead is None:
                from agents.checkpoint import load_policy
                from sim2d.subpolicy import LEADS

                expect = LEADS[self.policy][0] if self.policy in LEADS else None
                lead = self.__dict__["_lead"] = load_policy(kwargs["lead_policy"], expect_policy=expect)
            kwargs["lead_policy"] = lead
        return sim2d.make_env(self.policy, damper=self.damper, difficulty=self.difficulty, **kwargs)

    def with_kwargs(self, extra: Mapping[str, Any]) -> EnvFactory:
        """This factory with ``extra`` env keyword arguments on top (the training envs of a run)."""
        if not extra:
            return self
        return EnvFactory(self.policy, self.damper, self.difficulty, self.env_id, {**self.env_kwargs, **extra},
                          dict(self.sub_policies))

    def with_difficulty(self, difficulty: str) -> EnvFactory:
        """This factory on another difficulty (its targets and winds, sim2d/data/difficulty.toml)."""
        return replace(self, difficulty=difficulty)

    def as_dict(self) -> dict[str, Any]:
        return {"policy": self.policy, "damper": self.damper, "difficulty": self.difficulty, "env_id": self.env_id,
                "env_kwargs": dict(self.env_kwargs), "sub_policies": dict(self.sub_policies)}


def build_agent(config: TrainConfig, env: gym.Env) -> OffPolicyAgent:
    """The learner for ``config.algo`` on ``env``'s spaces, seeded with the run seed."""
    if config.algo == "ddpg":
        from agents.ddpg import DDPG

        if not isinstance(env.action_space, gym.spaces.Box):
            raise ConfigError(f"algo 'ddpg' needs a continuous (Box) action space, the env has {env.action_space}")
        obs_norm = None
        if config.ddpg.obs_norm == "indicators":  # Table 1 typical magnitudes of the policy's indicators (A14)
            from agents.obsnorm import policy_obs_scale

            obs_norm = policy_obs_scale(config.policy, getattr(env.unwrapped, "extra_indicators", ()),
                                        bool(getattr(env.unwrapped, "proximity", False)))
            if obs_norm[1].shape != env.observation_space.shape:
                raise ConfigError(f"ddpg.obs_norm 'indicators': policy {config.policy!r} has {obs_norm[1].size} "
                                  f"indicator entries, the env observes {env.observation_space.shape}")
        return DDPG(env.observation_space, env.action_space, config.ddpg, config.seed, obs_norm=obs_norm)
    from agents.dqn import DQN

    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ConfigError(f"algo {config.algo!r} needs a Discrete action space, the env has {env.action_space}")
    return DQN(env.observation_space, env.action_space, config.dqn, config.seed)


def run_imitation_config(config: TrainConfig, env_factory: EnvFactory) -> Any:
    """The run's ``[imitation]`` settings, seeing what its env sees: ``proximity`` follows the env's (A32)."""
    return config.imitation.model_copy(update={"proximity": bool(env_factory.env_kwargs.get("proximity", False))})


def init_from_expert(agent: OffPolicyAgent, config: TrainConfig, env_factory: EnvFactory,
                     out_dir: Path, *, quiet: bool = False) -> dict[str, Any] | None:
    """``init = "imitation"``: call ``agents.imitation.init_actor_from_expert`` (Sect. 2.2.3); unless ``quiet``
    its phases and the expert's roll-outs report on stderr (a cold cache takes tens of minutes)."""
    try:
        from agents.imitation import init_actor_from_expert  # type: ignore[import-not-found]
    except ImportError as exc:
        raise ConfigError("init 'imitation' needs agents.imitation.init_actor_from_expert, which is not "
                          f"available in this installation ({exc})") from None
    report = {} if quiet else {"log": lambda msg: print(msg, file=sys.stderr, flush=True),
                               "progress": LineProgress("imitation: expert dataset (planner roll-outs)", "episodes")}
    return init_actor_from_expert(agent, config, env_factory=env_factory, seed=config.seed, out_dir=out_dir,
                                  imitation=run_imitation_config(config, env_factory), **report)


# --------------------------------------------------------------------------------------------------
# Logs
# --------------------------------------------------------------------------------------------------
def _csv_text(fields: tuple[str, ...], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def progress_log_interval() -> float:
    """Seconds between the one-line progress reports off a terminal: ``$PLMR_PROGRESS_EVERY`` or 30."""
    try:
        value = float(os.environ.get("PLMR_PROGRESS_EVERY", "30"))
    except ValueError:
        return 30.0
    return value if math.isfinite(value) and value > 0 else 30.0


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s" if m else f"{s}s"


class _Progress:
    """A rich progress bar on stderr, or nothing when quiet / not a terminal.

    With ``log_every_s`` (stdout not a terminal: CI, ``nohup``, a log file) it also prints one line
    to stdout about every that many seconds: done/total, rate and ETA, and the recent episode stats."""

    def __init__(self, enabled: bool, total: int, unit: str, log_every_s: float | None = None,
                 start: int = 0) -> None:
        self.bar = None
        self.total, self.unit, self.log_every_s, self.start = total, unit, log_every_s, start
        self._t0 = self._last_log = time.perf_counter()
        if not enabled:
            return
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
        from rich.table import Column

        # Fixed widths for "done/total" and the time, so a narrow terminal shortens the stats and the bar
        # instead of the total ("2973/3000" must not become "2…").
        fixed = lambda width: Column(no_wrap=True, min_width=width)  # noqa: E731
        self.bar = Progress(
            TextColumn("[bold]train", table_column=fixed(5)), BarColumn(bar_width=None, table_column=Column(ratio=1, min_width=5)),
            MofNCompleteColumn(table_column=fixed(2 * len(str(total)) + 1)), TextColumn(unit, table_column=fixed(len(unit))),
            TextColumn("{task.fields[stats]}", table_column=Column(no_wrap=True, overflow="ellipsis", ratio=2)),
            TimeElapsedColumn(table_column=fixed(7)),
            console=Console(stderr=True), transient=False, refresh_per_second=4, expand=True,
        )
        self.task = self.bar.add_task("train", total=total, stats="")
        self.bar.start()

    @property
    def active(self) -> bool:
        return self.bar is not None or self.log_every_s is not None

    def update(self, completed: int, stats: str) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=completed, stats=stats)
        now = time.perf_counter()
        if self.log_every_s is not None and now - self._last_log >= self.log_every_s:
            self._last_log = now
            rate = (completed - self.start) / (now - self._t0)
            eta = _duration((self.total - completed) / rate) if rate > 0 else "unknown"
            pct = 100.0 * completed / self.total if self.total else 0.0
            print(f"train: {completed}/{self.total} {self.unit} ({pct:.0f}%), {rate:,.1f} {self.unit}/s, "
                  f"ETA {eta}; {stats}", flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


# --------------------------------------------------------------------------------------------------
# The trainer
# --------------------------------------------------------------------------------------------------
class Trainer:
    """Drives one off-policy agent from an :class:`~agents.parallel.ExperienceSource` (Sect. 2.2.2).

    ``env_factory`` builds the *evaluation* envs (separately seeded: episode ``i`` of every evaluation
    is reset with ``seed + EVAL_SEED_OFFSET + i``, deterministic actions, no noise); the source owns
    the training envs.
    """

    def __init__(
        self,
        config: TrainConfig,
        env_factory: Callable[[], gym.Env],
        agent: OffPolicyAgent,
        source: ExperienceSource,
        out_dir: str | Path,
        *,
        resume: bool = False,
        quiet: bool = False,
        progress: bool | None = None,
        log_flush_s: float = 10.0,
        initial_transitions: list[Any] | None = None,
    ) -> None:
        self.config = config
        self.env_factory = env_factory
        self.agent = agent
        self.source = source
        self.out_dir = Path(out_dir)
        self.resume = resume
        self.quiet = quiet
        self.show_progress = (not quiet and sys.stderr.isatty()) if progress is None else progress
        #: one line every ~30 s on stdout when it is not a terminal (a log), unless quiet or progress is given
        self.log_progress = not quiet and progress is None and not sys.stdout.isatty()
        self._stop: _StopSignals | None = None
        self.log_flush_s = log_flush_s
        # counters (all restored on resume)
        self.env_steps = 0
        self.n_episodes = 0
        self.n_updates = 0
        self.update_debt = 0.0
        self.last_broadcast = 0
        self.next_eval = config.eval_every or math.inf
        self.next_checkpoint = config.checkpoint_every or math.inf
        self.best_eval_return = -math.inf  #: mean return of the evaluation that wrote best.pt
        self.wall_offset = 0.0
        self.episode_rows: list[dict[str, Any]] = []
        self.eval_rows: list[dict[str, Any]] = []
        self.buffer: Any = None
        self.loop_wall_s = 0.0
        self.loop_steps = 0
        self._loop_t0: float | None = None
        self._loop_steps0 = 0
        self.extra_meta: dict[str, Any] = {}
        #: put into the replay buffer before the first env step of a fresh run (expert demonstrations)
        self.initial_transitions: list[Any] = list(initial_transitions or [])

    # ---- top level ------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Train to the budget; returns the summary (also written to ``summary.json``)."""
        self._stop = stop = _StopSignals()
        try:
            with output_lock(self.out_dir), stop:
                return self._run(stop)
        except _Interrupt as exc:  # outside the loop, or a second signal: the state may be half-built
            note = ("interrupted again while saving or evaluating: stopped without saving" if stop.deferred else "")
            if (self.out_dir / RESUME_FILE).is_file():
                note = (note or "nothing new to save") + f"; the last checkpoint {str(self.out_dir / RESUME_FILE)!r} is kept"
            raise TrainingInterrupted(exc.signum, None, self._budget_done(), self._budget_total(),
                                      self._budget_unit(), note) from None

    def _run(self, stop: _StopSignals) -> dict[str, Any]:
        self._prepare()
        log_every = progress_log_interval() if self.log_progress else None
        progress = _Progress(self.show_progress, self._budget_total(), self._budget_unit(), log_every,
                             self._budget_done())
        try:
            stop.deferred = True  # from here on a signal stops the loop at its next iteration, which saves
            self._start_source(stop)
            try:
                self._loop(progress)
            except Exception:
                if stop.signum is None:
                    raise  # else the signal stopped the workers too (SIGTERM to the process group): save
            if stop.signum is not None:
                progress.close()
                self._checkpoint()
                approx = (f"with {self.config.workers} workers the resume is approximate (their episodes in flight "
                          "are lost)") if self.config.workers > 1 else ""
                raise TrainingInterrupted(stop.signum, self.out_dir / RESUME_FILE, self._budget_done(),
                                          self._budget_total(), self._budget_unit(), approx)
            self._end_loop()
            progress.close()
            final_eval = self._final_checkpoint()  # while the source still holds its state
        finally:
            progress.close()
            self.source.close()
        return self._finish(final_eval)

    # The steps of a run, also driven one seed at a time by agents.seed_batch_run (several seeds, one learner).
    def _prepare(self) -> None:
        """Seed, build (or resume), write the config; start the clocks."""
        self._seed()
        self._build()
        self._write_config()
        self._start_clocks()

    def _start_clocks(self) -> None:
        self._t0 = time.perf_counter()
        self._last_flush = self._last_progress = self._t0
        self._steps0 = self.env_steps

    def _start_source(self, stop: _StopSignals) -> None:
        """Evaluate the initial policy (a fresh run) and start the experience source."""
        if self.env_steps == 0 and self.config.eval_every > 0 and not self.eval_rows:
            self._evaluate()  # the initial policy (e.g. the cloned actor of init = "imitation") at step 0
        with stop.children_without_sigint():
            self.source.start(self.agent.actor_state())

    def _end_loop(self) -> None:
        if self._loop_t0 is not None:  # the learning loop alone, from the first data (benchmarks)
            self.loop_wall_s = time.perf_counter() - self._loop_t0
            self.loop_steps = self.env_steps - self._loop_steps0

    # ---- seed -----------------------------------------------------------------------------------
    def _seed(self) -> None:
        # One intra-op thread: tiny matmuls get *slower* with more threads on small CPUs (measured).
        torch.set_num_threads(1)
        torch.manual_seed(self.config.seed)
        np.random.seed(self.config.seed % 2**32)

    # ---- build ----------------------------------------------------------------------------------
    def _build(self) -> None:
        from agents.replay import ReplayBuffer

        cfg = self.config.agent_config
        if isinstance(self.source, InlineSource) and not isinstance(self.source.env_factory, RecordingFactory):
            self.source.env_factory = RecordingFactory(self.source.env_factory)  # exact mid-episode resume
        probe = self.env_factory()
        try:
            replay_seed = int(np.random.SeedSequence([self.config.seed, 7]).generate_state(1)[0])
            self.buffer = ReplayBuffer.for_spaces(probe.observation_space, probe.action_space, cfg.buffer_size,
                                                  replay_seed)
        finally:
            probe.close()
        resume_path = self.out_dir / RESUME_FILE
        if self.resume:
            if not resume_path.exists():
                raise ResumeError(f"nothing to resume: {str(resume_path)!r} does not exist")
            self._load_resume(resume_path)
        elif resume_path.exists():
            raise ResumeError(f"{str(self.out_dir)!r} already holds a run (resume.pt): use --resume or another --out")
        else:
            self.buffer.add_many(self.initial_transitions)

    def _write_config(self) -> None:
        atomic_write_text(self.out_dir / "config.toml", config_to_toml(self.config))
        atomic_write_json(self.out_dir / "config.json", self.config.model_dump(mode="json"))
        self._write_manifest()

    def _write_manifest(self, **extra: Any) -> None:
        atomic_write_json(self.out_dir / "manifest.json", manifest(
            self.config, seeds=[self.config.seed], kind="train", env_id=self._env_id(), resumed=self.resume,
            **extra))

    # ---- loop -----------------------------------------------------------------------------------
    def _done(self) -> bool:
        c = self.config
        if c.steps is not None:
            return self.env_steps >= c.steps
        return self.n_episodes >= (c.episodes or 0)

    def _loop(self, progress: _Progress) -> None:
        c, cfg = self.config, self.config.agent_config
        inline = isinstance(self.source, InlineSource)
        # In-process: one env step, then its updates (classic DDPG interleaving, exactly reproducible).
        # Workers: whatever has arrived, up to one chunk per worker, waiting at most 50 ms.
        max_items = 1 if inline else c.chunk_size * self.source.num_workers
        timeout = 0.0 if inline else 0.05
        stop = self._stop
        while not self._done() and (stop is None or stop.signum is None):
            k = max_items if c.steps is None else min(max_items, c.steps - self.env_steps)
            n = self._collect(k, timeout)
            for _ in range(self._updates_due(n)):
                self.agent.update(self.buffer.sample(cfg.batch_size))
                self.n_updates += 1
            self._after_step()
            now = time.perf_counter()
            if progress.active and now - self._last_progress >= 0.25:
                progress.update(self._budget_done(), self._stats_text())
                self._last_progress = now
        progress.update(self._budget_done(), self._stats_text())

    def _collect(self, k: int, timeout: float = 0.0) -> int:
        """Poll up to ``k`` transitions into the buffer and log the episodes they finish; returns how many."""
        polled = self.source.poll(k, timeout)
        n = len(polled.transitions)
        if self._loop_t0 is None and n:  # worker start-up is not part of the loop's rate
            self._loop_t0, self._loop_steps0 = time.perf_counter(), self.env_steps + n
        if n:
            self.buffer.add_many(polled.transitions)
            self.env_steps += n
        for record in polled.episodes:
            self._log_episode(record)
        return n

    def _updates_due(self, n: int) -> int:
        """The gradient updates owed for ``n`` new env steps: ``updates_per_step`` per step received, once the
        buffer holds more than ``learning_starts`` transitions (SB3's convention, so benchmarks match)."""
        cfg = self.config.agent_config
        due = 0
        if n and len(self.buffer) > max(cfg.learning_starts, cfg.batch_size - 1):
            self.update_debt += n * cfg.updates_per_step
            while self.update_debt >= 1.0:
                due += 1
                self.update_debt -= 1.0
        return due

    def _after_step(self) -> None:
        """Broadcast the actor, evaluate, checkpoint and flush the logs when each is due."""
        c = self.config
        if self.env_steps - self.last_broadcast >= c.broadcast_every:
            self.source.broadcast(self.agent.actor_state())
            self.last_broadcast = self.env_steps
        if self.env_steps >= self.next_eval:
            self._evaluate()
            while self.next_eval <= self.env_steps:
                self.next_eval += c.eval_every
        if self.env_steps >= self.next_checkpoint:
            self._checkpoint()
            while self.next_checkpoint <= self.env_steps:
                self.next_checkpoint += c.checkpoint_every
        if time.perf_counter() - self._last_flush >= self.log_flush_s:
            self._flush_logs()

    def _log_episode(self, record: EpisodeRecord) -> None:
        self.n_episodes += 1
        self.episode_rows.append({
            "episode": self.n_episodes, "env_steps": self.env_steps, "return": record.episode_return,
            "success": int(record.success), "collision": int(record.collision),
            "physics_fault": int(record.physics_fault), "wall_time_s": round(self._wall(), 3),
            "worker": record.worker, "length": record.length, "tool_path_length": record.tool_path_length,
            "time_s": record.time_s, "terminated": int(record.terminated), "start_distance": record.start_distance,
        })

    def _evaluate(self) -> dict[str, Any] | None:
        c = self.config
        if c.eval_episodes <= 0:
            return None
        result = evaluate_policy(self.agent, self.env_factory, c.eval_episodes, c.seed + EVAL_SEED_OFFSET)
        row = {k: result[k] for k in EVAL_FIELDS if k in result}
        row.update(env_steps=self.env_steps, episodes=self.n_episodes, wall_time_s=round(self._wall(), 3),
                   eval_episodes=result["episodes"])
        self.eval_rows.append(row)
        if result["return_mean"] > self.best_eval_return:
            self.best_eval_return = float(result["return_mean"])
            self._save_agent(BEST_FILE)
        self._flush_logs()
        return result

    # ---- checkpoint / resume ----------------------------------------------------------------------
    def _checkpoint(self) -> None:
        """resume.pt first (one atomic file with everything), then agent.pt and the logs."""
        state = {
            "format_version": FORMAT_VERSION,
            "config": self.config.model_dump(mode="json"),
            "config_hash": config_hash(self.config),
            "counters": {
                "env_steps": self.env_steps, "n_episodes": self.n_episodes, "n_updates": self.n_updates,
                "update_debt": self.update_debt, "last_broadcast": self.last_broadcast,
                "next_eval": self.next_eval, "next_checkpoint": self.next_checkpoint, "wall_time_s": self._wall(),
                "best_eval_return": self.best_eval_return,
            },
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict() if self.config.save_buffer else None,
            "source": self.source.state_dict(),
            "env_replay": self._env_replay_log(),
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
            "episode_rows": self.episode_rows,
            "eval_rows": self.eval_rows,
            "extra_meta": self.extra_meta,
        }
        buf = io.BytesIO()
        torch.save(state, buf)
        atomic_write_bytes(self.out_dir / RESUME_FILE, buf.getvalue())
        self._save_agent()
        self._flush_logs()

    def _env_replay_log(self) -> dict[str, Any] | None:
        """Between episodes, the inline env's carry and generator states (mid-episode the source pickles the
        env, i.e. its replay log, itself: :mod:`agents.episode_replay`); None otherwise."""
        source = self.source
        if not isinstance(source, InlineSource) or source.rollout is None or not source.at_episode_boundary:
            return None
        env = source.rollout.env
        return env.replay_log() if isinstance(env, RecordingEnv) else None

    def _save_agent(self, name: str = AGENT_FILE) -> None:
        from agents.checkpoint import save_agent

        factory = self.env_factory
        env_kwargs = factory.as_dict() if isinstance(factory, EnvFactory) else {}
        save_agent(
            self.out_dir / name, self.agent, policy=self.config.policy, env_id=self._env_id(),
            env_kwargs=env_kwargs, config=self.config.agent_config,
            extra={"train_config": self.config.model_dump(mode="json"), "env_steps": self.env_steps,
                   "episodes": self.n_episodes, "updates": self.n_updates, **self.extra_meta},
        )

    def _load_resume(self, path: Path) -> None:
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001
            raise ResumeError(f"cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from exc
        if state.get("format_version") != FORMAT_VERSION:
            raise ResumeError(f"{str(path)!r} has format_version {state.get('format_version')}, expected {FORMAT_VERSION}")
        old, new = state["config"], self.config.model_dump(mode="json")
        old = {**{k: _field_default(k) for k in new if k not in old}, **old}  # a run from before a field was added
        changed = sorted(k for k in set(old) | set(new) if k not in RESUMABLE_KEYS and old.get(k) != new.get(k))
        if changed:
            raise ResumeError(f"cannot resume {str(self.out_dir)!r} with a different config: {', '.join(changed)} "
                              f"changed (only {', '.join(sorted(RESUMABLE_KEYS))} may change)")
        counters = state["counters"]
        self.env_steps = int(counters["env_steps"])
        self.n_episodes = int(counters["n_episodes"])
        self.n_updates = int(counters["n_updates"])
        self.update_debt = float(counters["update_debt"])
        self.last_broadcast = int(counters["last_broadcast"])
        c = self.config
        # Schedules: keep the saved ones unless their period was changed on resume.
        self.next_eval = counters["next_eval"] if c.eval_every == old.get("eval_every") else (
            (self.env_steps // c.eval_every + 1) * c.eval_every if c.eval_every else math.inf)
        self.next_checkpoint = counters["next_checkpoint"] if c.checkpoint_every == old.get("checkpoint_every") else (
            (self.env_steps // c.checkpoint_every + 1) * c.checkpoint_every if c.checkpoint_every else math.inf)
        self.wall_offset = float(counters["wall_time_s"])
        self.best_eval_return = float(counters.get("best_eval_return", -math.inf))
        self.agent.load_state_dict(state["agent"])
        if state["buffer"] is not None:
            self.buffer.load_state_dict(state["buffer"])
        try:
            self.source.load_state_dict(state["source"])
        except ValueError as exc:
            raise ResumeError(f"cannot resume the experience source: {exc}") from None
        replay = state.get("env_replay")
        if replay is not None and isinstance(self.source, InlineSource) \
                and isinstance(self.source.env_factory, RecordingFactory) and not state["source"].get("mid_episode"):
            self.source.env_factory.pending = replay  # the env built on start continues from its carry state
        if c.workers > 1:
            print(f"resume: with {c.workers} workers the resume is approximate: the episodes in flight at the "
                  "checkpoint are lost and worker timing decides which experience arrives when (exact with "
                  "workers = 1)", file=sys.stderr, flush=True)
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        self.episode_rows = list(state["episode_rows"])
        self.eval_rows = list(state["eval_rows"])
        self.extra_meta = dict(state.get("extra_meta", {}))

    # ---- finish ---------------------------------------------------------------------------------
    def _final_checkpoint(self) -> dict[str, Any] | None:
        final_eval = None
        if not self.eval_rows or self.eval_rows[-1]["env_steps"] != self.env_steps:
            final_eval = self._evaluate()
        self._checkpoint()
        return final_eval

    def _finish(self, final_eval: dict[str, Any] | None) -> dict[str, Any]:
        wall = self._wall()
        summary = {
            "out_dir": str(self.out_dir),
            "env_id": self._env_id(),
            "policy": self.config.policy,
            "algo": self.config.algo,
            "workers": self.config.workers,
            "seed": self.config.seed,
            "env_steps": self.env_steps,
            "episodes": self.n_episodes,
            "updates": self.n_updates,
            "wall_time_s": wall,
            "steps_per_s": self.env_steps / wall if wall > 0 else math.nan,
            "loop_wall_s": self.loop_wall_s,
            "loop_steps_per_s": self.loop_steps / self.loop_wall_s if self.loop_wall_s > 0 else math.nan,
            "last_eval": self.eval_rows[-1] if self.eval_rows else None,
            "final_eval_ran": final_eval is not None,
            "agent_checkpoint": str(self.out_dir / AGENT_FILE),
            "best_checkpoint": str(self.out_dir / BEST_FILE) if math.isfinite(self.best_eval_return) else None,
            "best_eval_return": self.best_eval_return if math.isfinite(self.best_eval_return) else None,
        }
        if self.episode_rows:
            last = self.episode_rows[-100:]
            summary["train_return_last100"] = float(np.mean([r["return"] for r in last]))
            summary["train_success_last100"] = float(np.mean([r["success"] for r in last]))
        atomic_write_json(self.out_dir / "summary.json", finite_or_none(summary))  # strict JSON: no NaN
        self._write_manifest(wall_time_s=wall, env_steps=self.env_steps)
        return summary

    # ---- helpers --------------------------------------------------------------------------------
    def _wall(self) -> float:
        return self.wall_offset + (time.perf_counter() - self._t0)

    def _flush_logs(self) -> None:
        atomic_write_text(self.out_dir / "episodes.csv", _csv_text(EPISODE_FIELDS, self.episode_rows))
        atomic_write_text(self.out_dir / "eval.csv", _csv_text(EVAL_FIELDS, self.eval_rows))
        self._last_flush = time.perf_counter()

    def _env_id(self) -> str:
        factory = self.env_factory
        if isinstance(factory, EnvFactory):
            return factory.registered_id()
        return str(getattr(factory, "env_id", "custom"))

    def _budget_total(self) -> int:
        return int(self.config.steps if self.config.steps is not None else self.config.episodes or 0)

    def _budget_unit(self) -> str:
        return "steps" if self.config.steps is not None else "episodes"

    def _budget_done(self) -> int:
        return self.env_steps if self.config.steps is not None else self.n_episodes

    def _stats_text(self) -> str:
        rows = self.episode_rows[-20:]
        wall = time.perf_counter() - self._t0
        rate = (self.env_steps - self._steps0) / wall if wall > 0 else 0.0
        if not rows:
            return f"ep 0  {rate:,.0f} steps/s"
        ret = np.mean([r["return"] for r in rows])
        succ = np.mean([r["success"] for r in rows])
        return f"ep {self.n_episodes}  return {ret:,.1f}  success {succ:.0%}  {rate:,.0f} steps/s"


def _probe_env(factory: EnvFactory, field_name: str) -> gym.Env:
    """``factory()``, with an env that refuses its keyword arguments reported as a :class:`ConfigError`."""
    try:
        return factory()
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{field_name} {factory.env_kwargs!r}: {exc}") from None


#: the options that start a run from expert data (its first replay transitions and, with ``ddpg.bc_alpha > 0``,
#: the (state, action) pairs of the actor loss's behaviour-cloning term, A17): at most one per run
EXPERT_DATA_OPTIONS = {
    "imitation": "init = 'imitation'",  # the planner expert's data set D (Sect. 2.2.3)
    "scripted_init": "init = 'scripted'",  # the scripted controller's clone + DAgger data (A19)
    "scripted_demos": "demos = 'scripted'",  # the scripted controller's demonstrations (A18)
}


def expert_data_source(config: TrainConfig) -> str | None:
    """Which of :data:`EXPERT_DATA_OPTIONS` gives this run its expert data (None: none); a ``ValueError`` when
    more than one is set (the config validator refuses that, but a config changed after validation is not
    re-checked: one would silently replace the other's behaviour-cloning data)."""
    chosen = [key for key, on in (("imitation", config.init == "imitation"), ("scripted_init", config.init == "scripted"),
                                  ("scripted_demos", config.demos == "scripted")) if on]
    if len(chosen) > 1:
        raise ValueError(" and ".join(EXPERT_DATA_OPTIONS[k] for k in chosen) + " each give the run its expert "
                         "(behaviour-cloning) data: set one of init = 'imitation', init = 'scripted' or "
                         "demos = 'scripted'")
    return chosen[0] if chosen else None


def _field_default(name: str) -> Any:
    """The JSON value of :class:`TrainConfig` field ``name``'s default (what a config written before the field
    existed meant)."""
    value = TrainConfig.model_fields[name].get_default(call_default_factory=True)
    return value.model_dump(mode="json") if hasattr(value, "model_dump") else value


def build_trainer(
    config: TrainConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    quiet: bool = False,
    progress: bool | None = None,
) -> Trainer:
    """Wire a :class:`Trainer` from a config: env factory, agent, experience source, and the expert data of
    :func:`expert_data_source` (initial replay transitions, the ``bc_alpha`` pairs; imitation init).
    ``ensemble > 1``: an :class:`~agents.ensemble_run.EnsembleTrainer` of that many member Trainers (A35)."""
    if config.ensemble > 1:
        from agents.ensemble_run import EnsembleTrainer

        return EnsembleTrainer(config, out_dir, resume=resume, quiet=quiet, progress=progress)  # type: ignore[return-value]
    expert = expert_data_source(config)
    factory = EnvFactory.from_config(config)
    train_factory = factory.with_kwargs(with_lead_path(config.train_env_kwargs, config))
    probe = _probe_env(factory, "env_kwargs")
    try:
        agent = build_agent(config, probe)
    finally:
        probe.close()
    if train_factory is not factory:
        _probe_env(train_factory, "train_env_kwargs").close()
    extra: dict[str, Any] = {}
    demos: list = []  # initial replay transitions
    wants_bc = config.algo == "ddpg" and config.ddpg.bc_alpha > 0
    bc_data: tuple[np.ndarray, np.ndarray] | None = None  # the bc_alpha term's (states, actions), from `expert`
    if expert == "imitation":
        imitation = run_imitation_config(config, factory)
        if not resume:
            info = init_from_expert(agent, config, factory, Path(out_dir), quiet=quiet)
            extra["imitation"] = info if isinstance(info, dict) else {}
            if config.imitation.replay_demos:
                from agents.imitation import demonstrations

                demos = demonstrations(config.damper, config.difficulty, imitation)
                extra["imitation"]["replay_demos"] = len(demos)
        if wants_bc:
            from agents.imitation import expert_labels

            bc_data = expert_labels(config.damper, config.difficulty, imitation)
    elif expert == "scripted_init":
        from agents.demos import clone_scripted

        bc_file = Path(out_dir) / "scripted_bc.npz"  # the bc_alpha data, kept for an exact resume
        if not resume:
            info, transitions, states, actions = clone_scripted(agent, config, log=None if quiet else print)
            extra["imitation"] = info
            demos = transitions if config.imitation.replay_demos else []
            atomic_save_npz(bc_file, states=states, actions=actions)
            atomic_write_json(Path(out_dir) / "imitation.json", info)
            bc_data = (states, actions)
        elif wants_bc:
            with np.load(bc_file) as data:
                bc_data = (data["states"], data["actions"])
    elif expert == "scripted_demos" and (not resume or wants_bc):  # a resumed buffer has the transitions
        from agents.demos import scripted_demonstrations

        transitions, states, actions = scripted_demonstrations(config.policy, config.damper, config.difficulty,
                                                               config.demo_episodes, config.seed, config.env_kwargs)
        if not resume:
            demos = transitions
            extra["demos"] = {"source": "scripted", "episodes": config.demo_episodes, "transitions": len(transitions)}
        bc_data = (states, actions)
    if config.init_from is not None and not resume:
        extra["init_from"] = init_from_checkpoint(agent, config)
    if wants_bc and bc_data is not None:
        agent.set_bc_data(*bc_data)
    source = make_source(train_factory, agent, config.workers, config.seed, chunk_size=config.chunk_size)
    trainer = Trainer(config, factory, agent, source, out_dir, resume=resume, quiet=quiet, progress=progress,
                      initial_transitions=demos)
    trainer.extra_meta.update(extra)
    return trainer

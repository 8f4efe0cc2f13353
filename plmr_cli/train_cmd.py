"""``plmr train`` and ``plmr evaluate``: thin commands over :mod:`agents.trainer` and :mod:`agents.evaluate`."""
from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from plmr_cli.common import (
    DamperName,
    DifficultyName,
    PolicyName,
    check_cache_env,
    check_writable,
    remove_if_empty,
    strict_json,
)
from plmr_cli.errors import Interrupted, Stopped, UserError, bad_value
from plmr_cli.main import app


class AlgoName(str, Enum):
    ddpg = "ddpg"
    dqn = "dqn"
    ddqn = "ddqn"


class BackendName(str, Enum):
    local = "local"
    ray = "ray"


class InitName(str, Enum):
    none = "none"
    imitation = "imitation"
    scripted = "scripted"


SUB_POLICIES = ("global", "approach", "tighten")  #: sim2d.tasks.SUBTASKS, copied to keep `plmr --help` free of sim2d (tested equal)


def _value(option: Enum | None) -> str | None:
    return None if option is None else option.value


def _parse_sub_policies(items: list[str] | None) -> dict[str, str] | None:
    if not items:
        return None
    out: dict[str, str] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or name not in SUB_POLICIES or not path:
            raise bad_value("--sub-policy", item, f"NAME=PATH with NAME one of {', '.join(SUB_POLICIES)}")
        if not Path(path).is_file():
            raise UserError(f"--sub-policy {name}: checkpoint {path!r} does not exist")
        out[name] = str(Path(path).resolve())  # absolute: a resumed run may start elsewhere
    return out


def _check_sub_policy_for(config: Path | None, overrides: dict[str, Any], base: Any, sub_policy: list[str]) -> None:
    """--sub-policy with a policy other than the master: one line naming the option."""
    from agents.run_config import ConfigError, make_config

    try:
        policy = make_config(config, overrides, base=base).policy
    except ConfigError:
        return
    if policy != "master":
        raise bad_value("--sub-policy", sub_policy[0], f"only with --policy master (this run trains {policy!r})")


def _warn_no_updates(cfg: Any, summary: dict[str, Any]) -> None:
    """One warning line on stderr when a run ended without a gradient update (budget <= learning_starts)."""
    import sys

    if summary.get("updates") or not summary.get("env_steps"):
        return
    agent = cfg.agent_config
    section = "ddpg" if cfg.algo == "ddpg" else "dqn"
    print(f"plmr: warning: this run made no gradient updates: {summary['env_steps']} env steps, updates start after "
          f"{section}.learning_starts {agent.learning_starts} (and batch_size {agent.batch_size})", file=sys.stderr)


def _rate(x: Any) -> str:
    return f"{x:.0f}" if isinstance(x, (int, float)) and math.isfinite(x) else "n/a"


def _fmt(x: Any, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{100 * x:.1f}%" if pct else f"{x:.3g}" if isinstance(x, float) else str(x)


@app.command("train")
def train(
    policy: PolicyName | None = typer.Option(None, "--policy", help="Policy to train (default: global)."),
    damper: DamperName | None = typer.Option(None, "--damper", help="Damper model (default: FD-5)."),
    difficulty: DifficultyName | None = typer.Option(None, "--difficulty", help="Task difficulty (default: low)."),
    algo: AlgoName | None = typer.Option(None, "--algo", help="Algorithm (default: ddqn for master, else ddpg)."),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Budget in env steps (default 100000)."),
    episodes: int | None = typer.Option(None, "--episodes", min=1, help="Budget in training episodes."),
    workers: int | None = typer.Option(None, "--workers", min=1, max=64, help="Parallel workers (1 = in-process, deterministic)."),
    seed: int | None = typer.Option(None, "--seed", min=0, help="Run seed (default 0)."),
    seeds: str | None = typer.Option(None, "--seeds", metavar="S1,S2,...", help="Train these seeds of one config "
                                     "in one process, one batched learner (1 worker each); seed S is written to "
                                     "OUT/sS as --seed S --out OUT/sS would write it (docs/seed_batch.md)."),
    config: Path | None = typer.Option(None, "--config", help="TOML run config; command-line options override it."),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default runs/<policy>-<damper>-<difficulty>-s<seed>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last checkpoint."),
    sub_policy: list[str] | None = typer.Option(None, "--sub-policy", metavar="NAME=PATH", help="Master only: NAME=CHECKPOINT, for global, approach and tighten."),
    init: InitName | None = typer.Option(None, "--init", help="Actor init: imitation (the RRT-forest expert, global only), scripted (cloning + DAgger of the scripted controller, departure A19) or none."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary."),
    backend: BackendName = typer.Option(BackendName.local, "--backend", help="Where the APCE workers run: local "
                                        "(processes) or ray (Ray actors, learner here; pip install 'plmr[ray]')."),
    address: str | None = typer.Option(None, "--address", help="Ray only: the cluster to join ('auto', or HOST:PORT "
                                       "of `ray start --head`); default: start a local Ray."),
) -> None:
    """Train one policy (DDPG operation policy or DQN/DDQN master) with the APCE workers."""
    from agents.checkpoint import CheckpointError
    from agents.io import OutputLocked
    from agents.run_config import ConfigError, make_config
    from agents.trainer import ResumeError, TrainingInterrupted, build_trainer

    seed_list = _parse_seeds(seeds, seed, backend) if seeds is not None else None
    if seed_list is not None:
        seed = seed_list[0]  # the config's seed field; each seed's own run gets its own
    if address is not None and backend is not BackendName.ray:
        raise bad_value("--address", address, "only with --backend ray")
    if backend is BackendName.ray:
        from agents.ray_source import RayUnavailable, probe, require_ray

        try:
            require_ray()
            if address not in (None, "auto", "local"):
                probe(address)
        except RayUnavailable as exc:
            raise UserError(str(exc)) from None
    overrides: dict[str, Any] = {
        "policy": _value(policy), "damper": _value(damper), "difficulty": _value(difficulty), "algo": _value(algo),
        "workers": workers, "seed": seed, "init": _value(init), "sub_policies": _parse_sub_policies(sub_policy),
    }
    overrides.update(steps=steps, episodes=episodes)  # a budget given here replaces the file's
    try:
        base = None
        own = out if seed_list is None or out is None else out / f"s{seed_list[0]}"
        if resume and config is None and own is not None and (own / "config.json").is_file():
            try:
                base = json.loads((own / "config.json").read_text(encoding="utf-8"))  # the run's own config
            except (OSError, ValueError) as exc:
                raise UserError(f"cannot resume {str(out)!r}: its config.json is unreadable ({type(exc).__name__}): "
                                "allowed the config.json a plmr run wrote") from None
        cfg = make_config(config, overrides, base=base)
    except ConfigError as exc:
        if sub_policy:  # the config refuses sub_policies for another policy: name the option instead
            _check_sub_policy_for(config, {**overrides, "sub_policies": None}, base, sub_policy)
        raise UserError(str(exc)) from None
    if cfg.ensemble > 1 and (seed_list is not None or backend is BackendName.ray):
        raise bad_value("ensemble", cfg.ensemble, "1 with --seeds or --backend ray (an ensemble trains its members "
                        "one after another, in this process)")
    if seed_list is not None:
        from agents.seed_batch_run import check_batchable

        try:
            check_batchable(cfg, seed_list)
        except ConfigError as exc:
            raise UserError(str(exc)) from None
    if cfg.init == "imitation":
        check_cache_env()  # the expert's dataset and forest are cached under $PLMR_CACHE_DIR
    if out is None:
        if resume:
            raise UserError("--resume needs --out FOLDER (the run to continue)")
        out = Path("runs") / (f"{cfg.policy}-{cfg.damper}-{cfg.difficulty}" + ("" if seed_list else f"-s{cfg.seed}"))
    created = not out.exists()
    check_writable(out)

    try:
        if seed_list is not None:
            from agents.seed_batch_run import SeedBatch

            summaries = SeedBatch.of_seeds(cfg, seed_list, out, resume=resume, quiet=quiet).run()
            if not quiet:
                for summary in summaries:
                    _report(cfg, summary)
            return
        trainer = build_trainer(cfg, out, resume=resume, quiet=quiet)
        if backend is BackendName.ray:  # the same workers as Ray actors (agents.ray_source), learner here
            from agents.ray_source import RaySource

            src = trainer.source
            trainer.source = RaySource(src.env_factory, src.agent, cfg.workers, cfg.seed, chunk_size=cfg.chunk_size,
                                       address=address)
        summary = trainer.run()
    except (ConfigError, ResumeError, OutputLocked, CheckpointError) as exc:
        raise UserError(str(exc)) from None
    except PermissionError as exc:
        raise UserError(f"cannot write to {exc.filename or str(out)!r}: {exc.strerror}") from None
    except MemoryError:
        sizes = f"ddpg.buffer_size {cfg.ddpg.buffer_size}" if cfg.algo == "ddpg" else f"dqn.buffer_size {cfg.dqn.buffer_size}"
        raise UserError(f"not enough memory for this run ({sizes}): allowed a smaller replay buffer") from None
    except _ray_unavailable() as exc:
        raise UserError(str(exc)) from None
    except TrainingInterrupted as exc:
        raise Interrupted(str(exc), exc.signum) from None
    except Stopped as exc:  # while preparing the run (imitation, cloning, the first env)
        raise Interrupted(f"{exc.name} while preparing the run: nothing to save yet (no training step ran)",
                          exc.signum) from None
    finally:
        if created:
            if seed_list is not None:
                for s in seed_list:
                    remove_if_empty(out / f"s{s}")
            remove_if_empty(out)  # a run that failed before writing anything leaves no folder behind
    if not quiet:
        _report(cfg, summary)


def _parse_seeds(text: str, seed: int | None, backend: BackendName) -> list[int]:
    """``--seeds 0,1,2`` as a list of distinct seeds, or a one-line error."""
    allowed = "comma-separated distinct seeds in 0..2147483647, e.g. 0,1,2"
    try:
        out = [int(part) for part in text.split(",")]
    except ValueError:
        raise bad_value("--seeds", text, allowed) from None
    if not out or any(not 0 <= s <= 2**31 - 1 for s in out) or len(set(out)) != len(out):
        raise bad_value("--seeds", text, allowed)
    if seed is not None:
        raise bad_value("--seed", seed, "one of --seed and --seeds, not both")
    if backend is not BackendName.local:
        raise bad_value("--backend", backend.value, "local with --seeds (the seeds train in this process)")
    return out


def _report(cfg: Any, summary: dict[str, Any]) -> None:
    """The one-line result of a run (and the warning of a run without updates)."""
    _warn_no_updates(cfg, summary)
    last = summary.get("last_eval") or {}
    typer.echo(
        f"trained {summary['policy']} ({summary['algo']}, {summary['workers']} worker(s)) on {summary['env_id']}: "
        f"{summary['env_steps']} env steps, {summary['episodes']} episodes, {summary['updates']} updates in "
        f"{summary['wall_time_s']:.1f} s ({_rate(summary['steps_per_s'])} steps/s); last eval return "
        f"{_fmt(last.get('return_mean'))}, success {_fmt(last.get('success_rate'), pct=True)}; "
        f"agent: {summary['agent_checkpoint']}"
        + (f"; best eval return {_fmt(summary['best_eval_return'])}: {summary['best_checkpoint']}"
           if summary.get("best_checkpoint") else "")
    )


def _ray_unavailable() -> type[Exception]:
    """agents.ray_source.RayUnavailable (a cluster lost or refused while starting the workers), if importable."""
    try:
        from agents.ray_source import RayUnavailable
    except ImportError:  # pragma: no cover
        return RuntimeError
    return RayUnavailable


class ActorKind(str, Enum):
    online = "online"
    target = "target"


@app.command("evaluate")
def evaluate(
    checkpoint: Path = typer.Argument(..., help="Agent checkpoint (agent.pt of a training run)."),
    episodes: int = typer.Option(20, "--episodes", min=1, max=100_000, help="Evaluation episodes."),
    seed: int = typer.Option(0, "--seed", min=0, help="Episode i is reset with seed + i."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (aggregates and rows)."),
    actor: ActorKind = typer.Option(ActorKind.online, "--actor",
                                    help="DDPG: the online actor, or the target actor (its Polyak average, A25)."),
    difficulty: DifficultyName | None = typer.Option(
        None, "--difficulty", help="Evaluate on this difficulty instead of the checkpoint's own (its targets and "
                                   "winds, sim2d/data/difficulty.toml; e.g. a high-trained policy on low tasks)."),
    beaufort: int | None = typer.Option(
        None, "--beaufort", min=0, max=5, help="Fix the mean wind at this Beaufort level's mid-band speed (0-5, "
                                               "as the wind sweep; direction and gusts stay random; 4 and 5 lie "
                                               "beyond every training range). Default: the difficulty's random wind."),
) -> None:
    """Evaluate a trained policy deterministically on separately seeded episodes."""
    from agents.checkpoint import CheckpointError, load_agent
    from agents.evaluate import evaluate_policy
    try:
        agent, meta = load_agent(checkpoint)
    except CheckpointError as exc:
        raise UserError(str(exc)) from None
    policy = agent
    if actor is ActorKind.target:
        if meta["algo"] != "ddpg":
            raise UserError(f"--actor target: allowed only for a DDPG checkpoint, {str(checkpoint)!r} is {meta['algo']}")
        policy = agent.target_policy()
    factory = _with_task(_factory_from_meta(meta, checkpoint), difficulty, beaufort)
    try:
        result = evaluate_policy(policy, factory, episodes, seed)
    except CheckpointError as exc:  # a master's sub-policy checkpoint
        raise UserError(str(exc)) from None
    task = {} if factory.env_id is not None else {"damper": factory.damper, "difficulty": factory.difficulty}
    if beaufort is not None:
        task.update(beaufort=beaufort, wind_speed_ms=factory.env_kwargs["wind"])
    result = {"checkpoint": str(checkpoint), "policy": meta["policy"], "algo": meta["algo"],
              "env_id": meta["env_id"], "actor": actor.value, **task, **result}
    if as_json:
        typer.echo(json.dumps(strict_json(result)))
        return
    rows = [
        ("episodes", _fmt(result["episodes"])), ("return", f"{_fmt(result['return_mean'])} ± {_fmt(result['return_std'])}"),
        ("success rate", _fmt(result["success_rate"], pct=True)), ("collision rate", _fmt(result["collision_rate"], pct=True)),
        ("physics-fault rate", _fmt(result["physics_fault_rate"], pct=True)),
        ("path length (m, successes)", f"{_fmt(result['path_length_mean'])} ± {_fmt(result['path_length_std'])}"),
        ("completion time (s, successes)", f"{_fmt(result['completion_time_mean'])} ± {_fmt(result['completion_time_std'])}"),
    ]
    where = "".join(f", {task[k]}" for k in ("damper", "difficulty") if k in task)
    wind = f", Beaufort {beaufort} ({task['wind_speed_ms']} m/s mean wind)" if beaufort is not None else ""
    typer.echo(f"{meta['policy']} ({meta['algo']}) on {meta['env_id']}{where}{wind}, seeds {seed}..{seed + episodes - 1}")
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        typer.echo(f"  {key:<{width}}  {value}")


def _with_task(factory: Any, difficulty: DifficultyName | None, beaufort: int | None) -> Any:
    """``factory`` on another difficulty and/or at a fixed mean wind (``plmr evaluate --difficulty/--beaufort``)."""
    if difficulty is None and beaufort is None:
        return factory
    if factory.env_id is not None:
        flag = "--difficulty" if difficulty is not None else "--beaufort"
        raise UserError(f"{flag}: allowed only for a checkpoint of a plmr env, this one is of {factory.env_id!r}")
    from reproductions.subpolicies import BEAUFORT_SWEEP

    if difficulty is not None:
        factory = factory.with_difficulty(difficulty.value)
    if beaufort is not None:
        factory = factory.with_kwargs({"wind": BEAUFORT_SWEEP[beaufort]})
    return factory


def _factory_from_meta(meta: dict[str, Any], checkpoint: Path) -> Any:
    """The env a checkpoint was trained on, from what the trainer stored in it."""
    from agents.checkpoint import trainer_env_factory
    from agents.trainer import EnvFactory

    stored = trainer_env_factory(meta)
    if stored is not None:
        try:
            return EnvFactory(**stored)
        except TypeError as exc:
            raise UserError(f"checkpoint {str(checkpoint)!r} has an unreadable env description: {exc}") from None
    kwargs = dict(meta.get("env_kwargs") or {})
    if str(meta["env_id"]).startswith("plmr/"):
        return EnvFactory(policy=str(meta["policy"]), env_kwargs=kwargs)
    return EnvFactory(env_id=str(meta["env_id"]), env_kwargs=kwargs)

"""``plmr bench env|train``: measured throughput, printed as a table or one JSON object."""
from __future__ import annotations

import json

import typer

from plmr_cli.main import app

bench_app = typer.Typer(help="Benchmarks: measured rates and ratios on this machine.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("env")
def bench_env(
    steps: int = typer.Option(3000, min=100, max=1_000_000, help="Control steps timed per env."),
    seed: int = typer.Option(0, min=0, help="Seed of the benchmark episodes."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Control steps per second of every env (wind on), against the bare pymunk space."""
    from sim2d.bench import format_env_bench, run_env_bench

    rows = run_env_bench(steps=steps, seed=seed)
    typer.echo(json.dumps({"env": rows}) if as_json else format_env_bench(rows))


@bench_app.command("train")
def bench_train(
    steps: int = typer.Option(1000, min=200, max=1_000_000, help="Env steps timed per measurement."),
    seed: int = typer.Option(0, min=0, help="Seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Our DDPG's training throughput against Stable-Baselines3's DDPG, learner and worker rates."""
    from agents.bench import format_train_bench, run_train_bench

    result = run_train_bench(steps=steps, seed=seed)
    typer.echo(json.dumps(result) if as_json else format_train_bench(result))

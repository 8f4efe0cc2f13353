"""``plmr reproduce fig4|fig5|table2|all``: a thin command over :func:`reproductions.runner.reproduce`."""
from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from plmr_cli.common import DamperName, DifficultyName, check_cache_env, check_mpl_backend, check_writable
from plmr_cli.errors import UserError
from plmr_cli.main import app


class Artefact(str, Enum):
    fig4 = "fig4"
    fig5 = "fig5"
    table2 = "table2"
    all = "all"


class BackendName(str, Enum):
    local = "local"
    ray = "ray"


class PresetName(str, Enum):
    smoke = "smoke"
    quick = "quick"
    paper = "paper"
    assisted = "assisted"
    paper_interface = "paper-interface"


@app.command("reproduce")
def reproduce(
    artefact: Artefact = typer.Argument(..., help="What to reproduce: fig4, fig5, table2 or all (+ claims.md)."),
    preset: PresetName = typer.Option(PresetName.quick, "--preset", help="Budgets, seeds and workers (reproductions/presets/*.toml)."),
    seeds: int | None = typer.Option(None, "--seeds", min=1, max=100, help="Training seeds (default: the preset's)."),
    first_seed: int | None = typer.Option(None, "--first-seed", min=0, max=1_000_000,
                                          help="First training seed (default: the preset's, 0): e.g. 10 trains seeds "
                                               "10, 11, ... that no shipped policy used."),
    dampers: list[DamperName] | None = typer.Option(None, "--damper", help="Only this Table 2 damper (repeatable; "
                                                    "default: the preset's)."),
    difficulties: list[DifficultyName] | None = typer.Option(None, "--difficulty", help="Only this Table 2 "
                                                             "difficulty (repeatable; default: the preset's)."),
    workers: int | None = typer.Option(None, "--workers", min=1, max=64, help="Jobs run in parallel (default: the preset's)."),
    out: Path = typer.Option(Path("results"), "--out", help="Results folder (artefacts; the policy cache goes in OUT/cache)."),
    cache_dir: Path | None = typer.Option(None, "--cache", help="Policy cache folder (default OUT/cache)."),
    resume: bool = typer.Option(False, "--resume", help="Continue interrupted training runs; skip artefacts already written by the same plan."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress lines."),
    policies: Path | None = typer.Option(None, "--policies", help="Evaluate the shipped policies of this folder "
                                         "(its index.csv, e.g. results/policies) instead of training: table2, fig5."),
    backend: BackendName = typer.Option(BackendName.local, "--backend", help="Where the jobs run: local (processes "
                                        "of this machine) or ray (Ray tasks; pip install 'plmr[ray]')."),
    address: str | None = typer.Option(None, "--address", help="Ray only: the cluster to join ('auto', or HOST:PORT "
                                       "of `ray start --head`); default: start a local Ray."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the jobs it would run and their estimated time; "
                                 "run and write nothing."),
) -> None:
    """Reproduce Fig. 4, Fig. 5 and/or Table 2 (and the claims report) with trained, cached policies."""
    from agents.io import OutputLocked
    from reproductions.preset import PresetError, load_preset
    from reproductions.runner import ReproduceError
    from reproductions.runner import reproduce as run

    try:
        chosen = load_preset(preset.value).with_overrides(
            seeds=seeds, workers=workers, first_seed=first_seed, dampers=[d.value for d in dampers or []],
            difficulties=[d.value for d in difficulties or []])
    except (PresetError, ValueError) as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    if policies is not None and chosen.first_seed != 0:
        raise UserError(f"invalid --first-seed {chosen.first_seed}: --policies evaluates the shipped policies' own "
                        "seeds (allowed: 0, or no --policies)")
    if address is not None and backend is not BackendName.ray:
        raise UserError(f"invalid --address {address!r}: allowed only with --backend ray")
    if address is not None and not address.strip():
        raise UserError("invalid --address '': allowed 'auto' or HOST:PORT of a Ray head")
    if backend is BackendName.ray:
        from reproductions.ray_backend import require_ray

        try:
            require_ray()
        except ReproduceError as exc:
            raise UserError(str(exc)) from None
    if dry_run:
        from reproductions.runner import describe_plan

        try:
            lines = describe_plan(artefact.value, chosen, out, cache_dir=cache_dir, policies=policies)
        except ReproduceError as exc:
            raise UserError(str(exc).splitlines()[0]) from None
        typer.echo("\n".join(lines))
        return
    check_mpl_backend()  # the figures
    check_cache_env()  # the imitation expert's cache, when set (it wins over --cache for the expert)
    check_writable(out, "output folder")
    if cache_dir is not None:
        check_writable(cache_dir, "cache folder")
    try:
        summary = run(artefact.value, chosen, out, cache_dir=cache_dir, resume=resume, quiet=quiet, policies=policies,
                      backend=backend.value, address=address)
    except OutputLocked as exc:
        raise UserError(str(exc)) from None
    except ReproduceError as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    except PermissionError as exc:
        raise UserError(f"cannot write to {exc.filename or str(out)!r}: {exc.strerror}") from None
    if not quiet:
        verdicts = ", ".join(f"{k} {v}" for k, v in summary["claims"].items())
        typer.echo(f"reproduced {artefact.value} (preset {chosen.name}) into {out} in {summary['wall_s']:.1f} s; "
                   f"claims: {verdicts}")

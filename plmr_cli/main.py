"""The ``plmr`` command line: thin commands that call into ``sim2d``, ``agents`` and ``reproductions``.

Every command module registers itself on :data:`app`; :func:`main` turns user errors (bad option
values, bad config files, unwritable folders) into one line on stderr and exit code 2.
"""
from __future__ import annotations

import sys

import click
import typer

from plmr_cli.errors import UserError

app = typer.Typer(
    name="plmr",
    help="Hierarchical RL under stochastic wind for a power line maintenance robot (Zheng & Wu, 2021).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _register() -> None:
    # Imported here so that `plmr --help` stays cheap and each module owns its commands.
    from plmr_cli import (  # noqa: F401
        bench_cmd,
        expert_cmd,
        info_cmd,
        render_cmd,
        reproduce_cmd,
        train_cmd,
    )


_register()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the Typer app, reporting user errors as one line."""
    try:
        app(args=argv, standalone_mode=False, prog_name="plmr")
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except click.exceptions.Abort:
        print("plmr: aborted", file=sys.stderr)
        return 130
    except click.exceptions.UsageError as exc:  # bad option / value / missing argument
        message = exc.format_message().splitlines()[0] if exc.format_message() else str(exc)
        cmd = exc.ctx.command_path if exc.ctx is not None else "plmr"
        print(f"{cmd}: error: {message}", file=sys.stderr)
        return 2
    except click.exceptions.ClickException as exc:
        print(f"plmr: error: {exc.format_message()}", file=sys.stderr)
        return exc.exit_code
    except UserError as exc:
        print(f"plmr: error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


def entry() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry()

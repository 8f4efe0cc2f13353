"""The ``plmr`` command line: thin commands that call into ``sim2d``, ``agents`` and ``reproductions``.

Every command module registers itself on :data:`app`; :func:`main` turns user errors (bad option
values, bad config files, unwritable folders) into one line on stderr and exit code 2.
"""
from __future__ import annotations

import sys

import typer

try:  # typer >= 0.2x vendors click; older releases raise click's own exceptions
    from typer.exceptions import TyperException as _CliError
except ImportError:  # pragma: no cover
    from click.exceptions import ClickException as _CliError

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
        scripted_cmd,
        train_cmd,
    )


_register()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the Typer app, reporting user errors as one line on stderr."""
    try:
        app(args=argv, standalone_mode=False, prog_name="plmr")
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        print("plmr: aborted", file=sys.stderr)
        return 130
    except _CliError as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help())
            return 0
        text = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        message = " ".join(text.split())  # one line, whatever the library wrapped
        cmd = ctx.command_path if ctx is not None else "plmr"
        print(f"{cmd}: error: {message}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2) or 2)
    except UserError as exc:
        print(f"plmr: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("plmr: interrupted", file=sys.stderr)
        return 130
    return 0


def entry() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry()

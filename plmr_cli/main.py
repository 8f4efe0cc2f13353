"""The ``plmr`` command line: thin commands that call into ``sim2d``, ``agents`` and ``reproductions``.

Every command module registers itself on :data:`app`; :func:`main` turns user errors (bad option
values, bad config files, unwritable folders) into one line on stderr and exit code 2.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

import typer

try:  # typer >= 0.2x vendors click; older releases raise click's own exceptions
    from typer.exceptions import TyperException as _CliError
except ImportError:  # pragma: no cover
    from click.exceptions import ClickException as _CliError

from plmr_cli.errors import Interrupted, Stopped, UserError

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
        policies_cmd,
        render_cmd,
        reproduce_cmd,
        scripted_cmd,
        train_cmd,
    )


_register()


#: where cffi enters Python from C for pymunk (collision handlers, sim2d.world): an exception raised in there
#: is printed and swallowed by cffi instead of reaching the command
_C_CALLBACK_FILE = os.path.join("pymunk", "_callbacks.py")
RESEND_DELAY_S = 0.01  #: how soon a signal that arrived inside such a callback is sent again


def _inside_c_callback(frame) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.endswith(_C_CALLBACK_FILE):
            return True
        frame = frame.f_back
    return False


def _raise_stopped(signum: int, frame) -> None:
    """Raise :class:`Stopped`; inside a pymunk callback, where cffi would swallow it (and the Ctrl-C would be
    lost), send the signal again a moment later instead, when the world step has returned."""
    if _inside_c_callback(frame):
        timer = threading.Timer(RESEND_DELAY_S, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    raise Stopped(signum)


def _given_value(exc: Exception, args: list[str]) -> str | None:
    """The value the user gave for the option a click ``BadParameter`` is about (the last one), if any."""
    param = getattr(exc, "param", None)
    opts = [*getattr(param, "opts", ()), *getattr(param, "secondary_opts", ())] if param is not None else []
    if not opts or getattr(param, "param_type_name", "option") != "option":
        return None
    value = None
    for i, arg in enumerate(args):
        for opt in opts:
            if arg == opt and i + 1 < len(args):
                value = args[i + 1]
            elif opt.startswith("--") and arg.startswith(opt + "="):
                value = arg[len(opt) + 1:]
    return value


def _with_value(message: str, exc: Exception, args: list[str]) -> str:
    """Name the value given in a range error ("Invalid value for '--x': ..." -> "Invalid value '65' for ...")."""
    value = _given_value(exc, args)
    if value is None or repr(value) in message or f"'{value}'" in message:
        return message
    head = "Invalid value for "
    if message.startswith(head):
        return f"Invalid value {value!r} for " + message[len(head):]
    return f"{message} (given: {value!r})"


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the Typer app, reporting user errors as one line on stderr.

    SIGINT and SIGTERM raise :class:`~plmr_cli.errors.Stopped` anywhere in a command (also when the shell
    started plmr with SIGINT ignored, as it does for ``cmd &`` in a script): one line, exit 130 / 143.
    A command that saves something on the way out (``plmr train``) reports what as
    :class:`~plmr_cli.errors.Interrupted`.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    old: dict[int, object] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            prev = signal.signal(sig, _raise_stopped)
            old[sig] = signal.SIG_DFL if prev is None else prev
    try:
        return _run(args)
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev)


def _run(args: list[str]) -> int:
    try:
        app(args=args, standalone_mode=False, prog_name="plmr")
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        print("plmr: interrupted: nothing to save", file=sys.stderr)
        return 130
    except _CliError as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help())
            return 0
        text = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        message = _with_value(" ".join(text.split()), exc, args)  # one line, whatever the library wrapped
        cmd = ctx.command_path if ctx is not None else "plmr"
        print(f"{cmd}: error: {message}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2) or 2)
    except Interrupted as exc:
        print(f"plmr: interrupted: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except UserError as exc:
        print(f"plmr: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except Stopped as exc:
        print(f"plmr: interrupted: {exc.name}: stopped; nothing to save (every file is written whole or not at all)",
              file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("plmr: interrupted: nothing to save", file=sys.stderr)
        return 130
    except BaseException as exc:
        if type(exc).__name__ != "TrainingInterrupted":  # agents.trainer's, from a command's training run
            raise
        print(f"plmr: interrupted: {' '.join(str(exc).split())}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 130))
    return 0


def entry() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry()

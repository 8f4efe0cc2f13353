"""One-line user errors: every bad input ends as ``plmr: error: <what> (allowed: <what>)``, exit 2.

Interrupts (SIGINT, SIGTERM) end as ``plmr: interrupted: <what was saved>``, exit 128 + the signal number
(130, 143): :class:`Stopped` is raised by the handlers :func:`plmr_cli.main.main` installs, a command
that saves something on the way out turns it into :class:`Interrupted`.
"""
from __future__ import annotations

import signal


class UserError(Exception):
    """A problem with the user's input (a value, a file, a folder): shown as one line, exit code 2."""

    exit_code = 2


def bad_value(name: str, value: object, allowed: str) -> UserError:
    """Build the standard message naming the bad value and what is allowed."""
    return UserError(f"invalid {name} {value!r}: allowed {allowed}")


class Interrupted(UserError):
    """A command stopped by a signal: one line saying what was saved, exit code 128 + the signal number."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = int(signum)
        self.exit_code = 128 + self.signum


class Stopped(BaseException):
    """SIGINT or SIGTERM, raised wherever the command was (a BaseException, so no ``except Exception`` eats it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

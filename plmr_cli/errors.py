"""One-line user errors: every bad input ends as ``plmr: error: <what> (allowed: <what>)``, exit 2."""
from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input (a value, a file, a folder): shown as one line, exit code 2."""

    exit_code = 2


def bad_value(name: str, value: object, allowed: str) -> UserError:
    """Build the standard message naming the bad value and what is allowed."""
    return UserError(f"invalid {name} {value!r}: allowed {allowed}")

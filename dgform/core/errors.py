"""One error type for bad input, so the CLI and the app can report it the same way."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input from a user: names the file, the place in it, and what was expected.

    The CLI turns it into one line on stderr and exit code 2; the app shows it as a notification.
    """

    def __init__(self, source: str | Path, where: str, problem: str):
        self.source = str(source)
        self.where = where
        self.problem = problem
        place = f"{self.source}: {where}" if where else self.source
        super().__init__(f"{place}: {problem}")


class Cancelled(Exception):
    """Raised inside a long job when the user asked to stop it."""


def require(ok: bool, owner: str, field: str, problem: str) -> None:
    """Config validation: raise InputError naming the config and the field when ``ok`` is false."""
    if not ok:
        raise InputError(owner, field, problem)

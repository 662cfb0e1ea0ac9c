"""User-facing errors: one line, exit code 2, no traceback."""

from __future__ import annotations

EXIT_USER_ERROR = 2


class UserError(Exception):
    """Bad input from a user: config, track, model, dataset, CLI argument, missing hardware.

    The message is printed as a single line, so it must name the file, key or peer and the problem.
    """

    def __init__(self, where: str, problem: str) -> None:
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")


class BadMessage(Exception):
    """A message received on a socket failed validation; the receiver logs, counts and drops it."""

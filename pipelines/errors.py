"""The errors every layer raises for bad input: shown to the user as one line, exit code 2."""

from __future__ import annotations


class SessionError(Exception):
    """A session file (or an input to import) cannot be read or written.

    The message is one line that names the file and the problem, fit to show a user as is.
    """


class UserError(Exception):
    """Bad input from the user (a missing file, a bad option value): one line, exit code 2."""


BAD_INPUT = (SessionError, UserError)
"""What a command reports as one line with exit 2."""

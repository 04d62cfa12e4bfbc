"""The one error type of the session layer."""


class SessionError(Exception):
    """A session file (or an input to import) cannot be read or written.

    The message is one line that names the file and the problem, fit to show a user as is.
    """

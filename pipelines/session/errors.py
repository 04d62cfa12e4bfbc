"""The one error type of the session layer (defined with the core's other errors)."""

from pipelines.errors import SessionError

__all__ = ["SessionError"]

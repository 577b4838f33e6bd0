"""Exception types that carry a message a user can act on.

The command line prints ``str(error)`` of any :class:`DoorpassError` as one line and exits non-zero;
anything else is a bug and keeps its traceback.
"""


class DoorpassError(Exception):
    """Base of every error caused by input, configuration or environment rather than a bug."""


class ConfigError(DoorpassError):
    """A configuration names an unknown key, has a value of the wrong type, or a missing preset."""


class NotBuiltError(DoorpassError):
    """The requested capability does not exist yet; says which one."""


class RefusedError(DoorpassError):
    """The command did its work and refused the outcome (a gate not met); ``summary`` holds its
    figures, which the command line prints as it prints a summary, before the error line."""

    def __init__(self, message: str, summary: dict) -> None:
        super().__init__(message)
        self.summary = summary

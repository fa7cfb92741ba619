"""Error types shared by every cenav package.

``BadInput`` is a user mistake (config, flag, file): the CLI prints its one-line message and exits 2.
``RunFailed`` is a run that could not finish (an agent died, a timeout): the CLI exits 1.
"""

from __future__ import annotations


class BadInput(ValueError):
    """A bad config value, flag or file; the message names the field or file and what is wrong."""


class RunFailed(RuntimeError):
    """A run that failed after it started; the message says why.

    Attributes:
        partial: Whatever the run computed before it failed (e.g. a partial ``MissionResult``), so the
            caller can save it; ``None`` when nothing was computed.
    """

    def __init__(self, message: str, partial: object | None = None) -> None:
        super().__init__(message)
        self.partial = partial


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run, carrying what the run computed before it stopped (``partial``, or ``None``)."""

    def __init__(self, partial: object | None = None) -> None:
        super().__init__()
        self.partial = partial

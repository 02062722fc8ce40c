"""User-facing errors: each names the problem and the fix in one line.

The CLI prints ``error: <message>`` for any :class:`VvlapsError` and exits with status 2; library users can
catch the specific subclasses.
"""

from __future__ import annotations


class VvlapsError(Exception):
    """Base class of every error vvlaps raises on bad input or a broken environment."""

    def __init__(self, problem: str, fix: str | None = None) -> None:
        self.problem = problem
        self.fix = fix
        super().__init__(problem if fix is None else f"{problem}; {fix}")


class UnknownSuiteError(VvlapsError, KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class OutOfRangeError(VvlapsError, IndexError):
    pass


class GLUnavailableError(VvlapsError, RuntimeError):
    pass


class EpisodeFinishedError(VvlapsError, RuntimeError):
    pass


class StateMismatchError(VvlapsError, ValueError):
    pass


class ConfigError(VvlapsError, ValueError):
    pass


class WorkerCrashError(VvlapsError, RuntimeError):
    pass

"""Exceptions of fpend and the exit status each maps to (README.md, "Exit status")."""

from __future__ import annotations

from collections.abc import Sequence

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_NUMERICAL = 3
EXIT_INTERRUPTED = 130


class FpendError(Exception):
    """Base of every error fpend reports to a user without a traceback."""

    exit_code: int = EXIT_INTERNAL


class UsageError(FpendError):
    """Bad command-line use (a missing input file, an unknown suffix, ...)."""

    exit_code = EXIT_USAGE


class ConfigError(FpendError):
    """A bad config or override value: printed as one line ``FILE:LINE: key.path: message``."""

    exit_code = EXIT_USAGE

    def __init__(
        self,
        message: str,
        file: str | None = None,
        line: int | None = None,
        key: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.key = key

    def __str__(self) -> str:
        location = ""
        if self.file is not None:
            location = f"{self.file}:{self.line}: " if self.line is not None else f"{self.file}: "
        key = f"{self.key}: " if self.key else ""
        return f"{location}{key}{self.message}"


class ConfigErrors(ConfigError):
    """Several errors of one config, reported together: ``str(err)`` has one line per error
    (``FILE:LINE: key.path: message``, sorted by line). ``errors`` lists them; ``file``,
    ``line``, ``key`` and ``message`` are those of the first, so code that expects a single
    :class:`ConfigError` keeps working."""

    def __init__(self, errors: Sequence[ConfigError]) -> None:
        if not errors:
            raise ValueError("ConfigErrors needs at least one error")
        first = errors[0]
        super().__init__(first.message, file=first.file, line=first.line, key=first.key)
        self.errors = list(errors)

    def __str__(self) -> str:
        return "\n".join(str(err) for err in self.errors)


class NumericalError(FpendError):
    """The run diverged or cannot reach t_end at the asked accuracy."""

    exit_code = EXIT_NUMERICAL


class LimitExceeded(FpendError):
    """A run went past ``limits.wall_seconds`` and was stopped (exit 3, nothing written). Not a
    NumericalError: ``backend = "auto"`` must not retry it on the time stepper."""

    exit_code = EXIT_NUMERICAL


class Interrupted(FpendError):
    """Ctrl-C or SIGTERM stopped a run that keeps what it did (a sweep: finish it with --resume)."""

    exit_code = EXIT_INTERRUPTED

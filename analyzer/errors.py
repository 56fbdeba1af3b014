"""The package's one exception hierarchy.

Every error a user can cause derives from :class:`AnalyzerError`. The CLI turns them into a single
``ERROR: <what>: <problem>`` line and an exit code; nothing below the CLI prints or exits.
"""

from __future__ import annotations

from pathlib import Path


class AnalyzerError(Exception):
    """Base of every error the tool reports to a user (exit code 1)."""

    exit_code = 1


class UsageError(AnalyzerError):
    """The command line asks for something impossible (exit code 2)."""

    exit_code = 2


class LocatedError(AnalyzerError):
    """An error about one place: ``location`` (a file, optionally with ``:line``/``topic``/``offset``) and what is
    wrong there; the message is ``"<location>: <problem>"``."""

    def __init__(self, location: str | Path, problem: str) -> None:
        self.location = str(location)
        self.problem = problem
        super().__init__(f"{self.location}: {problem}")

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # pickled back from a worker process (--workers)
        return type(self), (self.location, self.problem)


class InputError(LocatedError):
    """An input file is missing, unreadable or malformed."""


class VideoError(InputError):
    """A video or image sequence cannot be opened or decoded."""


class TelemetryError(InputError):
    """A flight log cannot be parsed, or does not cover the video."""


class ConfigError(AnalyzerError):
    """A pipeline config value is unknown or invalid; ``key`` is the dotted TOML key (exit code 2, as for the
    command line: what the user asked for cannot be done, whatever the data)."""

    exit_code = 2

    def __init__(self, key: str, reason: str, source: str | Path | None = None) -> None:
        self.key = key
        self.reason = reason
        self.source = None if source is None else str(source)
        where = f"{self.source}: " if self.source else ""
        super().__init__(f"{where}{key}: {reason}")

    def __reduce__(self) -> tuple[type, tuple[str, str, str | None]]:
        return type(self), (self.key, self.reason, self.source)


class OutputError(LocatedError):
    """An output cannot be written (exists without --force, disk error, ...)."""


class ModelError(AnalyzerError):
    """An ONNX model cannot be loaded or its outputs cannot be decoded."""

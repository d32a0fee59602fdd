"""One exception family, so the CLI can print a single clear line for any bad input."""

from __future__ import annotations


class MtbrlError(Exception):
    """Base class: the message is one line naming the file or key and what was expected."""


class ConfigError(MtbrlError, ValueError):
    """A config file or key is unknown, mistyped, or inconsistent."""


class TaskError(MtbrlError, ValueError):
    """An unknown distribution, split, or a task of the wrong shape."""


class DataError(MtbrlError, ValueError):
    """A task batch file is missing, truncated, or does not match its distribution."""


class ArtifactError(MtbrlError, FileNotFoundError):
    """A stage artifact (teacher, ensemble, checkpoint) is missing or unreadable."""


class TrainingError(MtbrlError, RuntimeError):
    """Training cannot continue (NaN loss, empty context after relabelling, ...)."""

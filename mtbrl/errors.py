"""One exception family, so the CLI can print a single clear line for any bad input."""

from __future__ import annotations


class MtbrlError(Exception):
    """Base class: the message is one line naming the file or key and what was expected."""


class ConfigError(MtbrlError, ValueError):
    """A config file or key is unknown, mistyped, out of range, or inconsistent."""


class TaskError(MtbrlError, ValueError):
    """An unknown distribution, split, or a task of the wrong shape."""


class DataError(MtbrlError, ValueError):
    """A task batch file is missing, truncated, or does not match its distribution."""


class ArtifactError(MtbrlError, FileNotFoundError):
    """A stage artifact (teacher, ensemble, checkpoint) is missing or unreadable."""


class TrainingError(MtbrlError, RuntimeError):
    """Training cannot continue (NaN loss, empty context after relabelling, ...)."""


class StorageError(MtbrlError, OSError):
    """A file could not be written: disk full, a read-only folder, no permission."""


class BusyError(MtbrlError):
    """Another live process (e.g. a second sweep driver) holds what this command needs."""


class Interrupted(MtbrlError):
    """The user stopped the command (Ctrl-C); the message says how to continue. Exit 130."""


def root_cause(exc: BaseException) -> BaseException:
    """The error a Ray task, Train worker or trial raised, under Ray's wrappers (RayTaskError's
    `cause`, a Train job's `worker_failures`)."""
    seen = set()
    while id(exc) not in seen:
        seen.add(id(exc))
        inner = getattr(exc, "cause", None)
        failures = getattr(exc, "worker_failures", None)
        if not isinstance(inner, BaseException) and isinstance(failures, dict) and failures:
            inner = failures[sorted(failures)[0]]
        if not isinstance(inner, BaseException):
            break
        exc = inner
    return exc


def one_line(exc: BaseException) -> str:
    """The message of `exc` (of its root cause, see `root_cause`) as one line."""
    exc = root_cause(exc)
    text = str(exc).strip() or exc.__class__.__name__
    return text.splitlines()[0] if isinstance(exc, MtbrlError) else " ".join(text.split())

"""Every exception the package raises, under one base :class:`SafeInvarianceError`.

``except SafeInvarianceError`` catches whatever the package reports about its inputs or
its problems. Each class also derives from the builtin exception a caller would expect
(``ValueError`` for a bad value, ``KeyError`` for an unknown name, …), so code written
against the builtin types keeps working.

This module is the lowest layer: it imports nothing from the package (only Gymnasium's
error types, which two of these also derive from).
"""

from __future__ import annotations

from gymnasium.error import ClosedEnvironmentError, ResetNeeded

__all__ = [
    "ClosedShieldError",
    "ConfigError",
    "InfeasibleProblemError",
    "InvalidInputError",
    "InvalidTypeError",
    "JobsFailedError",
    "MissingFileError",
    "ResetNeededError",
    "SafeInvarianceError",
    "SolverNotFoundError",
    "UnknownNameError",
]


class SafeInvarianceError(Exception):
    """Base of every package exception; ``str(error)`` is the plain message.

    ``KeyError`` renders its message with ``repr`` (quoted, with escaped newlines); the
    package's ``KeyError`` subclasses get the plain text through this ``__str__`` too.
    """

    def __str__(self) -> str:
        if len(self.args) == 1:
            return str(self.args[0])
        return super().__str__()


class InvalidInputError(SafeInvarianceError, ValueError):
    """A value has the wrong shape, a non-finite entry or an impossible value."""


class InvalidTypeError(SafeInvarianceError, TypeError):
    """An argument is of the wrong type (e.g. an env where a PandaHuman env is needed)."""


class UnknownNameError(SafeInvarianceError, KeyError):
    """A body, site, frame or joint name the model does not have; lists the valid ones."""


class SolverNotFoundError(SafeInvarianceError, KeyError):
    """Unknown solver name; the message lists the available ones."""


class InfeasibleProblemError(SafeInvarianceError, RuntimeError):
    """No input satisfies every row of a problem (raised by a solver that proves it)."""


class MissingFileError(SafeInvarianceError, FileNotFoundError):
    """A file the caller named (model, trajectory, robot description) does not exist."""


class ConfigError(SafeInvarianceError, ValueError):
    """A config file or override that cannot be used; the message says why."""


class JobsFailedError(SafeInvarianceError, RuntimeError):
    """Jobs of a batch raised; the message names each failed job and its error.

    Every other job of the batch ran to its end: ``results`` holds the results in job
    order (None where a job failed), ``failures`` (job description, error text) pairs.
    """

    def __init__(self, message: str, results: list, failures: list[tuple[str, str]]) -> None:
        super().__init__(message)
        self.results = results
        self.failures = failures

    @classmethod
    def of(cls, label: str, results: list, failures: list[tuple[str, str]]) -> JobsFailedError:
        """The error for ``failures`` among ``results`` (one per job), its message naming
        each failed job (``label``: what the jobs are, e.g. "sweep trials")."""
        lines = "\n".join(f"  {job}: {error}" for job, error in failures)
        return cls(
            f"{len(failures)} of {len(results)} {label} failed (the other "
            f"{len(results) - len(failures)} ran to their end):\n{lines}",
            results,
            failures,
        )


class ClosedShieldError(SafeInvarianceError, ClosedEnvironmentError):
    """A closed :class:`~safe_invariance_env.wrappers.InvarianceShield` was asked to step or
    reset."""


class ResetNeededError(SafeInvarianceError, ResetNeeded):
    """An env's ``step()`` was called before its first ``reset()``."""

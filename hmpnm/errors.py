"""The named errors hmpnm raises. Every one is an ``HmpnmError``."""

from __future__ import annotations


class HmpnmError(Exception):
    """Base class of every error hmpnm raises on purpose."""


class CaseError(HmpnmError, ValueError):
    """An input (dataclass field, case-file key, CLI argument) is invalid.

    The message names the field, the value given and the allowed range.
    """


class FlowDidNotConverge(HmpnmError):
    """The flow engine's pressure / active-set solve did not reach its tolerance."""


class MechanicsDidNotConverge(HmpnmError):
    """A mechanics solve did not reach its force tolerance.  ``history``: the solver's
    own account of how it got there (the contact relaxation's marks as (step,
    unbalanced force N, largest grain travel m)), empty where it has none."""

    def __init__(self, message: str, *, history: list | None = None) -> None:
        super().__init__(message)
        self.history = list(history or [])


class BackendError(HmpnmError):
    """A mechanics backend failed (unknown name, crashed worker, engine error)."""


class BackendUnavailable(BackendError):
    """A backend's engine is not installed on this machine."""


class OutOfMemory(HmpnmError):
    """The machine has too little memory for the run (a limit, or an allocation that
    failed); nothing was written."""


class CacheUnavailable(HmpnmError):
    """numba cannot cache hmpnm's compiled kernels where it is asked to (or anywhere)."""

"""The tailwncs exception hierarchy, and its one warning (:class:`PlantMismatchWarning`).

Every error the package raises derives from :class:`TailwncsError`. Bad input is an
:class:`InvalidInputError` (a ``ValueError``); numerical failure (a matrix that is not positive
definite, a DARE without a stabilizing solution, a closed loop that is not Schur stable) has its
own classes under :class:`NumericalError`, also ``ValueError`` subclasses since they are caused by
the values passed in. The Rust core's error variants map one-to-one onto these classes.
"""

from __future__ import annotations


class TailwncsError(Exception):
    """Base class of every tailwncs error."""


class InvalidInputError(TailwncsError, ValueError):
    """A parameter has the wrong shape, type, is non-finite or outside its domain."""


class NumericalError(TailwncsError, ValueError):
    """A computation could not be carried out for the given (well-formed) values."""


class NotPositiveDefiniteError(NumericalError):
    """A matrix that must be symmetric positive definite is not."""


class NotSchurStableError(NumericalError):
    """A matrix that must be Schur stable (spectral radius < 1) is not."""


class NoStabilizingSolutionError(NumericalError):
    """The discrete algebraic Riccati equation has no stabilizing solution."""


class SingularMatrixError(NumericalError):
    """A matrix that must be invertible is singular."""


class ResourceLimitError(InvalidInputError):
    """A size that drives memory or time (runs x systems x horizon, recorded trajectories, a kernel
    matrix, threads) exceeds what the machine can hold or a documented cap; raised before anything
    is allocated, naming the parameter and the size it would need."""


class InternalError(TailwncsError):
    """A bug in the Rust core (a panic caught at the boundary); please report it with its message."""


class StoreBusyError(TailwncsError):
    """A sweep store (a result directory) is being written by another sweep; raised at once rather
    than letting two writers interleave."""


class ClusterUnreachableError(TailwncsError):
    """A Ray cluster address (``--address``) does not answer."""


class UnknownComponentError(InvalidInputError):
    """An unknown method, scheduler, predictor, policy, plant, channel or power policy name."""


__all__ = [
    "ClusterUnreachableError",
    "InternalError",
    "InvalidInputError",
    "NoStabilizingSolutionError",
    "NotPositiveDefiniteError",
    "NotSchurStableError",
    "NumericalError",
    "ResourceLimitError",
    "SingularMatrixError",
    "StoreBusyError",
    "TailwncsError",
    "UnknownComponentError",
]


class PlantMismatchWarning(UserWarning):
    """A policy runs on a plant other than the one it was trained on (its ``meta`` says which): it
    runs because it was named (a method's policy, a scenario's ``*_policy`` field), not by default."""

"""How an iteration ended: one enumeration for every method (like diffrax's ``RESULTS``)."""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.Enum):
    """How an identification ended. ``status.converged`` says whether that is convergence."""

    DECREMENT = "expected further decrease of the cost below decrement_tol"
    GRADIENT = "gradient norm below gtol"
    STEP = "parameter and cost changes below xtol and ftol"
    PRECISION = "line search could not decrease the cost (at the limit of precision)"
    SMOOTHED = "the smoothing converged"
    LINE_SEARCH = "line search could not decrease the cost"
    MAX_ITERATIONS = "maximum number of iterations reached"
    SMOOTHER_STALLED = "the smoothing stopped without reaching its tolerance"
    NUMERICAL_FAILURE = "the computation broke down numerically"

    @property
    def converged(self) -> bool:
        return self in _CONVERGED


_CONVERGED = frozenset({Status.DECREMENT, Status.GRADIENT, Status.STEP, Status.PRECISION, Status.SMOOTHED})

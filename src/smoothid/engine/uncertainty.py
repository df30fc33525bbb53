"""Standard errors and correlations of the identified parameters (docs/uncertainty.md).

J of Eq. (3) is, up to a constant, the negative log posterior of the initial state, the
process noise and the parameters when the noises are Gaussian with the covariances P0, Q and
R used as weights. Linearised about the optimum, the joint posterior is Gaussian and the
marginal covariance of the parameters is the inverse of the Schur complement of the joint
Hessian on the parameters, which is exactly the Hessian of the profiled cost
``J*(theta) = min_{x0, w} J``. We compute that Hessian by central differences of the exact
costate gradient (Eqs. 6 to 8), each gradient after a warm-started smoothing, rather than
trusting the BFGS estimate, which only has to be good enough to find the minimum.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["ParameterStatistics", "finite_difference_hessian", "parameter_statistics"]


def finite_difference_hessian(gradient: Callable, x, steps, central: bool = True, g0=None):
    """Hessian (k, k) from differences of an exact gradient, symmetrised.

    Args:
        gradient: ``g(x) -> (k,)``.
        x: (k,) point.
        steps: (k,) difference step of each variable.
        central: central differences (2k gradients) or forward (k gradients, needs ``g0``).
    """
    x = np.asarray(x, dtype=float)
    k = x.size
    Hm = np.zeros((k, k))
    if not central and g0 is None:
        g0 = np.asarray(gradient(x), dtype=float)
    for j in range(k):
        e = np.zeros(k)
        e[j] = steps[j]
        if central:
            Hm[:, j] = (np.asarray(gradient(x + e)) - np.asarray(gradient(x - e))) / (2.0 * steps[j])
        else:
            Hm[:, j] = (np.asarray(gradient(x + e)) - g0) / steps[j]
    return 0.5 * (Hm + Hm.T)


@dataclass
class ParameterStatistics:
    """Covariance, standard errors and correlations in the parameters' own units.

    ``identifiable`` (k,) is False for a parameter the data do not determine: no curvature of
    the cost in it, or a large share (|component| > ``WEAK_SHARE``) of a direction in which the
    Hessian is singular or near singular (condition above the limit). Such a parameter has
    ``stderr`` NaN and NaN correlations, never a number that looks like a result (a variance
    of 0 from a pseudo-inverse, or one that merely reflects rounding). None means all are.
    """

    covariance: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    condition_number: float
    warnings: list[str] = field(default_factory=list)
    identifiable: np.ndarray | None = None

    def __post_init__(self):
        if self.identifiable is None:
            self.identifiable = np.ones(np.asarray(self.stderr).shape[0], dtype=bool)


#: A parameter with a larger component in a singular direction of the Hessian is not identifiable.
WEAK_SHARE = 0.2


def parameter_statistics(
    hessian_scaled,
    typical,
    names,
    correlation_limit: float = 0.95,
    condition_limit: float = 1e10,
) -> ParameterStatistics:
    """Invert the profiled-cost Hessian given in scaled variables ``s = theta / typical``.

    Warns, naming parameters, when the Hessian is near singular (the weakest direction of the
    correlation-normalised Hessian, i.e. an unidentifiable combination) or when two parameters
    correlate beyond ``correlation_limit``.
    """
    Hs = np.asarray(hessian_scaled, dtype=float)
    typical = np.asarray(typical, dtype=float)
    k = Hs.shape[0]
    warnings: list[str] = []
    if k == 0:
        return ParameterStatistics(np.zeros((0, 0)), np.zeros(0), np.zeros((0, 0)), 1.0, [])
    if not (np.all(np.isfinite(Hs)) and np.all(np.isfinite(typical))):
        nan = np.full((k, k), np.nan)
        return ParameterStatistics(
            nan, np.full(k, np.nan), nan.copy(), float("nan"),
            ["the information matrix is not finite (the computation broke down): no standard errors"],
            identifiable=np.zeros(k, dtype=bool),
        )
    diag = np.diag(Hs).copy()
    bad = diag <= 0
    if np.any(bad):
        warnings.append(
            "no curvature of the cost in " + ", ".join(n for n, b in zip(names, bad) if b)
            + ": these parameters are not identifiable from the data"
        )
    d = np.sqrt(np.where(bad, 1.0, diag))
    Hn = Hs / np.outer(d, d)
    vals, vecs = np.linalg.eigh(Hn)
    cond = float(vals[-1] / vals[0]) if vals[0] > 0 else np.inf
    identifiable = ~bad
    if not cond < condition_limit:
        weak = vecs[:, 0]
        involved = [f"{names[i]} ({weak[i]:+.2f})" for i in np.argsort(-np.abs(weak)) if abs(weak[i]) > WEAK_SHARE]
        warnings.append(
            f"the cost Hessian is near singular (condition {cond:.2e}): the combination of "
            + ", ".join(involved) + " is not identifiable; standard errors are unreliable"
        )
        # every direction as weak as the limit, not only the weakest
        top = max(float(vals[-1]), 0.0)
        for j in np.flatnonzero(~(vals * condition_limit > top)):
            identifiable &= ~(np.abs(vecs[:, j]) > WEAK_SHARE)
    if vals[0] > 0:
        cov_n = (vecs / vals) @ vecs.T
    else:
        cov_n = np.linalg.pinv(Hn, hermitian=True)
    cov_s = cov_n / np.outer(d, d)
    cov = cov_s * np.outer(typical, typical)
    var = np.clip(np.diag(cov), 0.0, None)
    stderr = np.where(identifiable, np.sqrt(var), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    corr[~identifiable, :] = np.nan
    corr[:, ~identifiable] = np.nan
    for i in range(k):
        for j in range(i + 1, k):
            if identifiable[i] and identifiable[j] and abs(corr[i, j]) > correlation_limit:
                warnings.append(
                    f"{names[i]} and {names[j]} are correlated ({corr[i, j]:+.3f}): "
                    "the data barely separate them"
                )
    return ParameterStatistics(cov, stderr, corr, cond, warnings, identifiable=identifiable)

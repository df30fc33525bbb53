"""Running a check's identification, with the noise relaxation of docs/decisions.md.

Noise levels estimated from the data are a first guess; once the identification has converged,
output channels whose level was estimated get their residual RMS and the identification runs
once more, warm-started where the method allows it (:attr:`~smoothid.methods.Method.warm_start`).
Nothing is mutated: the relaxed problem and the combined result are new objects, and the
combined result's counters and cost history cover both identifications, so that the cost of
the check is reported honestly.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from smoothid.engine.identify import IdentifyOptions
from smoothid.engine.result import IdentificationResult, no_statistics
from smoothid.engine.status import Status
from smoothid.methods import METHODS, run_method

from .noise import relaxed_noise
from .problem import CheckProblem

__all__ = ["identify_check", "NUMERICAL_ERRORS", "numerical_failure", "checked_result"]

#: Exceptions of a computation that broke down (overflow, a singular or non-finite matrix):
#: turned into :attr:`Status.NUMERICAL_FAILURE` (exit 3, report written), never a traceback.
NUMERICAL_ERRORS = (ArithmeticError, np.linalg.LinAlgError, ValueError)


def numerical_failure(problem: CheckProblem, reason: str) -> IdentificationResult:
    """The result of an identification that broke down: the starting parameters, no
    trajectory (NaN), no standard errors, status NUMERICAL_FAILURE and the reason."""
    model, data = problem.model, problem.data
    theta, _x0, _w = problem.start()
    theta = np.asarray(theta, dtype=float)
    k = len(problem.estimate)
    zeros = dict(iterations=0, smoothings=0, smoother_iterations=0, passes=0, state_dimension=model.n,
                 compile_time=0.0, run_time=0.0)
    return IdentificationResult.build(
        model=model, data=data, names=list(problem.estimate), theta_full=theta, initial_theta_full=theta,
        states=np.full((data.N, model.n), np.nan), noise=np.full((data.N - 1, model.q), np.nan),
        cost=float("nan"), cost_history=(), statistics=no_statistics(k), status=Status.NUMERICAL_FAILURE,
        message=f"{Status.NUMERICAL_FAILURE.value}: {reason}", stats=zeros, method="none",
    )


def checked_result(res: IdentificationResult) -> IdentificationResult:
    """``res``, or the same marked NUMERICAL_FAILURE when its cost or estimates are not finite
    (an iteration that ran into NaN stops "converged" on a NaN test otherwise)."""
    bad = [what for what, ok in (("cost", math.isfinite(res.cost)),
                                 ("estimates", bool(np.all(np.isfinite(res.estimates)))),
                                 ("smoothed states", bool(np.all(np.isfinite(res.states)))))
           if not ok]
    if not bad or res.status is Status.NUMERICAL_FAILURE:
        return res
    return replace(res, status=Status.NUMERICAL_FAILURE,
                   message=f"{Status.NUMERICAL_FAILURE.value}: the {' and '.join(bad)} are not finite "
                           f"(the iteration ended with: {res.message})")


def identify_check(problem: CheckProblem, method: str, options: IdentifyOptions, relax_noise: bool = True,
                   progress=None) -> tuple[CheckProblem, IdentificationResult, int]:
    """``(final problem, result, relaxation passes)`` of ``method`` on ``problem``."""
    res = run_method(method, problem, options, progress)
    if not relax_noise or not any(problem.levels[c].source == "estimated" for c in problem.outputs):
        return problem, res, 0
    relaxed = problem.with_noise(relaxed_noise(problem.levels, problem.outputs, res.residuals))
    start = relaxed.warm(res) if METHODS[method].warm_start else relaxed
    second = run_method(method, start, options, progress)
    return relaxed, second.after(res), 1

"""Identification methods, all on the same :class:`~smoothid.consistency.Problem`.

``smoothing`` is the paper's algorithm (Sec. II); the others are the comparisons of
Secs. III.B and IV: ``augmented`` (errors as constant states of the 9-state model, one
smoothing), ``smack`` (SMACK's 18-state integrator model, Eqs. 19 to 24, errors as constant
states, one smoothing), ``filter-error`` (maximum likelihood with an extended Kalman filter
and one sensitivity filter per unknown, Gauss-Newton) and ``output-error`` (no process noise,
simulation sensitivities, Gauss-Newton). Each returns an
:class:`~smoothid.engine.identify.IdentificationResult` laid out for the 9-state model.
"""

from __future__ import annotations

from smoothid.engine.identify import IdentificationResult, IdentifyOptions, identify

__all__ = ["METHODS", "run_method"]

METHODS = ("smoothing", "augmented", "smack", "filter-error", "output-error")


def _smoothing(problem, options, progress, warm: IdentificationResult | None):
    """The paper's algorithm, with ``options.strategy`` "joint" (default) or "nested"."""
    run = identify
    if options.strategy == "joint":
        from smoothid.engine.joint import identify_joint as run
    start = {} if warm is None else dict(theta_init=warm.theta_full, w_start=warm.noise)
    x0 = problem.x0_guess if warm is None else warm.states[0]
    return run(problem.model, problem.data, problem.weights, list(problem.estimate), x0_start=x0,
               options=options, progress=progress, **start)


def run_method(method: str, problem, options: IdentifyOptions, progress=None,
               warm: IdentificationResult | None = None) -> IdentificationResult:
    """Identify ``problem`` with ``method``; ``warm`` is a previous result to start from.

    Only the smoothing method uses ``warm``; the comparisons always start from the problem's
    own starting point, as they would on their own.
    """
    if method == "smoothing":
        return _smoothing(problem, options, progress, warm)
    if method == "augmented":
        from smoothid.methods.augmented import identify_augmented

        return identify_augmented(problem, options, progress)
    if method == "smack":
        from smoothid.methods.augmented import identify_smack

        return identify_smack(problem, options, progress)
    if method == "filter-error":
        from smoothid.methods.filter_error import identify_filter_error

        return identify_filter_error(problem, options, progress)
    if method == "output-error":
        from smoothid.methods.output_error import identify_output_error

        return identify_output_error(problem, options, progress)
    raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")

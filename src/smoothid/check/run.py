"""Running a check's identification, with the noise relaxation of docs/decisions.md.

Noise levels estimated from the data are a first guess; once the identification has converged,
output channels whose level was estimated get their residual RMS and the identification runs
once more, warm-started where the method allows it (:attr:`~smoothid.methods.Method.warm_start`).
Nothing is mutated: the relaxed problem and the combined result are new objects, and the
combined result's counters and cost history cover both identifications, so that the cost of
the check is reported honestly.
"""

from __future__ import annotations

from smoothid.engine.identify import IdentifyOptions
from smoothid.engine.result import IdentificationResult
from smoothid.methods import METHODS, run_method

from .noise import relaxed_noise
from .problem import CheckProblem

__all__ = ["identify_check"]


def identify_check(problem: CheckProblem, method: str, options: IdentifyOptions, relax_noise: bool = True,
                   progress=None) -> tuple[CheckProblem, IdentificationResult, int]:
    """``(final problem, result, relaxation passes)`` of ``method`` on ``problem``.

    ``progress(stage, iteration, cost)`` is called by the method; before the relaxed pass it
    is called once with stage ``"noise relaxation"`` (the iterations and cost so far), and the
    stages of that pass carry the suffix ``" (after noise relaxation)"``."""
    res = run_method(method, problem, options, progress)
    if not relax_noise or not any(problem.levels[c].source == "estimated" for c in problem.outputs):
        return problem, res, 0
    relaxed = problem.with_noise(relaxed_noise(problem.levels, problem.outputs, res.residuals))
    start = relaxed.warm(res) if METHODS[method].warm_start else relaxed
    if progress is not None:  # say why the iteration count starts again
        progress("noise relaxation", res.iterations, res.cost)
        report = progress

        def progress(stage, iteration, cost):
            report(f"{stage} (after noise relaxation)", iteration, cost)
    second = run_method(method, start, options, progress)
    return relaxed, second.after(res), 1

"""The identification of a check: one or several segments, every method, in passes.

A check solves a list of segment problems (:mod:`smoothid.check.sources`; one record is the
one-segment case) with the method of :data:`smoothid.methods.METHODS`, which returns one
:class:`~smoothid.engine.segments.JointSolution`. Around it, in this order:

* **Late channels** (``<group>.delay``): the model predicts a late sample to first order in
  the part of the delay that is not a whole number of samples (``kinematic_model``), so each
  segment's record is shifted by the delay rounded to whole samples and the identification
  continued, warm-started, until the estimate stays within half a sample of the shift (at most
  ``MAX_DELAY_PASSES`` times). The delay itself is estimated by the same sweeps as every other
  parameter; the shift only moves the point of expansion.
* **Noise estimation** (issue 19, docs/decisions.md): noise levels not configured start from the
  data's high-frequency content (third differences); once the identification has converged,
  every level the check estimates (outputs' white noise, inputs' sensor noise, time-correlated
  errors) is set to its maximum-likelihood value given the solution, all segments together
  (the levels are shared; :func:`smoothid.check.noise.likelihood_noise`), and the
  identification is continued once, warm-started where the method allows it
  (:attr:`~smoothid.methods.Method.warm_start`).
* **Datums** (``[datum] <channel> = "initial"``): a channel scaled about its model value at
  each segment's first sample; that value moves with the estimate, so the held datum is re-set
  and the identification continued until it stays (at most ``MAX_DATUM_PASSES``).

Every continued identification is a *pass*, labelled by what it was (:data:`PASSES`); the
final solution's cost history and counters cover them all
(:meth:`~smoothid.engine.segments.JointSolution.after`), so that the cost of the check is
reported honestly. Nothing is mutated: problems and solutions are new objects. Outputs and
residuals are moved back to the records' rows (:meth:`CheckProblem.unshift`).

A computation that breaks down (:data:`NUMERICAL_ERRORS`) becomes a solution with status
NUMERICAL_FAILURE (exit 3, report written); any other exception is a bug and propagates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import jax.numpy as jnp
import numpy as np

from smoothid.engine.options import IdentifyOptions
from smoothid.engine.result import IdentificationResult, no_statistics
from smoothid.engine.segments import JointSolution, SharedLayout
from smoothid.engine.status import Status
from smoothid.methods import METHODS, solve_segments

from .noise import FREE_SOURCES, likelihood_noise
from .problem import CheckProblem
from .start import filtered

__all__ = ["identify_check", "NUMERICAL_ERRORS", "MAX_DELAY_PASSES", "MAX_DATUM_PASSES", "PASSES",
           "failed_solution", "checked_solution"]

#: Exceptions of a computation that broke down (overflow, a singular or non-finite matrix):
#: turned into :attr:`Status.NUMERICAL_FAILURE` (exit 3, report written), never a traceback.
#: Anything else (a ValueError of a shape, a KeyError) is a programming error, not numerics.
NUMERICAL_ERRORS = (ArithmeticError, np.linalg.LinAlgError)

#: Re-centring passes of the delay shift at most.
MAX_DELAY_PASSES = 6
#: Re-centrings after the noise estimation at most: the new levels move a delay by little,
#: except where a correlated error can take part of it (the octorotor's GNSS delay, beside its
#: Gauss-Markov velocity errors, walked from 0.34 s to 0.14 s in 40 ms steps over six passes:
#: weakly determined, said by its standard error and the verdict, not settled by more passes).
#: One is enough for the model: a delay left one step of that walk (40 ms) from its shift errs
#: by the second-order term 1/2 (tau - shift)^2 d2y/dt2, under 2 mm/s for a multirotor's 2 m/s^2
#: changes of velocity, far below a GNSS velocity's noise (0.05-0.1 m/s).
MAX_DELAY_PASSES_AFTER_NOISE = 1
#: A delay this close to its shift (s) is not re-centred however fast the IMU: its first-order
#: model is exact to far below the noise there, and a fast IMU's whole samples (12 ms at 81 Hz)
#: would otherwise be re-centred pass after pass for a few milliseconds.
RECENTRE_BELOW = 0.025
#: Passes that move an ``"initial"`` datum to the model's first-sample value at most.
MAX_DATUM_PASSES = 2

#: What each kind of pass is, for the console, the convergence table and figure.
PASSES = {
    "identification": "the identification",
    "delay re-centring": "the record shifted to the delays just estimated (whole samples); identifying again, "
                         "warm-started",
    "noise estimation": "the noise levels not configured set to their maximum-likelihood values (the smoother's "
                        "own likelihood about its trajectory); identifying again, warm-started",
    "datum re-centring": "the [datum] moved to the model's first-sample value; identifying again, warm-started",
}


@dataclass(frozen=True)
class _Run:
    """A method on a list of segment problems, with its options and progress callback."""

    method: str
    per_segment: frozenset
    options: IdentifyOptions
    progress: object = None

    def solve(self, problems, earlier: JointSolution | None = None, label: str = "identification") -> JointSolution:
        progress = self.progress
        if earlier is not None and progress is not None:
            progress(label, earlier.iterations, earlier.cost)  # say why the iteration count starts again
            report = progress

            def progress(stage, iteration, cost):
                report(f"{stage} ({label})", iteration, cost)

        sol = solve_segments(self.method, problems, self.per_segment, self.options, progress)
        return sol if earlier is None else sol.after(earlier, label)

    def warm(self, problems, sol: JointSolution):
        """The problems started where ``sol`` ended, when the method allows it."""
        if not METHODS[self.method].warm_start:
            return list(problems)
        return [p.warm(r) for p, r in zip(problems, sol.segments)]


def _new_bases(problem: CheckProblem, res: IdentificationResult) -> dict[str, float] | None:
    """Shifts for the delays just estimated, or None when every shift is within half a sample."""
    groups = problem.spec.delay_groups
    if not groups:
        return None
    dt = float(np.median(np.asarray(problem.data.dt)))
    bases = problem.delay_bases(res.theta_full)
    taus = {g: res.value(f"{g}.delay") for g in groups}
    if not all(np.isfinite(v) for v in taus.values()):
        return None
    limit = np.floor(problem.max_delay / dt)
    if all(np.clip(np.round(taus[g] / dt), -limit, limit) == np.round(bases[g] / dt)
           or abs(taus[g] - bases[g]) < RECENTRE_BELOW for g in groups):
        return None
    return taus


def _rounded(bases: dict[str, float], dt: float) -> tuple:
    """The shifts ``bases`` in whole samples, as a hashable key."""
    return tuple(sorted((g, int(np.round(v / dt))) for g, v in bases.items()))


def _fit_delays(run: _Run, problems, sol: JointSolution, passes: int = MAX_DELAY_PASSES):
    """Re-centre the shared delays of every segment (module docstring). A shift already tried
    ends the re-centring: a delay near half a sample can move the rounding to and fro (the
    octorotor's -17 ms at 81 Hz alternated between one and two samples for 12 passes)."""
    dt = float(np.median(np.asarray(problems[0].data.dt)))
    tried = {_rounded(problems[0].delay_bases(), dt)}
    for _ in range(passes):
        if not sol.converged:  # re-centring an estimate that did not converge helps nothing
            break
        new = next((b for p, r in zip(problems, sol.segments) if (b := _new_bases(p, r)) is not None), None)
        if new is None or _rounded(new, dt) in tried:
            break
        tried.add(_rounded(new, dt))
        problems = [p.with_delay_bases(new) for p in problems]
        starts = [w.with_delay_bases(new) for w in run.warm(problems, sol)]
        sol = run.solve(starts, sol, "delay re-centring")
    return problems, sol


def _new_datums(problem: CheckProblem, res: IdentificationResult) -> dict[str, float] | None:
    """The model's true value (before the errors of Eq. 12) at the first sample for every
    ``"initial"`` datum, or None when each datum is already there to rounding."""
    chans = problem.initial_datums()
    if not chans or not res.converged:
        return None
    m = problem.model
    theta = m.split(jnp.asarray(res.theta_full))[0]
    y0 = np.asarray(m.measurement(jnp.asarray(res.states[0]), problem.data.u[0], theta, problem.data.t[0]))
    names = m.full_parameter_names
    new = {c: float(y0[m.outputs.index(c)]) for c in chans}
    old = {c: float(res.theta_full[names.index(f"{c}.datum")]) for c in chans}
    if all(abs(new[c] - old[c]) <= 1e-9 * max(1.0, abs(old[c])) for c in chans):
        return None
    return new


def _fit_datums(run: _Run, problems, sol: JointSolution):
    """Scaling about ``d`` = the model's first-sample value: the value moves with the estimate,
    so the held datum is re-set and the identification continued, warm, until it stays."""
    for _ in range(MAX_DATUM_PASSES):
        new = [_new_datums(p, r) for p, r in zip(problems, sol.segments)]
        if all(d is None for d in new):
            break
        problems = [p if d is None else p.with_datums(d) for p, d in zip(problems, new)]
        starts = [w if d is None else w.with_datums(d) for w, d in zip(run.warm(problems, sol), new)]
        sol = run.solve(starts, sol, "datum re-centring")
    return problems, sol


def identify_check(problems: Sequence[CheckProblem], method: str, options: IdentifyOptions,
                   per_segment=frozenset(), estimate_noise: bool = True, progress=None,
                   delay_passes: int = MAX_DELAY_PASSES):
    """``(final problems, solution, stated)`` of ``method`` on the segment ``problems`` (module
    docstring); ``stated`` is the ``(problems, segment results)`` of the last pass before the
    noise estimation (the final ones when there is none): the input faults are judged there, in
    the levels stated before any identification, since a step in a gyro's bias would otherwise
    be absorbed by a larger maximum-likelihood level of that gyro's noise.

    ``progress(stage, iteration, cost)`` is called by the method; before every continued pass
    it is called once with the pass's label (a key of :data:`PASSES`: the iterations and cost
    so far), and the stages of that pass carry the label in parentheses. A breakdown
    (:data:`NUMERICAL_ERRORS`) returns :func:`failed_solution`.
    """
    run = _Run(method, frozenset(per_segment), options, progress)
    problems = [p.with_delay_bases(p.delay_bases()) if p.spec.delays else p for p in problems]
    try:
        if METHODS[method].warm_start:
            problems = [filtered(p, options.discretization) for p in problems]
        sol = run.solve(problems)
        problems, sol = _fit_delays(run, problems, sol, delay_passes)
        stated = None
        if estimate_noise and sol.converged and any(v.source in FREE_SOURCES or p.free_taus
                                                 for p in problems for v in p.levels.values()):
            estimated, _ = likelihood_noise(problems, sol, options.discretization)
            stated = (list(problems), sol.segments)
            sol = run.solve(run.warm(estimated, sol), sol, "noise estimation")
            problems, sol = _fit_delays(run, estimated, sol, min(delay_passes, MAX_DELAY_PASSES_AFTER_NOISE))
        problems, sol = _fit_datums(run, problems, sol)
    except NUMERICAL_ERRORS as exc:  # exit 3 with the report, never a traceback
        failed = failed_solution(problems, run.per_segment, f"{type(exc).__name__}: {exc}")
        return list(problems), failed, (list(problems), failed.segments)
    results = [replace(r, outputs=p.unshift(r.outputs), residuals=p.unshift(r.residuals)) if p.spec.delays else r
               for p, r in zip(problems, sol.segments)]
    sol = checked_solution(sol.with_segments(results))
    if stated is None:
        stated = (list(problems), sol.segments)
    return list(problems), sol, stated


def _numerical_failure(problem: CheckProblem, reason: str) -> IdentificationResult:
    """One segment of an identification that broke down: the starting parameters, no
    trajectory (NaN), no standard errors, status NUMERICAL_FAILURE and the reason."""
    model, data = problem.model, problem.data
    theta, _x0, _w = problem.start()
    theta = np.asarray(theta, dtype=float)
    zeros = dict(iterations=0, smoothings=0, smoother_iterations=0, passes=0, state_dimension=model.n,
                 compile_time=0.0, run_time=0.0)
    return IdentificationResult.build(
        model=model, data=data, names=list(problem.estimate), theta_full=theta, initial_theta_full=theta,
        states=np.full((data.N, model.n), np.nan), noise=np.full((data.N - 1, model.q), np.nan),
        cost=float("nan"), cost_history=(), statistics=no_statistics(len(problem.estimate)),
        status=Status.NUMERICAL_FAILURE, message=f"{Status.NUMERICAL_FAILURE.value}: {reason}", stats=zeros,
        method="none",
    )


def failed_solution(problems: Sequence[CheckProblem], per_segment, reason: str) -> JointSolution:
    """The solution of an identification that broke down (:data:`NUMERICAL_ERRORS`): every
    segment is a failure (its starting parameters, no trajectory, the reason), the shared
    estimates at their start, no uncertainty, no information."""
    segs = tuple(_numerical_failure(p, reason) for p in problems)
    layout = SharedLayout.of([p.model for p in problems], [tuple(p.estimate) for p in problems],
                             [r.theta_full for r in segs], [p.weights.theta0 for p in problems],
                             [p.weights.Theta_inv for p in problems], per_segment)
    K = layout.K
    return JointSolution(names=layout.names, estimates=layout.start, statistics=no_statistics(K),
                         information=np.zeros((len(problems), K, K)), segments=segs, status=Status.NUMERICAL_FAILURE,
                         message=segs[0].message, stats=segs[0].stats, method="none")


def _checked_result(res: IdentificationResult) -> IdentificationResult:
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


def checked_solution(sol: JointSolution) -> JointSolution:
    """``sol`` with every segment, and the whole, marked NUMERICAL_FAILURE when the cost, the
    estimates or the smoothed states of any segment are not finite: the segments share one
    cost and one set of estimates, so one broken segment breaks all."""
    checked = [_checked_result(r) for r in sol.segments]
    bad = next((r for r in checked if r.status is Status.NUMERICAL_FAILURE), None)
    if bad is None:
        return sol
    segs = tuple(r if r.status is Status.NUMERICAL_FAILURE else replace(r, status=Status.NUMERICAL_FAILURE,
                                                                         message=bad.message) for r in checked)
    return replace(sol, segments=segs, status=Status.NUMERICAL_FAILURE, message=bad.message)

"""Several manoeuvres, one set of sensor errors (issue 11): a check of several segments.

Flight-test practice identifies the instrument errors from several manoeuvres flown with the
same sensors, as FVSysID does: each segment has its own initial state and process noise, the
sensor errors are shared. Given the parameters the segments are independent, so each sweep
smooths them one by one and the cost, the gradient and the Gauss-Newton information are
sums (:func:`smoothid.engine.joint.identify_segments`); nothing is concatenated, no
continuity is assumed between them.

Choices (docs/decisions.md):

* shared: every bias, scale factor and delay, and the noise level of each channel (relaxed
  from the residuals of all segments pooled);
* per segment: the initial state and noise; a constant wind (``[wind] per_segment = false``
  shares it); the offset of a *datum* channel (barometric height, height above ground), since
  the pressure datum and the terrain change from one manoeuvre to the next; an
  ``"initial"`` datum of ``[datum]`` (the model's value at each segment's first sample).
* only the paper's method, by the joint strategy: the comparison methods solve one record.
* the what-if refit that puts an inconsistent channel down to a delay
  (:func:`smoothid.check._delays_explain`) runs for a single record only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from smoothid import channels
from smoothid.engine.joint import JointSegment, JointSolution, identify_segments, shared_name
from smoothid.engine.result import no_statistics
from smoothid.engine.status import Status
from smoothid.errors import InputError

from .noise import relaxed_noise
from .problem import CheckProblem
from .start import filtered
from .run import MAX_DATUM_PASSES, MAX_DELAY_PASSES, _new_bases, _new_datums, checked_result, numerical_failure

__all__ = ["SegmentSource", "segment_sources", "per_segment_parameters", "identify_check_segments",
           "failed_solution", "checked_solution"]


@dataclass(frozen=True)
class SegmentSource:
    """Where one segment comes from: a file (or DataFrame) and an optional time window (s)."""

    source: object
    t_from: float | None = None
    t_to: float | None = None

    @property
    def label(self) -> str:
        return self.named(1)

    def named(self, parts: int) -> str:
        """The label with the last ``parts`` parts of the path (more when names clash)."""
        name = "/".join(Path(str(self.source)).parts[-parts:]) if not hasattr(self.source, "columns") else "<DataFrame>"
        if self.t_from is None and self.t_to is None:
            return name
        lo = "start" if self.t_from is None else f"{self.t_from:g}"
        hi = "end" if self.t_to is None else f"{self.t_to:g} s"
        return f"{name} {lo}-{hi}"


def segment_sources(sources, config, t_from=None, t_to=None) -> list[SegmentSource]:
    """The segments of a check: ``sources`` (one or several files), or the configuration's
    ``[[segments]]`` (files relative to the configuration file), never both."""
    given = [] if sources is None else ([sources] if isinstance(sources, (str, Path)) or hasattr(sources, "columns")
                                        else list(sources))
    if config.segments:
        if given:
            raise InputError(f"{config.source}: [[segments]] lists the records; give no input files besides "
                             f"(got {', '.join(str(s) for s in given)})")
        if t_from is not None or t_to is not None:
            raise InputError(f"{config.source}: [[segments]] gives each segment its from/to; --from/--to "
                             "would be ambiguous")
        base = Path(config.source).parent if not config.source.startswith("<") else Path(".")
        return [SegmentSource(str(base / e.file) if not Path(e.file).is_absolute() else e.file, e.from_, e.to)
                for e in config.segments]
    if not given:
        raise InputError("no input: give a record file, or [[segments]] in the configuration")
    return [SegmentSource(s, t_from, t_to) for s in given]


def per_segment_parameters(config) -> frozenset[str]:
    """Parameters of which each segment has its own value (module docstring)."""
    own = {f"{c.name}.bias" for c in channels.CATALOGUE.values() if c.datum}
    if config.wind.per_segment:
        own |= {"wind.north", "wind.east", "wind.down"}
    return frozenset(own)


def _solve(problems: Sequence[CheckProblem], per_segment, options, progress, earlier=None) -> JointSolution:
    segs = []
    for p in problems:
        theta, x0, w = p.start()
        segs.append(JointSegment(model=p.model, data=p.data, weights=p.weights, estimate=tuple(p.estimate),
                                 theta=theta, x0=x0, w=w))
    sol = identify_segments(segs, per_segment, options, progress)
    if earlier is not None:
        sol = replace(sol, segments=tuple(r.after(e) for r, e in zip(sol.segments, earlier.segments)))
    return sol


def _warm(problems, sol):
    return [p.warm(r) for p, r in zip(problems, sol.segments)]


def _fit_delays(problems, per_segment, options, progress, sol, passes=MAX_DELAY_PASSES):
    """Re-centre the shared delays of every segment (:func:`smoothid.check.run._fit_delays`)."""
    for _ in range(passes):
        if not sol.segments[0].converged:
            break
        new = next((b for p, r in zip(problems, sol.segments) if (b := _new_bases(p, r)) is not None), None)
        if new is None:
            break
        problems = [p.with_delay_bases(new) for p in problems]
        starts = [w.with_delay_bases(new) for w in _warm(problems, sol)]
        sol = _solve(starts, per_segment, options, progress, sol)
    return problems, sol


def _pooled_noise(problems, sol):
    """Each segment's levels with every estimated output level replaced by the residual RMS of
    that channel over all segments (the levels are shared per channel)."""
    out = []
    for p in problems:
        cols = []
        for c in p.outputs:
            parts = [r.residuals[:, q.outputs.index(c)] if c in q.outputs else np.full(q.data.N, np.nan)
                     for q, r in zip(problems, sol.segments)]
            cols.append(np.concatenate(parts))
        out.append(p.with_noise(relaxed_noise(p.levels, p.outputs, np.stack(cols, axis=1))))
    return out


def _fit_datums(problems, per_segment, options, progress, sol):
    for _ in range(MAX_DATUM_PASSES):
        new = [_new_datums(p, r) for p, r in zip(problems, sol.segments)]
        if all(d is None for d in new):
            break
        problems = [p if d is None else p.with_datums(d) for p, d in zip(problems, new)]
        starts = [w if d is None else w.with_datums(d) for w, d in zip(_warm(problems, sol), new)]
        sol = _solve(starts, per_segment, options, progress, sol)
    return problems, sol


def identify_check_segments(problems: Sequence[CheckProblem], per_segment, options, relax_noise: bool = True,
                            progress=None) -> tuple[list[CheckProblem], JointSolution, int]:
    """``(final problems, solution, relaxation passes)``: the steps of
    :func:`smoothid.check.run.identify_check` (delay re-centring, noise relaxation, datums)
    for segments that share their parameters."""
    problems = [p.with_delay_bases(p.delay_bases()) if p.spec.delays else p for p in problems]
    sol = _solve([filtered(p, options.discretization) for p in problems], per_segment, options, progress)
    problems, sol = _fit_delays(problems, per_segment, options, progress, sol)
    relaxations = 0
    if relax_noise and any(p.levels[c].source == "estimated" for p in problems for c in p.outputs):
        relaxed = _pooled_noise(problems, sol)
        if progress is not None:
            progress("noise relaxation", sol.segments[0].iterations, sol.segments[0].cost)
            report = progress

            def progress(stage, iteration, cost):
                report(f"{stage} (after noise relaxation)", iteration, cost)
        sol = _solve(_warm(relaxed, sol), per_segment, options, progress, sol)
        problems, sol = _fit_delays(relaxed, per_segment, options, progress, sol)
        relaxations = 1
    problems, sol = _fit_datums(problems, per_segment, options, progress, sol)
    results = []
    for p, r in zip(problems, sol.segments):
        if p.spec.delays:
            r = replace(r, outputs=p.unshift(r.outputs), residuals=p.unshift(r.residuals))
        results.append(r)
    return list(problems), replace(sol, segments=tuple(results)), relaxations


def failed_solution(problems: Sequence[CheckProblem], per_segment, reason: str) -> JointSolution:
    """The solution of a joint identification that broke down (an arithmetic exception,
    :data:`smoothid.check.run.NUMERICAL_ERRORS`): every segment is
    :func:`~smoothid.check.run.numerical_failure` (its starting parameters, no trajectory,
    status NUMERICAL_FAILURE and the reason), no shared uncertainty, no information."""
    names: list[str] = []
    for i, p in enumerate(problems):
        for n in p.estimate:
            key = shared_name(n, i, per_segment, len(problems))
            if key not in names:
                names.append(key)
    segs = tuple(numerical_failure(p, reason) for p in problems)
    estimates = np.full(len(names), np.nan)
    for i, (p, r) in enumerate(zip(problems, segs)):
        for n, v in zip(p.estimate, r.estimates):
            estimates[names.index(shared_name(n, i, per_segment, len(problems)))] = v
    K = len(names)
    return JointSolution(names=tuple(names), estimates=estimates, statistics=no_statistics(K),
                         information=np.zeros((len(problems), K, K)), segments=segs)


def checked_solution(sol: JointSolution) -> JointSolution:
    """``sol`` with every segment marked NUMERICAL_FAILURE when the cost, the estimates or the
    smoothed states of any one of them are not finite (:func:`~smoothid.check.run.checked_result`):
    the segments share one cost and one set of estimates, so one broken segment breaks all."""
    checked = [checked_result(r) for r in sol.segments]
    bad = next((r for r in checked if r.status is Status.NUMERICAL_FAILURE), None)
    if bad is None:
        return sol
    return replace(sol, segments=tuple(r if r.status is Status.NUMERICAL_FAILURE
                                       else replace(r, status=Status.NUMERICAL_FAILURE, message=bad.message)
                                       for r in checked))

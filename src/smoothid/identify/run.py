"""``smoothid.identify``: a user model identified from data by any of three methods, in passes.

The method (:data:`METHODS`) runs on one engine problem per segment
(:func:`smoothid.methods.solve_segments`): the paper's smoothing identification (joint
sweeps), filter error (extended Kalman filter, sensitivity filters) or output error (no
process noise). Around it, each continuation warm-started and labelled (:data:`PASSES`):

* **bounds** (:mod:`smoothid.identify.bounds`): estimates that end outside their bounds are
  held there and the rest identified again; held ones whose gradient points back inside are
  released;
* **noise relaxation**: output noise levels estimated from the data are replaced by the RMS
  of the residuals over all segments and the identification continued once (as a check does;
  ``relax_noise=False`` keeps the first levels). The smoothed residuals understate the
  measurement noise where the smoother follows part of it (large process noise): give the
  levels where they are known.

A computation that breaks down numerically ends as ``Status.NUMERICAL_FAILURE`` with the
reason (:func:`smoothid.check.pipeline.failed_solution`), never a traceback; bad input is an
:class:`~smoothid.errors.InputError` before anything is computed.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

import jax.numpy as jnp
import numpy as np

from smoothid.check.noise import NoiseLevel
from smoothid.check.pipeline import NUMERICAL_ERRORS, checked_solution, failed_solution
from smoothid.engine.options import IdentifyOptions
from smoothid.engine.model import Model as EngineModel
from smoothid.engine.segments import JointSolution
from smoothid.errors import InputError
from smoothid.methods import solve_segments

from smoothid.engine.options import free_indices

from .bounds import base_name, outside, segment_estimates, to_release
from .marginal import identify_marginal, log_det_model
from .data import segment_data
from .linear import LinearModel
from .model import Model, check_model
from .problem import build_problems, initial_states, noise_levels, parameter_specs
from .result import IdentifyResult

__all__ = ["identify", "METHODS", "PASSES"]

#: The methods of :func:`identify` (names of :data:`smoothid.methods.METHODS`).
METHODS = ("smoothing", "filter-error", "output-error")

#: What each kind of pass is, for the console, the report and the convergence figure.
PASSES = {
    "identification": "the identification",
    "bound": "estimates outside their bounds held at them; identifying the others again, warm-started",
    "bound release": "a held estimate whose gradient points back inside released; identifying again, warm-started",
    "noise relaxation": "output noise levels set to the residual RMS; identifying again, warm-started",
    "marginal likelihood": "the log-determinant term of the marginal likelihood modelled about the estimate as a "
                           "prior (the process noise integrated out); identifying again, warm-started",
}


def public_model(model) -> Model:
    """A :class:`Model` from a :class:`Model`, a :class:`LinearModel` or an engine model."""
    if isinstance(model, LinearModel):
        return model.model()
    if isinstance(model, Model):
        return model
    if isinstance(model, EngineModel):
        check_model(model)
        return Model.from_engine(model)
    raise InputError(f"model: expected a smoothid.Model, got {type(model).__name__}")


class _Runner:
    """The method on a list of problems, its passes joined into one solution."""

    def __init__(self, method, per_segment, options, progress, likelihood="joint"):
        self.method, self.per_segment, self.options, self.progress = method, frozenset(per_segment), options, progress
        self.marginal = method == "smoothing" and likelihood == "marginal"

    def _solve(self, problems, options, progress):
        if self.marginal:
            return identify_marginal(problems, self.per_segment, options, progress)
        return solve_segments(self.method, problems, self.per_segment, options, progress)

    def solve(self, problems, earlier: JointSolution | None = None, label: str = "identification") -> JointSolution:
        progress = self.progress
        if earlier is not None and progress is not None:
            progress(label, earlier.iterations, earlier.cost)
            report = progress

            def progress(stage, iteration, cost):
                report(f"{stage} ({label})", iteration, cost)

        sol = self._solve(problems, self.options, progress)
        return sol if earlier is None else sol.after(earlier, label)

    def gradients(self, problems) -> tuple[JointSolution, dict[str, float]]:
        """The method's solution at the problems' start without an iteration, and the gradient
        of its cost there by shared name (with ``dL`` for the marginal likelihood)."""
        opts = replace(self.options, bfgs=replace(self.options.bfgs, max_iterations=0))
        probe = solve_segments(self.method, problems, self.per_segment, opts, None)
        grads: dict[str, float] = {}
        for i, (p, r) in enumerate(zip(problems, probe.segments)):
            extra = np.zeros(len(r.names))
            if self.marginal:
                extra = log_det_model(p.model, self.options.discretization,
                                      tuple(free_indices(p.model, p.estimate)), r.theta_full, r.states, r.noise,
                                      p.data, p.weights)[1]
            for n, g, d in zip(r.names, r.gradient, extra):
                key = f"{n}[{i + 1}]" if f"{n}[{i + 1}]" in probe.names else n
                # a shared entry: every segment's result carries the summed gradient of J*
                grads[key] = grads.get(key, float(g)) + float(d)
        return probe, grads


def _continued(problems, sol: JointSolution, estimates, held: Mapping[str, float], warm_noise: bool):
    """The problems started where ``sol`` ended, with ``estimates`` per segment and the held
    names set to their bounds."""
    out = []
    for i, (p, r) in enumerate(zip(problems, sol.segments)):
        theta = np.asarray(r.theta_full, dtype=float).copy()
        names = p.model.full_parameter_names
        for shared, value in held.items():
            base, seg = base_name(shared)
            if base in names and (seg is None or seg == i):
                theta[names.index(base)] = value
        weights = replace(p.weights, theta0=jnp.asarray(theta))
        out.append(replace(p, weights=weights, estimate=tuple(estimates[i]), theta=theta,
                           x0=np.asarray(r.states[0], dtype=float),
                           w=np.asarray(r.noise, dtype=float) if warm_noise else None))
    return out


def _relaxed_levels(model, levels, sol: JointSolution) -> dict[str, NoiseLevel] | None:
    """Estimated output levels replaced by the residual RMS pooled over the segments."""
    new = dict(levels)
    changed = False
    for j, o in enumerate(model.outputs):
        if levels[o].source != "estimated":
            continue
        r = np.concatenate([np.asarray(s.residuals[:, j]) for s in sol.segments])
        r = r[np.isfinite(r)]
        if r.size:
            new[o] = NoiseLevel(max(float(np.sqrt(np.mean(r**2))), 1e-300), "residuals")
            changed = True
    return new if changed else None


def _with_levels(problems, model, levels):
    R_inv = jnp.asarray([1.0 / levels[o].sigma ** 2 for o in model.outputs])
    return [replace(p, weights=replace(p.weights, R_inv=R_inv)) for p in problems]


def identify(
    model,
    data,
    *,
    estimate=None,
    noise: Mapping[str, float] | None = None,
    x0=None,
    x0_sigma=None,
    method: str = "smoothing",
    segments: Sequence[tuple[float, float]] | None = None,
    per_segment: Sequence[str] = (),
    parameters: Mapping | None = None,
    relax_noise: bool = True,
    likelihood: str = "marginal",
    max_iterations: int | None = None,
    options: IdentifyOptions | None = None,
    progress=None,
) -> IdentifyResult:
    """Identify the parameters of a user model from data (module docstring).

    Args:
        model: a :class:`smoothid.Model` (or a :class:`~smoothid.identify.linear.LinearModel`).
        data: a pandas DataFrame (``time``, the model's inputs and outputs by name; NaN = no
            sample), a CSV path, or a list of them (segments sharing their parameters).
        estimate: names to estimate (model parameters, ``<output>.bias``, ``<output>.scale``);
            default every parameter that is not fixed.
        noise: 1-sigma by output (measurement noise) and by process noise (its sample held
            over one interval); outputs not given are estimated from the data.
        x0: initial state start, ``{state: value}`` or (n,), or one per segment.
        x0_sigma: ``{state: sigma}``: a prior on the initial state about ``x0`` (default none).
        method: ``"smoothing"`` (the paper's), ``"filter-error"`` or ``"output-error"``.
        segments: ``[(t_from, t_to), ...]`` windows of one DataFrame, each a segment.
        per_segment: names each segment has its own value of (a bias per manoeuvre).
        parameters: ``{name: Parameter | value}`` overriding the model's (start, bounds,
            fixed), also for ``<output>.bias`` and ``<output>.scale``.
        relax_noise: relax estimated output noise levels to the residuals (one more pass).
        likelihood: of the smoothing method: ``"joint"`` (the paper's: J of Eq. 3 minimised over
            states, noise and parameters) or ``"marginal"`` (the likelihood with the process
            noise integrated out, filter error's; :mod:`smoothid.identify.marginal`).
        max_iterations: parameter updates per pass at most.
        options: engine options (:class:`~smoothid.engine.options.IdentifyOptions`).
        progress: ``progress(stage, iteration, cost)``.

    Returns:
        An :class:`~smoothid.identify.result.IdentifyResult`.

    Raises:
        InputError: bad input, in one line naming the function, column or key.
    """
    t_start = time.perf_counter()
    if method not in METHODS:
        raise InputError(f"method: unknown method '{method}' (expected one of {', '.join(METHODS)})")
    model = public_model(model)
    options = options or IdentifyOptions()
    if max_iterations is not None:
        options = replace(options, bfgs=replace(options.bfgs, max_iterations=int(max_iterations)))
    segs = segment_data(data, model, segments)
    specs = parameter_specs(model, estimate, parameters)
    per = tuple(per_segment)
    bad = [n for n in per if n not in specs.estimate]
    if bad:
        raise InputError(f"per_segment: '{bad[0]}' is not estimated (per-segment names must be in estimate)")
    levels = noise_levels(model, segs, noise, method)
    x0s = initial_states(model, segs, x0)
    problems = build_problems(model, segs, specs, levels, x0s, x0_sigma)
    if likelihood not in ("joint", "marginal"):
        raise InputError(f"likelihood: expected 'joint' or 'marginal', got {likelihood!r}")
    runner = _Runner(method, per, options, progress, likelihood)
    warm_noise = method == "smoothing"
    held: dict[str, float] = {}
    try:
        sol = runner.solve(problems)
        problems, sol, held = _bounded(runner, problems, sol, specs, held, warm_noise)
        if relax_noise and sol.converged:
            relaxed = _relaxed_levels(model, levels, sol)
            if relaxed is not None:
                levels = relaxed
                problems = _with_levels(_continued(problems, sol, [p.estimate for p in problems], held, warm_noise),
                                        model, levels)
                sol = runner.solve(problems, sol, "noise relaxation")
                problems, sol, held = _bounded(runner, problems, sol, specs, held, warm_noise)
        sol = checked_solution(sol)
    except NUMERICAL_ERRORS as exc:
        sol = failed_solution(problems, frozenset(per), f"{type(exc).__name__}: {exc}")
    return IdentifyResult.build(model=model, method=method, segments=segs, problems=problems, solution=sol,
                                specs=specs, levels=levels, held=held, per_segment=per,
                                wall_time=time.perf_counter() - t_start,
                                coloured=_coloured_factors(problems, sol, options, per, method))


def _coloured_factors(problems, sol, options, per_segment, method):
    """(K,) Morelli-Klein factors of ``sol`` when some output's residuals are coloured, else
    None (:func:`smoothid.engine.sandwich.shared_correction_factors`). Output error's
    innovations are its residuals: its problems are taken without their process noise, as the
    method takes them (Morelli and Klein's original case)."""
    from dataclasses import replace as _replace

    import jax.numpy as jnp

    from smoothid.check.verdict import whiteness
    from smoothid.engine.sandwich import COLOURED_P, shared_correction_factors

    if not sol.converged or not len(sol.names):
        return None
    p_values = [whiteness(col[np.isfinite(col)])[1] for r in sol.segments for col in np.asarray(r.residuals).T]
    if not any(np.isfinite(p) and p < COLOURED_P for p in p_values):
        return None
    if method == "output-error":
        problems = [_replace(p, weights=_replace(p.weights, Q=jnp.zeros_like(p.weights.Q))) for p in problems]
    return shared_correction_factors(problems, sol, options.discretization, frozenset(per_segment))


#: Rounds of holding and releasing bounded estimates at most.
MAX_BOUND_ROUNDS = 8


def _bounded(runner: _Runner, problems, sol: JointSolution, specs, held: dict, warm_noise: bool):
    """The active set of :mod:`smoothid.identify.bounds` around ``runner``."""
    if not specs.bounded():
        return problems, sol, held
    held = dict(held)
    count = len(problems)
    for _ in range(MAX_BOUND_ROUNDS):
        if not sol.converged:
            break
        new = outside(sol, specs, held)
        if new:
            held.update(new)
            problems = _continued(problems, sol, segment_estimates(specs.estimate, held, count), held, warm_noise)
            sol = runner.solve(problems, sol, "bound")
            continue
        if not held:
            break
        probe, grads = runner.gradients(_continued(problems, sol, segment_estimates(specs.estimate, {}, count), held,
                                                   warm_noise))
        name = to_release(probe, grads, held, specs)
        if name is None:
            break
        del held[name]
        problems = _continued(problems, sol, segment_estimates(specs.estimate, held, count), held, warm_noise)
        sol = runner.solve(problems, sol, "bound release")
    return problems, sol, held

"""From an identified set of segments to a :class:`~smoothid.check.result.CheckResult`: the
tables, the verdict and the warnings (the one builder of a check's result).

Per segment: the smoothed table, residual statistics, the initial check, the verdict of every
output channel (:mod:`smoothid.check.verdict`) with its likely cause, and one row per input
with its faults (:mod:`smoothid.check.faults`). Shared: the parameter table (one row per entry
of the shared vector), the correlations, each segment's share of the information, and the
warnings. A channel the residual screen puts down to a delay, or cannot explain, is tested by a
diagnostic refit with its likely causes freed (:func:`_refit_explain`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd

from smoothid import channels
from smoothid.aircraft.kinematic import INPUT_CHANNELS
from smoothid.channels import PRESET_DELAY_GROUPS
from smoothid.engine.sandwich import COLOURED_P, shared_correction_factors
from smoothid.engine.segments import JointSolution, shared_name
from smoothid.engine.status import Status
from smoothid.errors import InputError
from smoothid.io import Config
from smoothid.io.config import DelaysSection, EstimateSection
from smoothid.io.record import caveats

from .faults import input_faults, with_inputs
from .imu import imu_position_hint
from .pipeline import identify_check
from .problem import CheckProblem, build_problem
from .result import CheckResult, SegmentResult
from .tables import initial_check_table, parameter_table, residual_table, smoothed_table
from .verdict import (ColouredEvidence, channel_verdicts, diagnose, verdict_state, verdict_table, with_delay_lags,
                      with_refit_causes)

__all__ = ["build_result", "DELAY_SIGNIFICANCE", "WHAT_IF_ITERATIONS", "WHAT_IF_DELAY_PASSES"]

#: A delay found by the refit of :func:`_delays_explain` must exceed this many standard errors.
DELAY_SIGNIFICANCE = 3.0
#: The refit is a diagnostic: a few iterations and delay re-centring passes at most.
WHAT_IF_ITERATIONS = 15
WHAT_IF_DELAY_PASSES = 3


def _segment_warnings(problem: CheckProblem, res, residual_stats: pd.DataFrame, consistency: pd.DataFrame
                      ) -> list[str]:
    warnings = caveats(problem.record.notes)
    for row in consistency.itertuples():
        if getattr(row, "role", "output") == "input":
            if row.cause == "input fault":
                warnings.append(f"input {row.channel} has faults: {row.detail}")
            continue
        if verdict_state(row.consistent) is False:
            warnings.append(f"{row.channel} is inconsistent with the kinematics: {row.detail}")
    unchecked = [r.channel for r in consistency.itertuples()
                 if getattr(r, "role", "output") == "output" and verdict_state(r.consistent) is None]
    if unchecked:
        warnings.append(f"{', '.join(unchecked)} not checked: the smoother follows {'it' if len(unchecked) == 1 else 'them'} "
                        "far below the noise floor, so the kinematics cannot contradict "
                        f"{'it' if len(unchecked) == 1 else 'them'} (an autopilot's estimate, or a process noise large "
                        "enough to fit any value); see the verdict table")
    for row in residual_stats.itertuples():
        if row.noise_source == "config" and not (0.5 < row.ratio < 2.0):
            warnings.append(
                f"residual RMS of {row.channel} is {row.ratio:.2f} times the configured noise level: "
                "the [noise] entry or the model may be wrong, and standard errors scale with it"
            )
    hint = imu_position_hint(problem, res) if np.all(np.isfinite(np.asarray(res.noise))) else None
    if hint:
        warnings.append(hint)
    return warnings


def _shifted_as(refit: CheckProblem, final: CheckProblem) -> CheckProblem:
    """The refit's problem with the delay groups it shares with ``final`` shifted as there:
    the identification's re-centring passes need not be repeated (the octorotor's refit spent
    13 of its 23 sweeps on them). Only the point of expansion of the first-order delay model
    moves; the refit still starts from the dead-reckoned record, not from the solution (started
    from it, with the new causes free, it crawled and had not converged after 15 iterations)."""
    mine = final.delay_bases()
    shared = {g: v for g, v in mine.items() if g in refit.spec.delay_groups}
    return refit.with_delay_bases({**refit.delay_bases(), **shared}) if shared else refit


def _refit_explain(records, config: Config, problems, verdicts, method, options, per_segment, original):
    """Refit once, every segment together, with the likely causes of every inconsistent channel
    freed, and keep the causes the refit confirms. Freed: the delay of its group (its
    ``[delays]`` group, else the preset groups gnss, airdata, attitude, baro, else the channel
    alone); its own scale factor and bias when they are not estimated; a constant wind when it
    is an air-data channel and no wind is modelled. A channel is put down to the freed
    parameter of its own that is most significant (beyond ``DELAY_SIGNIFICANCE`` standard
    errors) when the channel is consistent in the refit; a channel the residual screen blamed on
    a delay gets the fitted lag. The refit is a diagnostic, not the result: a few iterations,
    without the noise estimation. The residual screen of :func:`~smoothid.check.verdict.diagnose`
    alone confuses causes the smoother has spread over several channels (a scale factor of a
    nearly constant airspeed looks like a wind), and underestimates a lag. ``original``: the
    identification's own segment results (the delays it estimated already)."""
    suspects = sorted({v.channel for seg in verdicts for v in seg if v.consistent is False and v.cause is not None
                       and v.cause != "input fault"})
    if not suspects:
        return verdicts
    defined = {**PRESET_DELAY_GROUPS, **config.delays.groups}
    spec = problems[0].spec
    outputs = set().union(*(p.outputs for p in problems))
    estimated = set(n for p in problems for n in p.estimate)
    group_of = {c: spec.delay_group_of(c) or next((g for g, chans in defined.items() if c in chans), c)
                for c in suspects}
    groups = {g: tuple(c for c in defined.get(g, (g,)) if c in outputs) for g in set(group_of.values())}
    own = {c: [f"{c}.{k}" for k in ("scale", "bias") if f"{c}.{k}" not in estimated] for c in suspects}
    airdata = set(channels.family("airdata"))
    wind = spec.wind == "none" and any(c in airdata for c in suspects) and any(
        "horizontal" in channels.channel(c).fixes for c in outputs)
    extra = [f"{g}.delay" for g in groups] + [n for c in suspects for n in own[c]]
    what_if = config.model_copy(update={
        "estimate": EstimateSection(parameters=tuple(dict.fromkeys(tuple(n for p in problems for n in p.estimate)
                                                                   + tuple(extra)))),
        "delays": DelaysSection(max_delay=config.delays.max_delay,
                                groups={**config.delays.groups, **dict(spec.delays), **groups}),
        **({"wind": config.wind.model_copy(update={"model": "constant"})} if wind else {}),
    })
    quick = replace(options.identify, bfgs=replace(options.identify.bfgs, max_iterations=WHAT_IF_ITERATIONS))
    try:
        refit = [_shifted_as(build_problem(r, what_if), p) for r, p in zip(records, problems)]
        p2, sol, _ = identify_check(refit, method, quick, per_segment, estimate_noise=False,
                                 delay_passes=WHAT_IF_DELAY_PASSES)
    except InputError:  # a diagnostic that cannot run changes no verdict
        return verdicts
    if not sol.converged:  # the freed causes do not make sense of the records: no verdict from them
        return verdicts
    names = list(sol.names)

    def significance(n):
        if n not in names:
            return 0.0
        i = names.index(n)
        nominal = 1.0 if n.endswith(".scale") else 0.0
        return abs(sol.estimates[i] - nominal) / sol.stderr[i] if sol.stderr[i] > 0 else 0.0

    lags = {g: float(sol.estimates[names.index(f"{g}.delay")]) for g in groups}
    freed = [n for n in names if n in extra or (wind and n.startswith("wind."))]
    confirmed = [n for n in freed if significance(n) > DELAY_SIGNIFICANCE]
    disc = options.identify.discretization
    out = []
    for seg, p, r, r0 in zip(verdicts, p2, sol.segments, original):
        after = {v.channel: v for v in channel_verdicts(p.record.channels, p.outputs, r.residuals,
                                                         _evidence(p, r, disc))}
        found = {}
        for c in suspects:
            if c not in after or after[c].consistent is not True:
                continue
            cands = {n: significance(n) for n in own[c] + [f"{group_of[c]}.delay"]
                     + (["wind.north", "wind.east"] if wind and c in airdata else [])}
            best = max(cands, key=cands.get)
            if cands[best] <= DELAY_SIGNIFICANCE:
                if confirmed:  # explained by another channel's cause, which the refit confirmed
                    found[c] = ("other", ", ".join(confirmed), float("nan"), float("nan"))
                continue
            kind = "wind" if best.startswith("wind.") else best.rsplit(".", 1)[1]
            i = names.index(best)
            found[c] = (kind, best, float(sol.estimates[i]), float(sol.stderr[i]))
        delay_explained = {c for c, f in found.items() if f[0] == "delay"}
        already = {g: float(r0.value(f"{g}.delay")) for g in groups if f"{g}.delay" in r0.names}
        seg = with_delay_lags(seg, lags, group_of, delay_explained, already)
        out.append(with_refit_causes(seg, {c: f for c, f in found.items() if f[0] != "delay"}))
    return out


def _evidence(problem: CheckProblem, res, disc) -> dict[str, ColouredEvidence]:
    """What judges the channels of ``problem`` with a time-correlated error model
    (:class:`~smoothid.check.verdict.ColouredEvidence`): their whitened innovations about the
    solution ``res`` and their total error, in the record's rows."""
    errors = problem.spec.errors
    if not errors or not np.all(np.isfinite(res.states)):
        return {}
    import jax
    import jax.numpy as jnp

    from smoothid.engine.coloured import error_state
    from smoothid.engine.likelihood import innovations

    model = problem.model
    e, _ = jax.jit(innovations, static_argnames=("model", "disc"))(
        model, disc, jnp.asarray(res.theta_full), jnp.asarray(res.states), jnp.asarray(res.noise), problem.data,
        problem.weights)
    e = np.where(np.asarray(problem.data.mask), np.asarray(e), np.nan)
    err = np.full(e.shape, np.nan)
    for o, k, _ in errors:
        err[:, model.outputs.index(o)] = res.states[:, model.states.index(error_state(o, k))]
    if problem.spec.delays:
        e, err = problem.unshift(e), problem.unshift(err)
    sigmas = problem.record.sigmas
    out = {}
    for o, k, _ in errors:
        j = model.outputs.index(o)
        level = problem.levels[error_state(o, k)]
        reported = None
        if o in sigmas.columns:  # the receiver's own accuracy (issue 19 item 2): RMS over its samples
            s = sigmas[o].to_numpy(dtype=float)
            s = s[np.isfinite(s)]
            reported = float(np.sqrt(np.mean(s**2))) if s.size else None
        out[o] = ColouredEvidence(whitened=e[:, j], total=res.residuals[:, j] + err[:, j], reported=reported,
                                  level=level.sigma, stated=level.stated)
    return out



def _coloured(verdicts) -> bool:
    """Whether any checked output of any segment has residuals that fail the whiteness test."""
    return any(v.whiteness_p < COLOURED_P for vs in verdicts for v in vs
               if np.isfinite(v.whiteness_p) and verdict_state(v.consistent) is not None)


#: The largest sensor bias (SI, by the channel's unit) presented as an estimate: 20 deg/s for a
#: gyro, 2 g for an accelerometer, beyond the bias of any sensor a flight-test record carries.
#: A static ground log without GNSS returned ay.bias = -108 m/s^2 at "20 standard errors":
#: only the bias along gravity is seen there, and the rest wandered along the flat direction.
PLAUSIBLE_BIAS = {"rad/s": math.radians(20.0), "m/s^2": 2.0 * 9.80665}


def _not_an_estimate(table: pd.DataFrame, name: str) -> None:
    """Mark row ``name`` of a parameter table (in place) not identifiable: no standard error."""
    for col in ("stderr", "display_stderr", "stderr_cr"):
        if col in table.columns:
            table.loc[name, col] = np.nan
    table.loc[name, "identifiable"] = False


def with_plausible_biases(table: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The parameter table with every input sensor's bias beyond :data:`PLAUSIBLE_BIAS` marked
    not identifiable (no standard error), and one warning per such bias."""
    out, warnings = table.copy(), []
    for name, row in table.iterrows():
        if row["kind"] != "bias" or row["channel"] not in INPUT_CHANNELS or not bool(row["identifiable"]):
            continue
        unit = channels.channel(row["channel"]).si_unit
        limit = PLAUSIBLE_BIAS.get(unit)
        if limit is None or abs(float(row["value"])) <= limit:
            continue
        _not_an_estimate(out, name)
        warnings.append(f"{name} = {float(row['display_value']):.4g} {row['display_unit']} is beyond any sensor's bias "
                        f"({limit * float(row['display_value']) / float(row['value']):.3g} {row['display_unit']}): "
                        "the data do not determine it, and it is not an estimate (on a record without velocities "
                        "or positions only the accelerometers' bias along gravity is seen)")
    return out, warnings


#: A delay whose standard error exceeds this share of ``max_delay`` is not timed by the record:
#: its two-sigma interval then spans a fifth of the range the check allows, more than a 5 Hz
#: receiver's sample interval at the default 1 s (the shared 6.3 s static record gave 6,315 +-
#: 429 ms, then -42 +- 265 and -68 +- 232 ms as the passes changed; the flights with GNSS give
#: 1-5 ms).
DELAY_RESOLUTION = 0.1


#: A delay's first-order term is the output's rate along the noise-free dynamics, driven by the
#: measured inputs (``aircraft/kinematic.py``: the specific force for a velocity, the rates for
#: an attitude); where less than this share of an input's variance is signal, the term is mostly
#: that input's noise and least squares pulls the delay toward zero with a small standard error
#: (errors in variables). The PX4 crash log, vibrating at 4-7 m/s^2 per sample, gave 1.5 +- 0.9
#: ms against the cross-correlation's 182 ms; the point-sampled mission log -0.4 +- 2.3 ms.
DELAY_REGRESSOR_RELIABILITY = 0.5


def input_reliability(records, inputs) -> float | None:
    """The reliability ratio of the inputs ``inputs`` together, the smallest over ``records``
    (each a :class:`~smoothid.io.FlightRecord`): ``1 - sum noise^2 / sum variance`` of their
    samples, the noise by third differences (:func:`~smoothid.check.noise.estimate_noise_sigma`).
    Pooled, because a delay's term mixes them (the specific force is rotated into each velocity
    component): an input without excitation adds its noise and no signal. None when no record
    has any of them."""
    from .noise import estimate_noise_sigma

    worst = None
    for rec in records:
        noise = total = 0.0
        for c in inputs:
            if c not in rec.channels.columns:
                continue
            v = rec.channels[c].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if v.size < 8:
                continue
            noise += estimate_noise_sigma(v) ** 2
            total += float(np.var(v))
        if total > 0.0:
            ratio = max(0.0, 1.0 - noise / total)
            worst = ratio if worst is None else min(worst, ratio)
    return worst


def delay_regressors(spec) -> dict[str, tuple[str, ...]]:
    """``<group>.delay`` -> the measured inputs its first-order term is driven by: the
    accelerometers for a group with a velocity (m/s) channel, the gyros for one with an
    attitude; a group of positions and heights alone has none (its rate is a velocity state)."""
    out = {}
    for g, chans in spec.delays:
        inputs: tuple[str, ...] = ()
        if any(channels.channel(c).si_unit == "m/s" for c in chans):
            inputs += ("ax", "ay", "az")
        if any(channels.channel(c).family == "attitude" for c in chans):
            inputs += ("p", "q", "r")
        if inputs:
            out[f"{g}.delay"] = inputs
    return out


def with_bounded_delays(table: pd.DataFrame, max_delay: float, attenuated=None) -> tuple[pd.DataFrame, list[str]]:
    """The parameter table with every delay (``<group>.delay``, s) beyond ``max_delay`` or with
    a standard error above :data:`DELAY_RESOLUTION` times it marked not identifiable (no
    standard error), and one warning per such delay (issue 20: what cannot be seen is not a
    number). The first-order delay model is exact only near its whole-sample shift, which
    ``max_delay`` bounds, so a value beyond it is an extrapolation, not an estimate.
    ``attenuated``: ``<group>.delay -> (reliability, inputs)`` of :func:`input_reliability` for
    the delays whose regressor is mostly noise (:data:`DELAY_REGRESSOR_RELIABILITY`)."""
    out, warnings = table.copy(), []
    attenuated = attenuated or {}
    static = ("the record does not change enough to time this group (a static or very short record), so it is "
              "not an estimate")
    for name, row in table.iterrows():
        if not str(name).endswith(".delay") or not bool(row["identifiable"]):
            continue
        value, err = float(row["value"]) * 1e3, float(row["stderr"]) * 1e3  # ms
        if abs(value) > max_delay * 1e3:
            reason = f"the fit put it at {value:.0f} ms, beyond the {max_delay * 1e3:.0f} ms that [delays] " \
                     f"max_delay allows; {static}"
        elif not (np.isfinite(err) and err <= DELAY_RESOLUTION * max_delay * 1e3):
            reason = f"the fit put it at {value:.0f} ms, its standard error ({err:.0f} ms) above " \
                     f"{DELAY_RESOLUTION:.0%} of max_delay; {static}"
        elif str(name) in attenuated:
            ratio, inputs = attenuated[str(name)]
            reason = (f"the fit put it at {value:.0f} +- {err:.0f} ms, but its first-order term is driven by the "
                      f"measured {', '.join(inputs)}, of whose variance only {ratio:.0%} is signal on this record "
                      "(vibration, or a point-sampled IMU's aliasing): such a term pulls the estimate toward zero "
                      "and shrinks its standard error, so it is not an estimate")
        else:
            continue
        _not_an_estimate(out, name)
        warnings.append(f"{name} is not identifiable: {reason}")
    return out, warnings


def attenuated_delays(records, spec) -> dict[str, tuple[float, tuple[str, ...]]]:
    """``<group>.delay -> (reliability, inputs)`` for the delays of ``spec`` whose regressor
    (:func:`delay_regressors`) is mostly noise on ``records`` (below
    :data:`DELAY_REGRESSOR_RELIABILITY`), for :func:`with_bounded_delays`."""
    out = {}
    for name, inputs in delay_regressors(spec).items():
        ratio = input_reliability(records, inputs)
        if ratio is not None and ratio < DELAY_REGRESSOR_RELIABILITY:
            out[name] = (ratio, inputs)
    return out


def _with_sandwich(table: pd.DataFrame, sol: JointSolution, factors) -> pd.DataFrame:
    """The parameter table with ``stderr_cr`` (the Cramér-Rao value), ``stderr_factor`` and,
    where a factor is known, ``stderr`` (and its display) the corrected value. A factor below
    one (innovations negatively correlated) is not applied: the bound is kept."""
    out = table.copy()
    out["stderr_cr"] = out["stderr"]
    out["stderr_factor"] = np.nan
    if factors is None:
        return out
    by_name = dict(zip(sol.names, np.asarray(factors, dtype=float)))
    f = np.array([by_name.get(n, np.nan) for n in out.index])
    use = np.isfinite(f) & (f > 1.0)
    out["stderr_factor"] = f
    out.loc[use, "stderr"] = out.loc[use, "stderr_cr"] * f[use]
    out.loc[use, "display_stderr"] = out.loc[use, "display_stderr"] * f[use]
    return out


def _parameters(sol: JointSolution, per_segment, count: int) -> pd.DataFrame:
    """The shared parameter table: each segment's rows under their shared names, once."""
    rows, seen = [], set()
    for i, r in enumerate(sol.segments):
        for row in parameter_table(r).itertuples(index=False):
            key = shared_name(row.name, i, per_segment, count)
            if key in seen:
                continue
            seen.add(key)
            rows.append({**row._asdict(), "name": key, "segment": i + 1 if key != row.name else 0})
    table = pd.DataFrame(rows, columns=list(parameter_table(sol.segments[0]).columns) + ["segment"])
    table.index = pd.Index(table["name"].tolist())
    return table


def build_result(records, config: Config, problems, sol: JointSolution, labels, method: str, options,
                 per_segment=frozenset(), explain_delays: bool = True, stated=None) -> CheckResult:
    """The :class:`CheckResult` of segments ``problems`` (from ``records``) identified as ``sol``;
    ``stated`` the problems and results the input faults are judged in
    (:func:`~smoothid.check.pipeline.identify_check`), ``problems`` and ``sol`` by default."""
    disc = options.identify.discretization
    count = len(problems)
    evidence = [_evidence(p, r, disc) if sol.status is not Status.NUMERICAL_FAILURE else {}
                for p, r in zip(problems, sol.segments)]
    verdicts = [channel_verdicts(p.record.channels, p.outputs, r.residuals, ev)
                for p, r, ev in zip(problems, sol.segments, evidence)]
    if sol.status is not Status.NUMERICAL_FAILURE:  # no trajectory to diagnose or refit from
        verdicts = [diagnose(v, time=p.record.time, outputs=p.outputs, residuals=r.residuals, model_outputs=r.outputs,
                             heading=r.states[:, 2], estimated=set(r.names))
                    for v, p, r in zip(verdicts, problems, sol.segments)]
        if explain_delays:
            verdicts = _refit_explain(records, config, problems, verdicts, method, options, per_segment,
                                      sol.segments)
    segments = []
    stated_problems, stated_results = stated if stated is not None else (problems, sol.segments)
    for label, p, r, v, ps, rs in zip(labels, problems, sol.segments, verdicts, stated_problems, stated_results):
        residual_stats = residual_table(p, r)
        consistency = with_inputs(verdict_table(v), p, r, input_faults(ps, rs))
        segments.append(SegmentResult(
            label=label, problem=p, engine=r, smoothed=smoothed_table(p, r, disc), residual_stats=residual_stats,
            initial_check=initial_check_table(p, disc), consistency=consistency,
            warnings=_segment_warnings(p, r, residual_stats, consistency)))
    table = _parameters(sol, per_segment, count)
    factors = None
    if sol.status is not Status.NUMERICAL_FAILURE and len(sol.names) and _coloured(verdicts):
        factors = shared_correction_factors(problems, sol, disc, per_segment)
    table = _with_sandwich(table, sol, factors)
    table, implausible = with_plausible_biases(table)
    table, untimed = with_bounded_delays(table, config.delays.max_delay, attenuated_delays(records, problems[0].spec))
    not_estimates = implausible + untimed
    info = np.asarray(sol.information)
    diag = np.stack([np.diag(m) for m in info], axis=1) if info.size else np.zeros((len(sol.names), count))
    with np.errstate(invalid="ignore", divide="ignore"):
        share = diag / diag.sum(axis=1, keepdims=True)
    information = pd.DataFrame(share, index=list(sol.names), columns=list(labels)).loc[table.index]
    corr = pd.DataFrame(sol.correlation, index=list(sol.names), columns=list(sol.names)).loc[table.index, table.index]
    # The record's caveats first, then the identification's, then each channel's.
    warnings = [] if sol.converged else [f"the identification did not converge: {sol.message}"]
    warnings += not_estimates

    def add(seg, items):
        for w in items:
            if not any(w in x for x in warnings):
                warnings.append(w if count == 1 else f"{seg.label}: {w}")

    for seg in segments:
        add(seg, caveats(seg.record.notes))
    warnings += [w for w in sol.warnings if w not in warnings]
    for seg in segments:
        add(seg, seg.warnings)
    return CheckResult(segments=tuple(segments), engine=sol, parameters=table, correlation=corr,
                       information=information, config=config, warnings=warnings, method=method)

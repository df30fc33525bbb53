"""Flight-test data consistency check (Secs. III and IV): record in, identified errors out.

The application layer. :func:`check` reads a record (:mod:`smoothid.io`), builds the problem of
the 9-state kinematic model (:mod:`smoothid.check.problem`), runs the identification
(:mod:`smoothid.check.run`, the algorithm itself lives in :mod:`smoothid.engine` and the
methods in :mod:`smoothid.methods`) and lays the result out as tables in the units a
flight-test engineer reads (:mod:`smoothid.check.tables`). Nothing here is numerical beyond
bookkeeping.
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from smoothid.engine.discretize import Discretization
from smoothid.engine.identify import IdentifyOptions
from smoothid.errors import InputError
from smoothid.io import Config, load_config, read_record
from smoothid.io.plausibility import check_record
from smoothid.methods import METHODS

from .noise import NoiseLevel, estimate_noise_sigma
from .problem import CheckProblem, build_problem
from .result import CheckResult
from .run import NUMERICAL_ERRORS, checked_result, identify_check, numerical_failure
from .tables import initial_check_table, parameter_table, residual_table, smoothed_table
from .faults import input_faults, with_inputs
from .memory import guard_memory
from .verdict import channel_verdicts, verdict_table

__all__ = ["CheckOptions", "CheckProblem", "CheckResult", "NoiseLevel", "check", "build_problem",
           "estimate_noise_sigma"]


@dataclass(frozen=True)
class CheckOptions:
    """Options of :func:`check`.

    Attributes:
        identify: engine options (discretisation, stopping rules, uncertainty).
        relax_noise: replace estimated output noise levels by residual RMS and re-identify once.
        memory_limit: bytes the check may use; None: the memory available (the memory guard,
            :mod:`smoothid.check.memory`).
    """

    identify: IdentifyOptions = IdentifyOptions(discretization=Discretization(substeps=1, input_hold="linear"))
    relax_noise: bool = True
    memory_limit: float | None = None


#: State dimension a method solves, from the model's n and the number of estimated errors k.
_STATES = {"augmented": lambda n, k: n + k, "smack": lambda n, k: 18 + k}


def _warnings(problem: CheckProblem, res, residual_stats: pd.DataFrame, consistency: pd.DataFrame) -> list[str]:
    warnings = list(res.warnings)
    if not res.converged:
        warnings.insert(0, f"the identification did not converge: {res.message}")
    for row in consistency.itertuples():
        if getattr(row, "role", "output") == "input":
            if row.cause == "input fault":
                warnings.append(f"input {row.channel} has faults: {row.detail}")
            continue
        if not row.consistent:
            cause = f"; likely cause: {row.cause}" if isinstance(row.cause, str) else ""
            warnings.append(f"{row.channel} is inconsistent with the kinematics: {row.detail}{cause}")
    for row in residual_stats.itertuples():
        if row.noise_source == "config" and not (0.5 < row.ratio < 2.0):
            warnings.append(
                f"residual RMS of {row.channel} is {row.ratio:.2f} times the configured noise level: "
                "the [noise] entry or the model may be wrong, and standard errors scale with it"
            )
    return warnings


def check(
    source,
    config: Config | str | Path | None = None,
    *,
    estimate=None,
    format: str | None = None,  # noqa: A002
    t_from: float | None = None,
    t_to: float | None = None,
    method: str = "smoothing",
    allow_truncated: bool = False,
    options: CheckOptions = CheckOptions(),
    progress=None,
) -> CheckResult:
    """Check a flight record for kinematic consistency and identify its sensor errors.

    Args:
        source: a file path (CSV, Parquet, MAT, ULog, DataFlash) or a pandas DataFrame laid
            out like the CSV (column ``time`` and canonical channels, SI).
        config: a :class:`~smoothid.io.Config`, a path to a TOML file, or None (defaults).
        estimate: override of ``[estimate] parameters``: ``"p.bias,phi.scale"`` or a list.
        format, t_from, t_to: passed to :func:`smoothid.io.read_record`.
        method: ``"smoothing"`` (the paper's algorithm) or a comparison, see
            :data:`smoothid.methods.METHODS`.
        allow_truncated: read a damaged autopilot log up to the damage instead of failing.
        options: see :class:`CheckOptions`.
        progress: ``progress(stage, iteration, cost)`` callback.

    Raises:
        InputError: bad input (the message names the file, column or key).
    """
    if method not in METHODS:
        raise InputError(f"--method: unknown method '{method}' (expected one of {', '.join(METHODS)})")
    if not isinstance(config, Config):
        config = load_config(config)
    config = config.merge_estimate(estimate)
    record = read_record(source, config, format=format, t_from=t_from, t_to=t_to, allow_truncated=allow_truncated)
    check_record(record, config)  # the input contract: gaps, units (docs/reliability.md)
    problem = build_problem(record, config)
    n, k = problem.model.n, len(problem.estimate)
    guard_memory(str(record.source), problem.data.N, _STATES.get(method, lambda n, k: n)(n, k), len(problem.outputs),
                 k, float(record.time[-1] - record.time[0]), limit=options.memory_limit)
    opts = options.identify
    try:
        problem, res, relaxations = identify_check(problem, method, opts, options.relax_noise, progress)
    except NUMERICAL_ERRORS as exc:  # exit 3 with the report, never a traceback
        res, relaxations = numerical_failure(problem, f"{type(exc).__name__}: {exc}"), 0
    res = checked_result(res)
    residual_stats = residual_table(problem, res)
    consistency = verdict_table(channel_verdicts(problem.record.channels, problem.outputs, res.residuals))
    consistency = with_inputs(consistency, problem, res, input_faults(problem, res))
    return CheckResult(
        problem=problem,
        engine=res,
        parameters=parameter_table(res),
        smoothed=smoothed_table(problem, res),
        residual_stats=residual_stats,
        correlation=pd.DataFrame(res.correlation, index=list(res.names), columns=list(res.names)),
        initial_check=initial_check_table(problem, opts.discretization),
        consistency=consistency,
        warnings=_warnings(problem, res, residual_stats, consistency),
        method=method,
        relaxations=relaxations,
    )


class _CallableModule(types.ModuleType):
    """``smoothid.check`` is this package and, called, the function :func:`check`: the public
    API ``smoothid.check(source, config)`` and the package layout keep the same name."""

    def __call__(self, *args, **kwargs) -> CheckResult:
        return check(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

"""The result of a consistency check: the engine's result, the tables, and ``parameters.json``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pandas as pd

from smoothid.engine.result import IdentificationResult
from smoothid.io import FlightRecord

from .faults import consistency_json
from .problem import CheckProblem

__all__ = ["CheckResult"]


def _finite(x) -> float | None:
    """A float for JSON; None for NaN or inf (JSON has neither)."""
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True, eq=False)
class CheckResult:
    """Result of a consistency check, with tables as pandas DataFrames.

    Attributes:
        problem: the problem solved (with the noise levels of the last identification).
        engine: the identification result (estimates, uncertainty, trajectory, counters).
        parameters: one row per estimated error: ``name, channel, kind, value, stderr, unit``
            (SI) and ``display_value, display_stderr, display_unit`` (deg, deg/s, g, m);
            scale factors are dimensionless and reported as they are (Eq. 12).
        smoothed: one row per record row (see :mod:`smoothid.check.tables`).
        residual_stats: per output channel: samples used, mean, standard deviation and RMS of
            the residual, the noise level assumed, and RMS / assumed.
        correlation: correlation matrix of the estimates.
        initial_check: the record integrated with nominal parameters (Figs. 2 and 3):
            ``time``, states, and ``integrated.<ch>`` for every output channel.
        consistency: the verdict per output channel (:mod:`smoothid.check.verdict`): residual
            RMS, noise floor, their ratio, whiteness, consistent or not and the likely cause;
            and one row per input (``role`` "input", :mod:`smoothid.check.faults`): consistent
            unless its smoothed sensor noise shows faults, listed in ``faults``.
        warnings: everything a user must know before trusting the numbers.
        method: the identification method's name.
        relaxations: noise-relaxation passes (0 or 1).
    """

    problem: CheckProblem
    engine: IdentificationResult
    parameters: pd.DataFrame
    smoothed: pd.DataFrame
    residual_stats: pd.DataFrame
    correlation: pd.DataFrame
    initial_check: pd.DataFrame
    consistency: pd.DataFrame | None = None
    warnings: list[str] = field(default_factory=list)
    method: str = "smoothing"
    relaxations: int = 0

    @property
    def converged(self) -> bool:
        return self.engine.converged

    @property
    def record(self) -> FlightRecord:
        return self.problem.record

    def summary(self) -> str:
        return self.engine.summary()

    def to_json(self) -> dict:
        """The content of ``parameters.json``."""
        e = self.engine
        params = {}
        for row in self.parameters.itertuples():
            ok = bool(getattr(row, "identifiable", True))
            params[row.name] = {
                "value": float(row.value),
                "stderr": _finite(row.stderr) if ok else None,
                "identifiable": ok,
                "unit": row.unit,
                "display": {"value": float(row.display_value),
                            "stderr": _finite(row.display_stderr) if ok else None, "unit": row.display_unit},
            }
        return {
            "converged": bool(e.converged),
            "status": e.status.name.lower(),
            "cost": _finite(e.cost),
            "iterations": int(e.iterations),
            "parameters": params,
            "method": self.method,
            "solver": e.method,
            "message": e.message,
            "passes": int(e.passes),
            "state_dimension": int(e.state_dimension),
            "smoothings": int(e.smoothings),
            "smoother_iterations": int(e.smoother_iterations),
            "gradient_norm": _finite(e.gradient_norm),
            "cost_history": [_finite(c) for c in e.cost_history],
            "noise_relaxations": self.relaxations,
            "correlation": {
                "names": list(self.correlation.index),
                "matrix": [[_finite(x) for x in row] for row in self.correlation.to_numpy()],
            },
            "noise": {k: {"sigma": v.sigma, "source": v.source} for k, v in self.problem.levels.items()},
            "samples": {k: dict(v) for k, v in self.record.counts.items()},
            "consistency": consistency_json(self.consistency) if self.consistency is not None else {},
            "consistent": bool(self.consistency["consistent"].all()) if self.consistency is not None else None,
            "warnings": list(self.warnings),
            "timing": {"compile_s": float(e.compile_time), "run_s": float(e.run_time)},
            "source": str(self.record.source),
            "notes": list(self.record.notes),
        }

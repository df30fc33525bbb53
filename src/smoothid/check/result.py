"""The result of a consistency check: the engine's result, the tables, and ``parameters.json``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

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
        parameters: one row per estimated error, indexed by name
            (``result.parameters.loc["p.bias", "value"]``): ``name, channel, kind, value,
            stderr, unit`` (SI) and ``display_value, display_stderr, display_unit`` (deg,
            deg/s, g, m); scale factors are dimensionless (unit "1", shown "-"; Eq. 12).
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
        truth: true values (SI) of the parameters of a simulated flight, shown beside the
            estimates (:meth:`with_truth`); None for real data.
        truth_source: where the truth came from (a ``truth.json``), for the report.
        command: the command line that produced the result, for the report's run details.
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
    truth: Mapping[str, float] | None = None
    truth_source: str | None = None
    command: str | None = None

    @property
    def converged(self) -> bool:
        return self.engine.converged

    @property
    def record(self) -> FlightRecord:
        return self.problem.record

    @property
    def consistent(self) -> bool | None:
        """Every output channel consistent (None without a verdict)."""
        if self.consistency is None or not len(self.consistency):
            return None
        return bool(self.consistency["consistent"].all())

    def with_truth(self, truth: Mapping[str, float] | str | Path, source: str | None = None) -> "CheckResult":
        """A copy that knows the true parameter values (SI) of a simulated flight: a mapping, or
        the path of a ``truth.json`` written by ``smoothid simulate`` (its ``"parameters"``).
        Parameters missing from it are nominal (bias 0, scale factor 1), as the simulator writes
        only the errors it applied."""
        if isinstance(truth, (str, Path)):
            import json

            from smoothid.errors import InputError

            path = Path(truth)
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                values = {str(k): float(v) for k, v in data["parameters"].items()}
            except FileNotFoundError:
                raise InputError(f"{truth}: truth file not found") from None
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                raise InputError(f"{truth}: not a truth.json of smoothid simulate (expected "
                                 f'{{"parameters": {{"p.bias": 0.0003, ...}}}}; {type(exc).__name__})') from None
            return replace(self, truth=values, truth_source=source or str(truth))
        return replace(self, truth={str(k): float(v) for k, v in dict(truth).items()}, truth_source=source)

    def with_command(self, command: str) -> "CheckResult":
        """A copy that records the command line that produced it (shown in the report)."""
        return replace(self, command=str(command))

    def summary(self) -> str:
        """The verdict, the estimates in display units (deg/s, deg, g, m) and the warnings, as text."""
        from smoothid.report.text import summary_text

        return summary_text(self)

    def __repr__(self) -> str:
        verdict = {True: "consistent", False: "NOT consistent", None: "no verdict"}[self.consistent]
        return (f"<CheckResult {self.record.source!r}: {verdict}, "
                f"{'converged' if self.converged else 'NOT converged'}, {len(self.parameters)} parameters, "
                f"{len(self.warnings)} warnings>")

    def write_report(self, out_dir, name: str = "report.html") -> Path:
        """Write the HTML report into ``out_dir`` (created) and return its path."""
        from smoothid.report.html import write_report

        return write_report(self, Path(out_dir) / name)

    def write_outputs(self, out_dir, report: bool = True) -> dict[str, Path]:
        """Write ``parameters.json``, ``smoothed.csv`` and (unless ``report=False``)
        ``report.html`` into ``out_dir``; returns their paths by kind."""
        from smoothid.report.outputs import write_outputs

        return write_outputs(self, out_dir, report=report)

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
            "truth": dict(self.truth) if self.truth is not None else None,
            "command": self.command,
        }

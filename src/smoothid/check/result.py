"""The result of a consistency check: the engine's result, the tables, and ``parameters.json``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from smoothid.engine.result import IdentificationResult
from smoothid.io import FlightRecord

from .faults import consistency_json
from .problem import CheckProblem

__all__ = ["CheckResult", "SegmentedResult"]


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
            "meta": dict(self.record.meta),
            "truth": dict(self.truth) if self.truth is not None else None,
            "command": self.command,
        }


@dataclass(frozen=True, eq=False)
class SegmentedResult:
    """Result of a check of several segments (:mod:`smoothid.check.segments`).

    Attributes:
        segments: one :class:`CheckResult` per segment, in the order given, each with the
            shared estimates and their uncertainty, its own trajectory, residuals and verdict.
        labels: a name per segment (file and window).
        parameters: the shared estimates, one row per entry of the shared vector, indexed by
            name; a per-segment parameter appears once per segment as ``name[i]`` and column
            ``segment`` says which (0 for a shared one).
        information: the share (0 to 1) of each segment in the information of each parameter
            (rows: parameters, columns: segment labels), the diagonal of each segment's
            Gauss-Newton information over their sum.
        correlation: correlation matrix of the shared estimates.
        warnings: everything a user must know, per segment prefixed by its label.
    """

    segments: tuple[CheckResult, ...]
    labels: tuple[str, ...]
    parameters: pd.DataFrame
    information: pd.DataFrame
    correlation: pd.DataFrame
    warnings: list[str] = field(default_factory=list)
    method: str = "smoothing"
    relaxations: int = 0
    truth: Mapping[str, float] | None = None
    truth_source: str | None = None
    command: str | None = None

    # The views the command line and the report share with CheckResult ----------------------
    @property
    def engine(self) -> IdentificationResult:
        """The first segment's engine result (status, counters and cost are those of the whole)."""
        return self.segments[0].engine

    @property
    def problem(self) -> CheckProblem:
        return self.segments[0].problem

    @property
    def record(self) -> FlightRecord:
        return self.segments[0].record

    @property
    def converged(self) -> bool:
        return self.engine.converged

    @property
    def consistency(self) -> pd.DataFrame:
        """Every segment's verdict, column ``segment`` (1-based) first."""
        parts = [s.consistency.assign(segment=i) for i, s in enumerate(self.segments, 1) if s.consistency is not None]
        table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
        return table[["segment"] + [c for c in table.columns if c != "segment"]] if len(table) else table

    @property
    def consistent(self) -> bool | None:
        flags = [s.consistent for s in self.segments]
        return None if any(f is None for f in flags) else all(flags)

    @property
    def smoothed(self) -> pd.DataFrame:
        """One row per input row of every segment, column ``segment`` (1-based) first."""
        parts = [s.smoothed.assign(segment=i) for i, s in enumerate(self.segments, 1)]
        table = pd.concat(parts, ignore_index=True)
        return table[["segment"] + [c for c in table.columns if c != "segment"]]

    @property
    def residual_stats(self) -> pd.DataFrame:
        parts = [s.residual_stats.assign(segment=i) for i, s in enumerate(self.segments, 1)]
        table = pd.concat(parts, ignore_index=True)
        return table[["segment"] + [c for c in table.columns if c != "segment"]]

    def with_truth(self, truth, source: str | None = None) -> "SegmentedResult":
        segs = tuple(s.with_truth(truth, source) for s in self.segments)
        return replace(self, segments=segs, truth=segs[0].truth, truth_source=segs[0].truth_source)

    def with_command(self, command: str) -> "SegmentedResult":
        return replace(self, segments=tuple(s.with_command(command) for s in self.segments), command=str(command))

    def summary(self) -> str:
        from smoothid.report.text import summary_text

        return summary_text(self)

    def __repr__(self) -> str:
        verdict = {True: "consistent", False: "NOT consistent", None: "no verdict"}[self.consistent]
        return (f"<SegmentedResult {len(self.segments)} segments: {verdict}, "
                f"{'converged' if self.converged else 'NOT converged'}, {len(self.parameters)} parameters>")

    def write_report(self, out_dir, name: str = "report.html") -> Path:
        from smoothid.report.html import write_report

        return write_report(self, Path(out_dir) / name)

    def write_outputs(self, out_dir, report: bool = True) -> dict[str, Path]:
        from smoothid.report.outputs import write_outputs

        return write_outputs(self, out_dir, report=report)

    def to_json(self) -> dict:
        """The content of ``parameters.json``: the shared estimates and a summary per segment."""
        e = self.engine
        params = {}
        for row in self.parameters.itertuples():
            ok = bool(getattr(row, "identifiable", True))
            params[row.name] = {
                "value": float(row.value), "stderr": _finite(row.stderr) if ok else None, "identifiable": ok,
                "unit": row.unit, "segment": int(row.segment) or None,
                "display": {"value": float(row.display_value),
                            "stderr": _finite(row.display_stderr) if ok else None, "unit": row.display_unit},
            }
        segments = []
        for i, (label, s) in enumerate(zip(self.labels, self.segments), 1):
            one = s.to_json()
            share = self.information[label]
            segments.append({
                "segment": i, "label": label, "source": one["source"],
                "from": float(s.record.time[0]), "to": float(s.record.time[-1]),
                "consistent": one["consistent"], "consistency": one["consistency"], "samples": one["samples"],
                "noise": one["noise"], "notes": one["notes"],
                "information_share": {k: (None if not np.isfinite(v) else float(v)) for k, v in share.items()},
            })
        return {
            "converged": bool(e.converged), "status": e.status.name.lower(), "cost": _finite(e.cost),
            "iterations": int(e.iterations), "parameters": params, "method": self.method, "solver": e.method,
            "message": e.message, "passes": int(e.passes), "smoothings": int(e.smoothings),
            "gradient_norm": _finite(e.gradient_norm), "cost_history": [_finite(c) for c in e.cost_history],
            "noise_relaxations": self.relaxations,
            "correlation": {"names": list(self.correlation.index),
                            "matrix": [[_finite(x) for x in row] for row in self.correlation.to_numpy()]},
            "consistent": self.consistent, "warnings": list(self.warnings), "segments": segments,
            "timing": {"compile_s": float(e.compile_time), "run_s": float(e.run_time)},
            "truth": dict(self.truth) if self.truth is not None else None, "command": self.command,
            "meta": dict(self.record.meta),  # the first segment's log (a fleet batch orders flights by it)
        }

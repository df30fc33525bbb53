"""What a flight record offers, before any identification: ``smoothid inspect FILE``.

:func:`inspect` reads the record as :func:`smoothid.check` would (same reader, presets,
segment and gating) and builds the problem without solving it, then reports:

* the record: source, format, time span, samples and rate of the time grid, the reader's
  notes (presets applied, segment, reference point) with the caveats marked;
* per channel: description, role, SI and display units, samples used and dropped (and why),
  the channel's own rate (median interval of its samples), the gaps in it (intervals longer
  than ``GAP_FACTOR`` times its median) and the longest;
* the parameters one may estimate (``<channel>.bias`` and ``.scale`` of every channel with
  data, and any other parameter the model has), which of them a check would estimate with
  this configuration, and why.

Nothing is identified and nothing is compiled, so it takes about as long as reading the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from smoothid import channels as catalogue
from smoothid.errors import InputError
from smoothid.io import Config, load_config, read_record
from smoothid.io.read import detect_format
from smoothid.io.record import Caveat

__all__ = ["GAP_FACTOR", "Inspection", "inspect"]

#: An interval between two samples of a channel longer than this many median intervals is a gap.
GAP_FACTOR = 3.0


@dataclass(frozen=True)
class Inspection:
    """What :func:`inspect` found.

    Attributes:
        source, format: the file (or ``"<DataFrame>"``) and the reader that read it.
        config_source: the configuration used.
        time_span: (first, last) time of the segment, s.
        samples: samples on the time grid; rate_hz: the grid's median rate.
        notes: the reader's notes; caveats: those a check lists among its warnings.
        channels: one row per channel (see the module docstring).
        parameters: one row per parameter: ``name, channel, kind, unit, estimated, why``.
        problem_error: why the problem could not be built (then ``parameters`` lists the
            bias and scale of every channel and ``estimated`` is the configuration's list).
    """

    source: str
    format: str
    config_source: str
    time_span: tuple[float, float]
    samples: int
    rate_hz: float
    notes: list[str]
    caveats: list[str]
    channels: pd.DataFrame
    parameters: pd.DataFrame
    problem_error: str | None = None
    outputs: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict:
        """A JSON-ready dict (``smoothid inspect --json``); units SI."""
        def clean(v):
            if isinstance(v, (np.floating, float)):
                return float(v) if math.isfinite(float(v)) else None
            if isinstance(v, (np.integer,)):
                return int(v)
            if isinstance(v, (np.bool_,)):
                return bool(v)
            return v

        return {
            "source": self.source,
            "format": self.format,
            "configuration": self.config_source,
            "time_span": [float(self.time_span[0]), float(self.time_span[1])],
            "samples": int(self.samples),
            "rate_hz": clean(self.rate_hz),
            "notes": list(self.notes),
            "caveats": list(self.caveats),
            "channels": [{k: clean(v) for k, v in r.items()} for r in self.channels.to_dict(orient="records")],
            "parameters": [{k: clean(v) for k, v in r.items()} for r in self.parameters.to_dict(orient="records")],
            "problem_error": self.problem_error,
        }

    def to_text(self) -> str:
        """The tables ``smoothid inspect`` prints."""
        from smoothid.report.text import plain_table

        t0, t1 = self.time_span
        lines = [f"{self.source} ({self.format}): {self.samples} samples, {t0:.3f} s to {t1:.3f} s "
                 f"({t1 - t0:.3f} s), {self.rate_hz:.4g} Hz; configuration {self.config_source}", ""]
        header, rows = self.channel_rows()
        lines += [plain_table(header, rows, left=3, title="Channels"), ""]
        header, rows = self.parameter_rows()
        lines += [plain_table(header, rows, left=4, title="Parameters one may estimate (--estimate, [estimate])"), ""]
        if self.problem_error:
            lines.append(f"cannot build the problem: {self.problem_error}")
        if self.notes:
            lines.append("Reader's notes (* = caveat, listed among a check's warnings):")
            lines += [f"  {'*' if n in self.caveats else '-'} {n}" for n in self.notes]
        return "\n".join(lines)

    def channel_rows(self) -> tuple[list[str], list[list[str]]]:
        header = ["channel", "role", "unit", "description", "used", "dropped", "rate [Hz]", "gaps",
                  "longest gap [s]", "why dropped"]
        rows = []
        for r in self.channels.itertuples(index=False):
            rows.append([r.channel, r.role, r.unit, r.description, str(r.used), str(r.dropped),
                         f"{r.rate_hz:.4g}" if math.isfinite(r.rate_hz) else "-", str(r.gaps),
                         f"{r.longest_gap:.3g}" if math.isfinite(r.longest_gap) else "-", r.reason or ""])
        return header, rows

    def parameter_rows(self) -> tuple[list[str], list[list[str]]]:
        header = ["parameter", "kind", "unit", "estimated", "why"]
        rows = [[r.name, r.kind, r.unit, "yes" if r.estimated else "no", r.why]
                for r in self.parameters.itertuples(index=False)]
        return header, rows

    def __repr__(self) -> str:
        return (f"<Inspection {self.source!r}: {self.samples} samples, {len(self.channels)} channels, "
                f"{int(self.parameters['estimated'].sum()) if len(self.parameters) else 0} of "
                f"{len(self.parameters)} parameters estimated by default>")


def _channel_stats(time: np.ndarray, values: np.ndarray) -> tuple[float, int, float]:
    """(rate Hz, gaps, longest gap s) of one channel's finite samples."""
    t = time[np.isfinite(values)]
    if t.size < 2:
        return math.nan, 0, math.nan
    dt = np.diff(t)
    med = float(np.median(dt))
    gaps = dt > GAP_FACTOR * med
    return (1.0 / med if med > 0 else math.nan), int(gaps.sum()), (float(dt[gaps].max()) if gaps.any() else math.nan)


def _unit(name: str) -> str:
    try:
        return catalogue.channel(name).si_unit
    except ValueError:
        return ""


def inspect(source, config: Config | str | Path | None = None, *, format: str | None = None,  # noqa: A002
            t_from: float | None = None, t_to: float | None = None, allow_truncated: bool = False,
            estimate=None) -> Inspection:
    """Read ``source`` as a check would and report what it offers (module docstring).

    Raises:
        InputError: the file cannot be read (the message names the fix).
    """
    from smoothid.check.problem import build_problem, gate_record
    from smoothid.io.plausibility import check_record

    if not isinstance(config, Config):
        config = load_config(config)
    config = config.merge_estimate(estimate)
    record = read_record(source, config, format=format, t_from=t_from, t_to=t_to, allow_truncated=allow_truncated)
    fmt = "dataframe" if isinstance(source, pd.DataFrame) else detect_format(Path(source), format).name
    gated = gate_record(record)
    t = np.asarray(gated.time, dtype=float)
    rows = []
    for c, counts in gated.counts.items():
        try:
            ch = catalogue.channel(c)
            desc, role, unit = ch.label, ch.role, ch.si_unit
        except ValueError:
            desc, role, unit = "", "", ""
        if c in gated.channels.columns:
            rate, gaps, longest = _channel_stats(t, gated.channels[c].to_numpy(dtype=float))
        else:
            rate, gaps, longest = math.nan, 0, math.nan
        rows.append(dict(channel=c, role=role, unit=unit, description=desc, used=int(counts.get("used", 0)),
                         dropped=int(counts.get("dropped", 0)), rate_hz=rate, gaps=gaps, longest_gap=longest,
                         reason=counts.get("reason", "") or ""))
    chan_table = pd.DataFrame(rows, columns=["channel", "role", "unit", "description", "used", "dropped", "rate_hz",
                                             "gaps", "longest_gap", "reason"])
    problem_error = None
    configured = set(config.estimate.parameters)
    try:
        problem = build_problem(record, config)
        names = list(problem.model.full_parameter_names)
        estimated = set(problem.estimate)
        outputs = tuple(problem.outputs)
    except InputError as exc:
        problem_error = str(exc)
        outputs = tuple(c for c in gated.outputs)
        present = [c for c in ("p", "q", "r", "ax", "ay", "az") if c in gated.channels.columns] + list(outputs)
        names = [f"{c}.{k}" for c in present for k in ("scale", "bias")]
        estimated = configured
    if problem_error is None:
        try:  # the input contract a check applies before anything else (docs/reliability.md)
            check_record(record, config)
        except InputError as exc:
            problem_error = str(exc)
    prows = []
    for name in sorted(names, key=lambda n: (catalogue.CANONICAL.index(n.rsplit(".", 1)[0])
                                             if n.rsplit(".", 1)[0] in catalogue.CANONICAL else 99, n)):
        channel, _, kind = name.rpartition(".")
        try:
            ch = catalogue.channel(channel)
        except ValueError:
            ch = None
        unit = "-" if kind == "scale" else (ch.si_unit if ch is not None else "")
        if ch is not None and ch.datum and kind == "bias":
            kind_text = "datum offset"
        else:
            kind_text = {"bias": "bias", "scale": "scale factor"}.get(kind, kind)
        if name in configured:
            why = f"in [estimate] of {config.source}" if config.source and not config.source.startswith("<") \
                else ("--estimate" if estimate else "default list (the six input biases)")
        elif name in estimated:
            why = "datum offset: estimated automatically (another channel fixes the height)" \
                if ch is not None and ch.datum else "added by the check"
        else:
            why = ""
        prows.append(dict(name=name, channel=channel, kind=kind_text, unit=unit, estimated=name in estimated, why=why))
    par_table = pd.DataFrame(prows, columns=["name", "channel", "kind", "unit", "estimated", "why"])
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else math.nan
    return Inspection(
        source=str(record.source), format=fmt, config_source=config.source,
        time_span=(float(t[0]), float(t[-1])) if t.size else (math.nan, math.nan), samples=int(t.size),
        rate_hz=rate, notes=list(gated.notes), caveats=[n for n in gated.notes if isinstance(n, Caveat)],
        channels=chan_table, parameters=par_table, problem_error=problem_error, outputs=outputs,
    )

"""A consistency check as one self-contained HTML page (Sec. IV, Table 1, Figs. 2 to 6).

:func:`render_report` lays out, in order: header (source, method, convergence, cost, work
and timing, samples), warnings, the identified errors in the form of Table 1, the initial
consistency check (Figs. 2, 3), the comparison after identification with residual plots
(Figs. 4 to 6), residual statistics, convergence history, per-channel sample counts and the
record's notes, the onboard estimator's biases (when logged) and the correlation matrix of
the estimates. Figures are inline base64 PNG images, styles are inline; the page loads
nothing from elsewhere. All text that comes from data is escaped with :func:`html.escape`.
"""

from __future__ import annotations

import base64
import html
import math
from datetime import datetime, timezone

import numpy as np

from smoothid import channels as catalogue
from smoothid.report import figures as F

__all__ = [
    "render_report",
    "write_report",
    "channel_description",
    "format_estimate",
    "format_number",
    "CORRELATION_HIGHLIGHT",
]

#: Correlations of the estimates with a larger magnitude are highlighted.
CORRELATION_HIGHLIGHT = 0.95

_KINDS = {"bias": "bias", "scale": "scale factor"}
_NOMINAL = {"bias": 0.0, "scale": 1.0}

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1.5em auto;
max-width:1100px;color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:2px solid #ccc;padding-bottom:.15em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f0f0f0}td.l,th.l{text-align:left}
.warn{background:#fff3cd;border:2px solid #d39e00;padding:.6em 1em;border-radius:4px}
.warn li{margin:.2em 0}.ok{background:#e8f5e9;border:1px solid #7cb342;padding:.5em 1em;border-radius:4px}
.bad{color:#b00020;font-weight:bold}.good{color:#2e7d32;font-weight:bold}
td.hi{background:#f8d7da;font-weight:bold}td.diag{color:#888}
img{max-width:100%;height:auto;display:block;margin:.5em 0}
.note{color:#555;font-size:.9em}code{background:#f4f4f4;padding:0 .2em}
"""


# ------------------------------------------------------------------------------------------
# Formatting


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def channel_description(channel: str) -> str:
    """Human description in the style of Table 1, e.g. ``"Roll rate p"``, ``"Radar radar1 range"``."""
    try:
        return catalogue.channel(channel).label
    except ValueError:
        return channel


def _unit(channel: str) -> str:
    try:
        return F.display_factor(channel)[0]
    except (ValueError, KeyError):
        return ""


def format_number(x, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; ``"n/a"`` for NaN or None."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return _e(x)
    if not math.isfinite(xf):
        return "n/a"
    return f"{xf:.{digits}g}"


def _fixed(x, decimals: int) -> str:
    """A number with a fixed number of decimals; ``"n/a"`` when not finite."""
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return "n/a"
    return f"{xf:.{decimals}f}" if math.isfinite(xf) else "n/a"


def _decimals(stderr: float) -> int | None:
    """Decimals that show ``stderr`` with 2 significant digits if they start 10-35, else 1."""
    if not (math.isfinite(stderr) and stderr > 0):
        return None
    exponent = math.floor(math.log10(stderr))
    lead = stderr / 10.0**exponent
    digits = 2 if lead < 3.55 else 1
    return max(0, digits - 1 - exponent)


def format_estimate(value: float, stderr: float) -> tuple[str, str]:
    """(value, standard error) as strings rounded to the precision of the standard error.

    The standard error keeps 2 significant digits when they read 10 to 35 and 1 otherwise,
    and the value gets the same number of decimals: ``(1.017584, 0.000224)`` gives
    ``("1.01758", "0.00022")``, ``(0.01793, 0.000647)`` gives ``("0.0179", "0.0006")``.
    Without a usable standard error the value has 6 significant digits and the error "n/a".
    """
    d = _decimals(float(stderr))
    if d is None:
        return format_number(value, 6), ("n/a" if not math.isfinite(float(stderr)) else format_number(stderr, 2))
    d = min(d, 12)
    return f"{float(value):.{d}f}", f"{float(stderr):.{d}f}"


def _table(header: list[str], rows: list[list[str]], left: int = 1, raw: bool = False) -> str:
    """An HTML table; the first ``left`` columns are left aligned. Cells are escaped unless raw."""
    def cell(tag, i, v):
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{v if raw else _e(v)}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "\n".join("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table>\n<tr>{head}</tr>\n{body}\n</table>"


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'


def _figure(result, which: str, alt: str, dpi: int) -> str:
    """An inline image of a figure, or a note when it cannot be drawn."""
    try:
        return _img(F.figure_png(result, which, dpi=dpi), alt)
    except (KeyError, ValueError, IndexError) as exc:
        return f'<p class="note">figure {_e(which)} not available: {_e(exc)}</p>'


# ------------------------------------------------------------------------------------------
# Sections


def _header(result) -> str:
    """Sec. 1: what was checked, how, and whether the identification converged."""
    e, rec = result.engine, result.problem.record
    t = np.asarray(rec.time, dtype=float)
    span = f"{t[0]:.3f} s to {t[-1]:.3f} s ({t[-1] - t[0]:.3f} s)" if t.size else "no samples"
    rate = f", {1.0 / np.median(np.diff(t)):.4g} Hz" if t.size > 1 else ""
    status = ('<span class="good">converged</span>' if e.converged
              else '<span class="bad">NOT converged</span>')
    rows = [
        ("Source", _e(rec.source)),
        ("Method", _e(getattr(result, "method", "smoothing"))),
        ("Status", f"{status}: {_e(e.message)}"),
        ("Cost J", _e(format_number(e.cost, 8))),
        ("Iterations", _e(e.iterations)),
        ("Smoothings", _e(e.smoothings)),
        ("Smoother iterations", _e(e.smoother_iterations)),
        ("Gradient norm (scaled)", _e(format_number(e.gradient_norm, 3))),
        ("Noise relaxations", _e(getattr(result, "relaxations", 0))),
        ("Compile time", _e(f"{e.compile_time:.2f} s")),
        ("Run time", _e(f"{e.run_time:.2f} s")),
        ("Samples", _e(f"{len(t)}{rate}")),
        ("Time span", _e(span)),
        ("Outputs", _e(", ".join(result.problem.outputs))),
    ]
    body = "\n".join(f'<tr><th class="l">{k}</th><td class="l">{v}</td></tr>' for k, v in rows)
    return f"<table>\n{body}\n</table>"


def _warnings(result) -> str:
    """Sec. 2: non-convergence and identifiability warnings, prominently."""
    items = list(result.warnings)
    if not result.engine.converged and not any("converge" in w for w in items):
        items.insert(0, f"the identification did not converge: {result.engine.message}")
    if not items:
        return '<div class="ok">Warnings: none.</div>'
    lis = "\n".join(f"<li>{_e(w)}</li>" for w in items)
    return f'<div class="warn"><strong>Warnings ({len(items)})</strong>\n<ul>\n{lis}\n</ul></div>'


def _verdict(result) -> str:
    """The consistency verdict per output channel (:mod:`smoothid.check.verdict`)."""
    v = getattr(result, "consistency", None)
    if v is None or not len(v):
        return "<p>No verdict.</p>"
    rows = []
    for r in v.itertuples():
        word = ('<span class="good">consistent</span>' if r.consistent
                else '<span class="bad">inconsistent</span>' + (f": {_e(r.cause)}" if isinstance(r.cause, str) else ""))
        rows.append([_e(channel_description(r.channel)), _e(r.display_unit), _e(format_number(r.display_rms)),
                     _e(format_number(r.display_noise_floor)), _e(_fixed(r.ratio, 2)), _e(format_number(r.whiteness_p, 2)),
                     word, _e(r.detail)])
    return (_table(["Channel", "Unit", "Residual RMS", "Noise floor", "Ratio", "Whiteness p", "Verdict", "Why"],
                   rows, left=2, raw=True)
            + '<p class="note">Noise floor: the channel\'s white-noise level from its high-frequency content alone '
            "(third differences), independent of the model. A channel is consistent when its residual RMS is at most "
            "1.5 times the floor and its residual passes a Ljung-Box whiteness test (20 lags, false-alarm rate 0.1 %).</p>")


def _input_faults(result) -> str | None:
    """Faults found in the inputs' smoothed noise and raw samples (:mod:`smoothid.check.faults`):
    a small table with their times, or None when there are none. Kept apart from the verdict
    table so that a redesigned report can place it where it likes."""
    v = getattr(result, "consistency", None)
    if v is None or "faults" not in v.columns:
        return None
    rows = []
    for r in v.itertuples():
        for f in (r.faults if isinstance(r.faults, list) else []):
            span = f"{f['time']:.6g} to {f['end']:.6g}" if f["end"] > f["time"] else f"{f['time']:.6g}"
            rows.append([channel_description(r.channel), f["kind"], span, format_number(f["sigmas"], 3),
                         "smoothed noise (w-hat)" if f["source"] == "w-hat" else "raw samples"])
    if not rows:
        return None
    return (_table(["Input", "Kind", "Time (s)", "Size (sigma)", "Seen in"], rows, left=2)
            + '<p class="note">Sizes in the channel\'s noise level per sample. The identified errors assume '
            "healthy inputs: a fault here biases them; check the record around these times.</p>")


def _parameters(result) -> str:
    """Sec. 3: the identified errors laid out like Table 1, in display units."""
    p = result.parameters
    if p is None or not len(p):
        return "<p>No parameters were estimated.</p>"
    rows = []
    for r in p.itertuples():
        value, err = format_estimate(r.display_value, r.display_stderr)
        nominal = _NOMINAL.get(r.kind, 0.0)
        ratio = (r.value - nominal) / r.stderr if r.stderr and math.isfinite(r.stderr) and r.stderr > 0 else math.nan
        unit = "-" if r.kind == "scale" else r.display_unit
        shown = f"{value} \u00b1 {err}" if getattr(r, "identifiable", True) else f"{value} (not identifiable)"
        rows.append([channel_description(r.channel), _KINDS.get(r.kind, r.kind), r.name, shown, unit,
                     _fixed(ratio, 1)])
    table = _table(["Channel description", "Kind", "Parameter", "Value \u00b1 std. error", "Unit",
                    "(value \u2212 nominal) / std. error"], rows, left=3)
    return (table + '<p class="note">Eq. (12): measured = s \u00b7 true + b + noise. Biases in display '
            "units (deg/s, deg, g, m, m/s); scale factors dimensionless. The ratio measures how "
            "many standard errors an estimate lies from its nominal value (0 for a bias, 1 for a "
            "scale factor).</p>")


def _initial_check(result, dpi: int) -> str:
    """Sec. 4: Figs. 2 and 3, the record integrated with nominal parameters."""
    names = [n for n in F.available_figures(result) if n.startswith("initial:")]
    if not names:
        return "<p>No output channel could be compared with the integrated record.</p>"
    intro = ('<p class="note">Measured outputs against Eqs. (16) to (18) integrated from the measured '
             "rates and specific forces with nominal parameters (no bias, unit scale factors), "
             "from the starting-point guess of the initial state.</p>")
    return intro + "\n".join(_figure(result, n, f"initial check {n[8:]}", dpi) for n in names)


def _after(result, dpi: int) -> str:
    """Sec. 5: Figs. 4 to 6, measured against model outputs after identification, with residuals."""
    keys = [k for k, _, _ in F.channel_groups(result.problem.outputs)]
    if not keys:
        return "<p>No output channels.</p>"
    parts = ['<p class="note">Model outputs include the identified output errors (E h + b, '
             "measured space). Right: residuals, measured \u2212 model, wrapped for angles; dotted "
             "lines at \u00b1 the assumed noise standard deviation.</p>"]
    for k in keys:
        parts.append(_figure(result, f"after:{k}", f"after identification {k}", dpi))
    return "\n".join(parts)


def _residual_stats(result) -> str:
    """Sec. 6: residual statistics per output channel, in display units."""
    rs = result.residual_stats
    if rs is None or not len(rs):
        return "<p>No residual statistics.</p>"
    rows = []
    for r in rs.itertuples():
        rows.append([channel_description(r.channel), r.unit, str(r.samples), format_number(r.mean),
                     format_number(r.std), format_number(r.rms), format_number(r.assumed_sigma),
                     r.noise_source, _fixed(r.ratio, 3)])
    return _table(["Channel", "Unit", "Samples", "Mean", "Std. dev.", "RMS", "Assumed \u03c3",
                   "\u03c3 source", "RMS / \u03c3"], rows, left=2)


def _convergence(result, dpi: int) -> str:
    """Sec. 7: cost against quasi-Newton iteration (Appendix B loop)."""
    cost = list(result.engine.cost_history)
    if not cost:
        return "<p>No cost history.</p>"
    final = cost[-1]
    rows = [[str(i), format_number(c, 10), format_number(c - final, 3)] for i, c in enumerate(cost)]
    return (_figure(result, "convergence", "convergence history", dpi)
            + _table(["Iteration", "Cost J", "J \u2212 J_final"], rows, left=0))


def _counts(result) -> str:
    """Sec. 8: samples used and dropped per channel, and what the reader decided."""
    rec = result.problem.record
    rows = [[c, str(v.get("used", "")), str(v.get("dropped", "")), v.get("reason", "") or ""]
            for c, v in rec.counts.items()]
    table = _table(["Channel", "Used", "Dropped", "Reason"], rows, left=1) if rows else "<p>No counts.</p>"
    notes = ("<ul>\n" + "\n".join(f"<li>{_e(n)}</li>" for n in rec.notes) + "\n</ul>") if rec.notes \
        else "<p>none</p>"
    return table + "\n<h3>Record notes</h3>\n" + notes


def _last_finite(v: np.ndarray) -> float:
    f = v[np.isfinite(v)]
    return float(f[-1]) if f.size else math.nan


def _onboard(result, dpi: int) -> str:
    """Sec. 9: the autopilot estimator's own biases beside the identified ones."""
    ob = result.problem.record.onboard_biases
    cols = [c for c in ob.columns if c.endswith(".bias")]
    params = {r.name: r for r in result.parameters.itertuples()} if result.parameters is not None else {}
    rows = []
    for c in cols:
        channel = c[: -len(".bias")]
        unit, f = F.display_factor(channel)
        v = ob[c].to_numpy(dtype=float)
        mean = float(np.nanmean(v)) * f if np.isfinite(v).any() else math.nan
        if c in params:
            val, err = format_estimate(params[c].display_value, params[c].display_stderr)
            ident = f"{val} \u00b1 {err}"
        else:
            ident = "not estimated"
        rows.append([channel_description(channel), unit, format_number(mean), format_number(_last_finite(v) * f),
                     ident])
    table = _table(["Channel", "Unit", "Onboard mean", "Onboard last", "Identified (this check)"], rows, left=2)
    note = (f'<p class="note">{len(ob)} onboard samples within the segment. The onboard estimator '
            "may use its own sign convention.</p>")
    return table + note + _figure(result, "onboard_biases", "onboard biases", dpi)


def _correlation(result) -> str:
    """Sec. 10: correlation matrix of the estimates; |r| above the threshold is highlighted."""
    c = result.correlation
    if c is None or not len(c):
        return "<p>No correlation matrix.</p>"
    names = [str(n) for n in c.index]
    M = c.to_numpy(dtype=float)
    head = '<tr><th class="l"></th>' + "".join(f"<th>{_e(n)}</th>" for n in names) + "</tr>"
    body = []
    for i, n in enumerate(names):
        cells = []
        for j in range(len(names)):
            cls = "diag" if i == j else ("hi" if abs(M[i, j]) > CORRELATION_HIGHLIGHT else "")
            attr = f' class="{cls}"' if cls else ""
            cells.append(f"<td{attr}>{_e(_fixed(M[i, j], 3))}</td>")
        body.append(f'<tr><th class="l">{_e(n)}</th>' + "".join(cells) + "</tr>")
    return (f"<table>\n{head}\n" + "\n".join(body) + "\n</table>"
            f'<p class="note">Highlighted: |r| &gt; {CORRELATION_HIGHLIGHT}; such pairs are barely '
            "separated by the data.</p>")


# ------------------------------------------------------------------------------------------


def _section(anchor: str, title: str, body: str) -> str:
    return f'<section id="{anchor}">\n<h2>{_e(title)}</h2>\n{body}\n</section>'


def render_report(result, *, title: str | None = None, dpi: int = F.DPI) -> str:
    """The whole report of a :class:`~smoothid.check.CheckResult` as one HTML string.

    Sections follow Sec. IV of the paper: Table 1 (identified errors), Figs. 2 and 3
    (initial check), Figs. 4 to 6 (after identification), then diagnostics.
    """
    r = result
    source = str(result.problem.record.source)
    title = title or f"smoothid consistency check: {source}"
    sections = [
        ("summary", "Summary", _header(r)),
        ("warnings", "Warnings", _warnings(r)),
        ("verdict", "Consistency verdict", _verdict(r)),
        *([("faults", "Input faults", faults)] if (faults := _input_faults(r)) else []),
        ("parameters", "Identified measurement errors (Table 1)", _parameters(r)),
        ("initial", "Initial consistency check (Figs. 2 and 3)", _initial_check(r, dpi)),
        ("after", "Consistency check after identification (Figs. 4 to 6)", _after(r, dpi)),
        ("residuals", "Residual statistics", _residual_stats(r)),
        ("convergence", "Convergence history", _convergence(r, dpi)),
        ("samples", "Samples per channel", _counts(r)),
    ]
    if result.problem.record.onboard_biases is not None:
        sections.append(("onboard", "Onboard estimator biases", _onboard(r, dpi)))
    sections.append(("correlation", "Correlation of the estimates", _correlation(r)))
    toc = " | ".join(f'<a href="#{a}">{_e(t)}</a>' for a, t, _ in sections)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join(_section(a, t, b) for a, t, b in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{_e(title)}</h1>\n<p class=\"note\">Generated {_e(stamp)} by smoothid. {toc}</p>\n"
        f"{body}\n</body>\n</html>\n"
    )


def write_report(result, path, **kwargs) -> None:
    """Write :func:`render_report` to ``path`` (UTF-8)."""
    from pathlib import Path

    Path(path).write_text(render_report(result, **kwargs), encoding="utf-8")

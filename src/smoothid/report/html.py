"""A consistency check as a flight-test data report: one self-contained HTML page.

:func:`render_report` lays the report out like a flight-test data report:

* **First page**: the verdict (consistent or not, converged or not) and five lines under it
  (issue 22): what was checked, what could not be and why, the caveats (the warnings that are
  the record's caveats), the sensor errors that differ from nominal, the input faults; the
  verdict per output channel; the input faults in a paragraph (how many, in which inputs,
  when, the largest few), their full list being the last appendix; the identified sensor
  errors (Table 1 of the paper), with the true values when the flight is simulated; the datum
  offsets (barometric reference, terrain height) in their own table, since they are not
  sensor errors; other estimated parameters (wind, delays); every warning, the caveats first;
  the run details (software, command, input file and its SHA-256, method, convergence, noise
  levels and configuration) and a sign-off block.
* **Figures**, numbered and captioned, on the time since take-off when the log gives one, the
  log's flight modes shaded and its arming and landing marked: the reconstructed flight path
  (ground track coloured by time, height), air data when the record measures any, measured
  against corrected inputs, wind when estimated, the initial check (Figs. 2, 3), the check
  after identification with residuals (Figs. 4 to 6).
* **Appendix**: residual statistics, convergence (figure and table), samples per channel and
  the record's notes, the onboard estimator's biases (when logged), the correlation matrix,
  every input fault.

Figures are SVG (:mod:`smoothid.report.svg`), embedded as ``data:`` images; styles are
inline; the page loads nothing from elsewhere and has no script. Print CSS keeps headings
with what follows them, figures and short tables whole, never leaves a table's first or last
row alone on a page, and prints the report id (:func:`report_id`, a hash of the inputs) and
the page number at the foot of every page. All text from data is escaped.
"""

from __future__ import annotations

import base64
import hashlib
import html
import math
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from smoothid import channels as catalogue
from smoothid.report import figures as F
from smoothid.report import svg

__all__ = [
    "render_report",
    "write_report",
    "channel_description",
    "format_estimate",
    "format_number",
    "format_sig",
    "parameter_groups",
    "report_id",
    "fault_rows",
    "CORRELATION_HIGHLIGHT",
]

#: Correlations of the estimates with a larger magnitude are highlighted.
CORRELATION_HIGHLIGHT = 0.95

_KINDS = {"bias": "bias", "scale": "scale factor", "delay": "time delay", "wind": "wind"}
_NOMINAL = {"bias": 0.0, "scale": 1.0}
_MINUS = "\u2212"

_CSS = """
:root{--ink:#1d1d1d;--muted:#5a5a5a;--rule:#c9c9c9;--ok:#1e6b2e;--bad:#a3141c}
body{font-family:"DejaVu Sans",Helvetica,Arial,sans-serif;margin:1.2em auto;max-width:980px;color:var(--ink);
line-height:1.35;padding:0 1em;font-size:14px}
header.title{border-bottom:3px solid var(--ink);padding-bottom:.4em;margin-bottom:.8em}
.kicker{font-size:.8em;letter-spacing:.08em;text-transform:uppercase;color:var(--muted)}
h1{font-size:1.5em;margin:.15em 0 .1em;word-break:break-all}
h2{font-size:1.12em;border-bottom:1px solid var(--rule);padding-bottom:.1em;margin:1.2em 0 .4em}
h3{font-size:1em;margin:.9em 0 .3em}
.meta{color:var(--muted);font-size:.86em}
table{border-collapse:collapse;margin:.35em 0;font-size:.88em}
th,td{border:1px solid var(--rule);padding:.14em .45em;text-align:right;vertical-align:top}
th{background:#f1f1f1;font-weight:600}td.l,th.l{text-align:left}
td{font-variant-numeric:tabular-nums}table.tl td:last-child,table.tl th:last-child{text-align:left}
.banner{border:2px solid;padding:.45em .8em;border-radius:3px;margin:.5em 0;font-size:1.02em}
.banner.ok{border-color:var(--ok);background:#eef7ef}.banner.bad{border-color:var(--bad);background:#fbeeee}
.banner b{font-size:1.08em}
.warn{background:#fff6d6;border:2px solid #c99400;padding:.35em .9em;border-radius:3px}
.warn ol{margin:.3em 0;padding-left:1.6em}.warn li{margin:.12em 0}
.ok{background:#eef7ef;border:1px solid #7cb342;padding:.4em .9em;border-radius:3px}
.bad{color:var(--bad);font-weight:bold}.good{color:var(--ok);font-weight:bold}.warnword{color:#8a5a00;font-weight:bold}
td.hi{background:#f8d7da;font-weight:bold}td.diag{color:#999}
figure{margin:.8em 0 1.1em;break-inside:avoid;page-break-inside:avoid}
figure img{width:100%;height:auto;display:block}
figcaption{font-size:.88em;color:var(--ink);margin:.2em 0 .3em}
.note{color:var(--muted);font-size:.86em}code,pre{background:#f5f5f5;font-size:.85em}
pre{padding:.4em .6em;white-space:pre-wrap;margin:.3em 0}
.cols{display:flex;gap:1.2em;flex-wrap:wrap;align-items:flex-start}.cols>div{flex:1 1 300px}
.signoff{display:flex;gap:1.5em;margin-top:1.2em}.signoff div{flex:1;border-top:1px solid var(--ink);
padding-top:.2em;font-size:.85em;color:var(--muted)}
.keep{break-inside:avoid;page-break-inside:avoid}
nav{font-size:.85em;color:var(--muted);margin:.3em 0}
@page{size:A4;margin:13mm 12mm 14mm}
table.summary{width:100%;font-size:.92em}table.summary th{width:7.5em;white-space:nowrap}
table.verdict td:nth-child(n+8){font-size:.92em;color:#333}
@media print{body{max-width:none;margin:0;padding:0;font-size:10.5px}nav{display:none}
.newpage{break-before:page;page-break-before:always}h2,h3{break-after:avoid;page-break-after:avoid}
tr{break-inside:avoid}thead{display:table-header-group}.banner,.warn{break-inside:avoid}
table.whole{break-inside:avoid}tbody tr:first-child,tbody tr:nth-last-child(2){break-after:avoid}
figure img{max-height:245mm;width:90%;margin:0 auto}p.note{orphans:2;widows:2}}
"""

#: A table of at most this many rows is kept on one printed page (no row left alone).
WHOLE_TABLE_ROWS = 16


# ------------------------------------------------------------------------------------------
# Formatting


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _clean(s: str) -> str:
    """No negative zero: ``-0.000`` reads as a sign that is not there."""
    t = s.lstrip("-")
    if s.startswith("-") and t.replace("0", "").replace(".", "") == "":
        return t
    return s


def channel_description(channel: str) -> str:
    """Human description in the style of Table 1, e.g. ``"Roll rate p"``, ``"Radar radar1 range"``."""
    try:
        return catalogue.channel(channel).label
    except ValueError:
        return channel


def _finite(x) -> float | None:
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return None
    return xf if math.isfinite(xf) else None


def format_number(x, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; ``"n/a"`` for NaN or None."""
    xf = _finite(x)
    if xf is None:
        return "n/a" if x is None or isinstance(x, (float, int, np.floating)) else _e(x)
    return _clean(f"{xf:.{digits}g}")


def format_sig(x, digits: int = 3) -> str:
    """``digits`` significant digits in positional notation (one format for a column of
    mixed magnitudes): ``0.0582``, ``2.92``, ``12987``; scientific below 1e-4 and from 1e7."""
    xf = _finite(x)
    if xf is None:
        return "n/a"
    if xf == 0.0:
        return "0"
    mag = math.floor(math.log10(abs(xf)))
    if mag < -4 or mag >= 7:
        return _clean(f"{xf:.{digits - 1}e}")
    decimals = max(0, digits - 1 - mag)
    return _clean(f"{xf:.{decimals}f}")


def _row_decimals(ref, digits: int = 3) -> int:
    """Decimals that show ``ref`` with ``digits`` significant digits (at least 0, at most 9):
    the numbers of one row share them, so a column never mixes notations."""
    rf = _finite(ref)
    if rf is None or rf == 0.0:
        return 3
    return int(min(9, max(0, digits - 1 - math.floor(math.log10(abs(rf))))))


def _fixed(x, decimals: int) -> str:
    """A number with a fixed number of decimals; ``"n/a"`` when not finite."""
    xf = _finite(x)
    return "n/a" if xf is None else _clean(f"{xf:.{decimals}f}")


def _pvalue(p) -> str:
    pf = _finite(p)
    if pf is None:
        return "n/a"
    if pf < 1e-300:
        return "< 1e-300"
    return f"{pf:.2f}" if pf >= 0.01 else f"{pf:.1e}"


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
    d = _decimals(float(stderr)) if _finite(stderr) is not None else None
    if d is None:
        return format_number(value, 6), ("n/a" if _finite(stderr) is None else format_number(stderr, 2))
    d = min(d, 12)
    return _clean(f"{float(value):.{d}f}"), f"{float(stderr):.{d}f}"


def _cell(tag: str, i: int, v, left: int, raw: bool, text=()) -> str:
    cls = ' class="l"' if i < left or i in text else ""
    return f"<{tag}{cls}>{v if raw else _e(v)}</{tag}>"


def _table(header: list[str], rows: list[list[str]], left: int = 1, raw: bool = False, text=(),
           cls: str | None = None) -> str:
    """An HTML table; the first ``left`` columns and the columns in ``text`` are left aligned
    (words), the others right aligned (numbers). Cells are escaped unless raw."""
    head = "".join(_cell("th", i, h, left, False, text) for i, h in enumerate(header))
    body = "\n".join("<tr>" + "".join(_cell("td", i, v, left, raw, text) for i, v in enumerate(r)) + "</tr>"
                     for r in rows)
    classes = " ".join(x for x in (cls, "whole" if len(rows) <= WHOLE_TABLE_ROWS else None) if x)
    c = f' class="{classes}"' if classes else ""
    return f"<table{c}>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def _kv_table(rows: list[tuple[str, str]]) -> str:
    body = "\n".join(f'<tr><th class="l">{k}</th><td class="l">{v}</td></tr>' for k, v in rows)
    return f"<table>\n{body}\n</table>"


# ------------------------------------------------------------------------------------------
# Figures


class _Figures:
    """Numbers figures in document order and embeds them as SVG images."""

    def __init__(self, result):
        self.result = result
        self.count = 0
        self.listed: list[tuple[int, str]] = []

    def block(self, name: str, alt: str | None = None) -> str:
        try:
            fig = F.make_figure(self.result, name)
        except (KeyError, ValueError, IndexError) as exc:
            return f'<p class="note">figure {_e(name)} not available: {_e(exc)}</p>'
        if fig is None:
            return ""
        self.count += 1
        n = self.count
        self.listed.append((n, fig.title))
        data = base64.b64encode(svg.render(fig).encode("utf-8")).decode("ascii")
        alt = alt or name.replace(":", " ").replace("_", " ")
        caption = f"<b>Figure {n}.</b> {_e(fig.title)}." + (f" {_e(fig.caption)}" if fig.caption else "")
        return (f'<figure id="figure-{n}"><figcaption>{caption}</figcaption>'
                f'<img alt="{_e(alt)}" src="data:image/svg+xml;base64,{data}"></figure>')


# ------------------------------------------------------------------------------------------
# Parameters


def _kind(name: str, kind) -> str:
    if name.startswith("wind."):
        return "wind"
    if name.endswith(".delay"):
        return "delay"
    return str(kind)


def parameter_groups(result) -> dict[str, list]:
    """Rows of ``result.parameters`` split into ``"sensor"`` errors (bias and scale factor of a
    catalogue channel), ``"datum"`` offsets (bias of a datum channel) and ``"other"``
    (wind, delays, anything else), each in table order."""
    groups: dict[str, list] = {"sensor": [], "datum": [], "other": []}
    p = result.parameters
    if p is None or not len(p):
        return groups
    for r in p.itertuples(index=False):
        kind = _kind(r.name, getattr(r, "kind", ""))
        try:
            ch = catalogue.channel(str(getattr(r, "channel", r.name.rsplit(".", 1)[0])))
        except ValueError:
            ch = None
        if ch is not None and kind == "bias" and ch.datum:
            groups["datum"].append(r)
        elif ch is not None and kind in ("bias", "scale"):
            groups["sensor"].append(r)
        else:
            groups["other"].append(r)
    return groups


def _identifiable(r) -> bool:
    """False only when the row says so (column ``identifiable``); a missing standard error
    alone (a method that computes none) is shown as n/a, not as unidentifiable."""
    flag = getattr(r, "identifiable", True)
    if flag is None or (isinstance(flag, float) and math.isnan(flag)):
        flag = True
    return bool(flag)


def _display(r) -> tuple[float, float | None, str, float]:
    """(display value, display stderr or None, display unit, factor SI -> display) of a row."""
    value = _finite(getattr(r, "display_value", None))
    unit = getattr(r, "display_unit", None) or getattr(r, "unit", "") or ""
    if value is None:
        value, factor = float(r.value), 1.0
    else:
        factor = value / float(r.value) if float(r.value) else 1.0
        if not float(r.value):
            try:
                factor = catalogue.channel(r.channel).display_factor if r.kind == "bias" else 1.0
            except (ValueError, AttributeError):
                factor = 1.0
    err = _finite(getattr(r, "display_stderr", None))
    if err is None and _finite(getattr(r, "stderr", None)) is not None:
        err = float(r.stderr) * factor
    if r.kind == "scale" or unit == "1":
        unit = "-"
    return value, err, unit, factor


def _truth_value(result, r) -> float | None:
    truth = getattr(result, "truth", None)
    if truth is None:
        return None
    if r.name in truth:
        return float(truth[r.name])
    kind = _kind(r.name, getattr(r, "kind", ""))
    return _NOMINAL.get(kind)  # the simulator leaves nominal errors out of truth.json


def _estimate_cells(result, r, truth_col: bool) -> tuple[list[str], str]:
    """Cells value +- s.e., unit, [true], z-ratio; and the row's z text."""
    value, err, unit, factor = _display(r)
    if not _identifiable(r):
        # No number where the data give none (issue 20): the warning says where the fit ended.
        cells = ["not identifiable", unit]
        if truth_col:
            t = _truth_value(result, r)
            cells.append(format_number(t * factor, 6) if t is not None else "n/a")
        return cells + ["\u2014"], ""
    v, s = format_estimate(value, err if err is not None else math.nan)
    cells = [f"{v} \u00b1 {s}", unit]
    stderr = _finite(getattr(r, "stderr", None))
    if stderr is None or stderr <= 0:
        t = _truth_value(result, r) if truth_col else None
        extra = [format_number(t * factor, 6) if t is not None else "n/a"] if truth_col else []
        return cells + extra + ["n/a"], ""
    if truth_col:
        t = _truth_value(result, r)
        if t is None:
            cells += ["n/a", "n/a"]
        else:
            d = _decimals(err) if err else None
            cells.append(_clean(f"{t * factor:.{min(d, 12)}f}") if d is not None else format_number(t * factor, 6))
            cells.append(_fixed((float(r.value) - t) / stderr, 1))
    else:
        nominal = _NOMINAL.get(_kind(r.name, r.kind), 0.0)
        cells.append(_fixed((float(r.value) - nominal) / stderr, 1))
    return cells, ""


def _sensor_table(result, rows) -> str:
    truth_col = getattr(result, "truth", None) is not None
    out = []
    for r in rows:
        cells, _ = _estimate_cells(result, r, truth_col)
        out.append([channel_description(r.channel), _KINDS.get(r.kind, r.kind), r.name] + cells)
    header = ["Channel description", "Kind", "Parameter", "Value \u00b1 std. error", "Unit"]
    header += ["True value", "(value \u2212 true) / std. error"] if truth_col else \
        ["(value \u2212 nominal) / std. error"]
    note = ("Eq. (12): measured = s \u00b7 true + b + noise. Biases in display units (deg/s, deg, g, m, m/s); "
            "scale factors dimensionless. Values are rounded to their standard error. ")
    if truth_col:
        src = getattr(result, "truth_source", None)
        note += (f"True values of the simulated flight{' from ' + str(src) if src else ''}; the last column "
                 "should lie within \u00b12 for about 95 % of the parameters.")
    else:
        note += ("The last column says how many standard errors an estimate lies from its nominal value "
                 "(0 for a bias, 1 for a scale factor): large values mean the error is significant.")
    return _table(header, out, left=3) + f'<p class="note">{_e(note)}</p>'


def _datum_table(result, rows) -> str:
    truth_col = getattr(result, "truth", None) is not None
    out = []
    for r in rows:
        value, err, unit, factor = _display(r)
        v, s = format_estimate(value, err if err is not None else math.nan)
        meaning = catalogue.channel(r.channel).datum_meaning or "reference of the channel"
        cells = [channel_description(r.channel), r.name, f"{v} \u00b1 {s}", unit, meaning]
        if truth_col:
            t = _truth_value(result, r)
            cells.append(format_number(t * factor, 6) if t is not None else "n/a")
        out.append(cells)
    header = ["Channel", "Parameter", "Value \u00b1 std. error", "Unit", "Meaning"] + (["True value"] if truth_col else [])
    return (_table(header, out, left=2, text=(3, 4)) + '<p class="note">A datum channel measures against an arbitrary reference: '
            "its bias is that reference, estimated with the other errors but not a sensor error, so it is not "
            "compared with zero.</p>")


def _other_table(result, rows) -> str:
    truth_col = getattr(result, "truth", None) is not None
    out = []
    for r in rows:
        kind = _kind(r.name, getattr(r, "kind", ""))
        cells, _ = _estimate_cells(result, r, truth_col)
        out.append([r.name, _KINDS.get(kind, kind)] + cells)
    header = ["Parameter", "Kind", "Value \u00b1 std. error", "Unit"]
    header += ["True value", "(value \u2212 true) / std. error"] if truth_col else \
        ["(value \u2212 nominal) / std. error"]
    return _table(header, out, left=2)


# ------------------------------------------------------------------------------------------
# First page


def _split(v):
    """(output rows, input rows) of a consistency table (inputs: ``role`` "input", issue 10)."""
    if v is None or "role" not in v.columns:
        return v, v.iloc[0:0] if v is not None else None
    return v[v["role"] != "input"], v[v["role"] == "input"]


def verdict_state(x) -> bool | None:
    """A ``consistent`` cell as True, False or None (not checked), whatever pandas made of it."""
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else bool(x)


def _verdict_banner(result) -> str:
    e = result.engine
    v, inputs = _split(getattr(result, "consistency", None))
    if not e.converged:
        return ('<div class="banner bad"><b>NOT CONVERGED.</b> The identification stopped before its convergence '
                f"tests were met ({_e(e.message)}): the numbers below are not final.</div>")
    if v is None or not len(v):
        return '<div class="banner bad"><b>NO VERDICT.</b> No output channel could be judged.</div>'
    seg = "segment" in v.columns

    def name(r):
        return r.channel if not seg else f"{r.channel} (segment {r.segment})"

    bad = [name(r) for r in v.itertuples() if verdict_state(r.consistent) is False]
    unchecked = [name(r) for r in v.itertuples() if verdict_state(r.consistent) is None]
    faulty = [name(r) for r in inputs.itertuples() if verdict_state(r.consistent) is False]
    n = len(v) - len(unchecked)
    tail = (f" Inputs with faults: {_e(', '.join(faulty))} (see Input faults below): the identified errors assume "
            "healthy inputs." if faulty else "")
    tail += (f" Not checked: {_e(', '.join(unchecked))} (the smoother follows them, so the kinematics cannot "
             "contradict them; see the verdict table)." if unchecked else "")
    if not n:
        return (f'<div class="banner bad"><b>NO VERDICT.</b> No output channel could be checked.{tail}</div>')
    if not bad and not faulty:
        return (f'<div class="banner ok"><b>CONSISTENT.</b> All {n} checked output channels are explained by the '
                "kinematics of a rigid aircraft, to within their noise, once the identified errors are removed."
                f"{tail}</div>")
    if not bad:
        return (f'<div class="banner bad"><b>NOT CONSISTENT.</b> All {n} checked output channels are explained by the '
                f"kinematics to within their noise, but not every input is healthy.{tail}</div>")
    return (f'<div class="banner bad"><b>NOT CONSISTENT.</b> {len(bad)} of {n} checked output channels are not '
            f"explained by the kinematics to within their noise: {_e(', '.join(bad))}. See the causes below.{tail}</div>")


def _verdict(result) -> str:
    """The consistency verdict per output channel (:mod:`smoothid.check.verdict`); the inputs'
    rows are the Input faults table."""
    v, _inputs = _split(getattr(result, "consistency", None))
    if v is None or not len(v):
        return "<p>No verdict.</p>"
    rows = []
    why = any(verdict_state(r.consistent) is not True for r in v.itertuples())
    for r in v.itertuples():
        cause = getattr(r, "cause", None)
        state = verdict_state(r.consistent)
        word = ('<span class="warnword">not checked</span>' if state is None
                else '<span class="good">consistent</span>' if state
                else '<span class="bad">inconsistent</span>' + (f": {_e(cause)}" if isinstance(cause, str) else ""))
        d = _row_decimals(r.display_noise_floor)
        seg = [str(r.segment)] if "segment" in v.columns else []
        rows.append(seg + [_e(channel_description(r.channel)), _e(r.display_unit), _e(_fixed(r.display_rms, d)),
                           _e(_fixed(r.display_noise_floor, d)), _e(_fixed(r.ratio, 2)), _e(_pvalue(r.whiteness_p)),
                           word] + ([_e(r.detail)] if why else []))
    header = ["Channel", "Unit", "Residual RMS", "Noise floor", "Ratio", "Whiteness p", "Verdict"] + (["Why"] if why else [])
    if "segment" in v.columns:
        header = ["Segment"] + header
    k = len(header) - len(["Channel", "Unit", "Residual RMS", "Noise floor", "Ratio", "Whiteness p", "Verdict"]
                          ) - (1 if why else 0)
    return (_table(header, rows, left=2 + k, raw=True, text=(6 + k, 7 + k), cls="verdict")
            + '<p class="note">Noise floor: the channel\'s white-noise level from its high-frequency content alone '
            "(third differences), independent of the model. A channel is consistent when its residual RMS is at most "
            "1.5 times the floor and its residual passes a one-sided whiteness test (the sum of its autocorrelations over "
            "lags 1 to 20, false-alarm rate 0.1 %). A channel with a time-correlated error model or a receiver's "
            "reported accuracy is judged by them instead: its whitened innovations must be white, its total error "
            "within 1.5 times the reported accuracy, its correlated error within 3 times the level stated for it. A "
            "residual below 0.3 of the floor is <i>not checked</i>: the smoother follows the channel.</p>")


#: Input faults named one by one on page one; the full list is the report's last appendix.
WORST_FAULTS = 3

_SEEN_IN = {"w-hat": "smoothed noise (w-hat)", "input": "raw samples"}


def fault_rows(result) -> list[dict]:
    """Every fault found in the inputs' smoothed noise and raw samples
    (:mod:`smoothid.check.faults`), one dict each: ``segment`` (1-based), ``channel``,
    ``kind``, ``time`` and ``end`` (log s), ``since`` and ``until`` (on the figures' time
    axis, :func:`smoothid.report.figures.time_axis`), ``sigmas``, ``seen`` (where),
    ``judged`` (False where the input is "not checked": an estimator's attitude corrections)."""
    v = getattr(result, "consistency", None)
    if v is None or "faults" not in v.columns:
        return []
    out = []
    segments = tuple(result.segments)
    for r in v.itertuples():
        faults = r.faults if isinstance(r.faults, list) else []
        k = int(getattr(r, "segment", 1) or 1)
        origin = F.time_axis(segments[min(k, len(segments)) - 1])[0]
        for f in faults:
            out.append({"segment": k, "channel": r.channel, "kind": f["kind"], "time": float(f["time"]),
                        "end": float(f["end"]), "since": float(f["time"]) - origin, "until": float(f["end"]) - origin,
                        "sigmas": float(f["sigmas"]),
                        "seen": _SEEN_IN.get(f["source"], f"the log: {f.get('detail', '')}"),
                        "judged": verdict_state(r.consistent) is False})
    return out


def _span(a: float, b: float) -> str:
    return f"{a:.2f} to {b:.2f}" if b > a else f"{a:.2f}"


def _time_word(result) -> str:
    """How the figures' time axis counts, for table headings: "since take-off" or "since the
    segment start" (of the first segment; every segment of a log counts alike)."""
    return F.time_axis(result.segments[0])[1].replace("time ", "").replace(" [s]", "")


def _input_faults(result, appendix: tuple[str, str] | None = None) -> str | None:
    """Page one's account of the input faults: how many, in which inputs, when, the worst
    few; the full list is in ``appendix`` (its anchor and letter; issue 22). None when there
    are none."""
    rows = fault_rows(result)
    if not rows:
        return None
    several = len(result.segments) > 1
    judged = [f for f in rows if f["judged"]]
    shown = judged or rows
    per = {}
    for f in shown:
        per[f["channel"]] = per.get(f["channel"], 0) + 1
    where = ", ".join(f"{c} ({n})" for c, n in per.items())
    lo, hi = min(f["since"] for f in shown), max(f["until"] for f in shown)
    # A fault the log flags itself (clipping, vibration) has no size in noise levels: after the
    # sized ones, never "n/a sigma", and never a NaN in the sort key (its order is undefined).
    worst = sorted(shown, key=lambda f: (_finite(f["sigmas"]) is None, -(_finite(f["sigmas"]) or 0.0)))[:WORST_FAULTS]
    word = _time_word(result)

    def size(f):
        sig = _finite(f["sigmas"])
        return f" of {_e(format_number(sig, 3))}\u00a0\u03c3" if sig is not None else " (flagged in the log)"

    worst_text = "; ".join(f"{_e(f['channel'])} {_e(f['kind'])}{size(f)} at "
                           f"{_e(_span(f['since'], f['until']))} s" + (f" (segment {f['segment']})" if several else "")
                           for f in worst)
    full = f' The full list is <a href="#{appendix[0]}">appendix {_e(appendix[1])}</a>.' if appendix else ""
    if judged:
        head = (f"<p><b>{len(judged)} input fault{'s' if len(judged) != 1 else ''}</b> in {_e(where)}, from "
                f"{lo:.2f} to {hi:.2f} s {_e(word)}. The largest: {worst_text}. Sizes in the channel's noise level "
                "per sample. The identified errors assume healthy inputs: a fault biases them; check the record "
                f"around these times.{full}</p>")
        if len(judged) < len(rows):
            head += (f'<p class="note">{len(rows) - len(judged)} further excursions of the smoothed noise of inputs '
                     "that are not checked are listed there too.</p>")
        return head
    # Only excursions nobody can judge (an estimator's attitude corrections look like gyro faults).
    return (f'<p>{len(rows)} excursions of the smoothed input noise in {_e(where)}, from {lo:.2f} to {hi:.2f} s '
            f"{_e(word)}, <b>not judged as faults</b>: the attitudes are the autopilot's estimates, whose corrections "
            f"look like gyro faults (the inputs are \"not checked\"). The largest: {worst_text}.{full}</p>")


def _fault_list(result) -> str:
    """The appendix of every input fault, in time order."""
    rows = fault_rows(result)
    several = len(result.segments) > 1
    word = _time_word(result)
    body = [([str(f["segment"])] if several else [])
            + [channel_description(f["channel"]), f["kind"], _span(f["since"], f["until"]), _span(f["time"], f["end"]),
               format_number(f["sigmas"], 3), f["seen"], "fault" if f["judged"] else "not judged (input not checked)"]
            for f in sorted(rows, key=lambda f: (f["segment"], f["time"]))]
    head = (["Segment"] if several else []) + ["Input", "Kind", f"Time {word} (s)", "Log time (s)", "Size (\u03c3)",
                                               "Seen in", "Judged"]
    return (_table(head, body, left=2 + several, text=(5 + several, 6 + several))
            + '<p class="note">Sizes in the channel\'s noise level per sample. An input that is "not checked" (the '
            "attitudes are an estimator's, computed from the same gyros) is listed but not judged.</p>")


#: An estimate this many standard errors or more from its nominal value is named on page one.
SIGNIFICANT = 3.0


def _names(rows, seg: bool) -> list[str]:
    return [r.channel if not seg else f"{r.channel} (segment {r.segment})" for r in rows]


def _why_not_checked(detail) -> str:
    """The reason an input is not checked, from its verdict's detail: "(not checked: REASON, ...)"."""
    text = str(detail or "")
    i = text.find("not checked: ")
    if i < 0:
        return "not judged"
    reason = text[i + len("not checked: "):]
    for stop in (", whose", ")", ";"):
        reason = reason.split(stop)[0]
    return reason.strip()


def _first_clause(text: str, limit: int = 150) -> str:
    """A caveat's first clause (up to its first colon or semicolon), for the summary."""
    for stop in (": ", "; "):
        text = text.split(stop)[0]
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "\u2026"


def _summary_lines(result, faults_anchor: tuple[str, str] | None) -> list[tuple[str, str]]:
    """The five lines under the verdict (issue 22): what was checked, what could not be and
    why, the caveats, the identified errors, the input faults; each ``(label, html)``, read
    from the verdicts, the warnings and the tables (no analysis of its own)."""
    v, inputs = _split(getattr(result, "consistency", None))
    segs = tuple(result.segments)
    seg = v is not None and "segment" in v.columns
    lines = []
    # 1 what was checked
    outputs = list(dict.fromkeys(c for s in segs for c in s.problem.outputs))
    inp = [c for c in catalogue.INPUTS if any(c in s.record.channels.columns for s in segs)]
    spans = []
    for s in segs:
        t = np.asarray(s.record.time, dtype=float)
        origin, label = F.time_axis(s)
        word = label.replace("time ", "").replace(" [s]", "")
        if t.size:
            spans.append(f"{t[-1] - t[0]:.1f} s ({t.size} samples, {t[0] - origin:.1f} to {t[-1] - origin:.1f} s {word})")
    lines.append(("Checked", _e(f"{len(outputs)} output channels ({', '.join(outputs)}) against the kinematics of a "
                                f"rigid aircraft driven by the inputs {', '.join(inp)}, over "
                                + ("; ".join(spans) or "no samples")
                                + (f" in {len(segs)} segments" if len(segs) > 1 else "") + ".")))
    # 2 what could not be checked, and why
    why = []
    if v is not None and len(v):
        unchecked = [r for r in v.itertuples() if verdict_state(r.consistent) is None]
        if unchecked:
            why.append(f"{', '.join(_names(unchecked, seg))}: the smoother follows them far below their noise, so the "
                       "kinematics cannot contradict them")
    if inputs is not None and len(inputs):
        blind = [r for r in inputs.itertuples() if verdict_state(r.consistent) is None]
        reasons = dict.fromkeys(_why_not_checked(r.detail) for r in blind)
        for reason in reasons:
            names = [r for r in blind if _why_not_checked(r.detail) == reason]
            why.append(f"the inputs {', '.join(_names(names, seg))}: {reason}")
    if not any(F.has_air_data(s) for s in segs):
        why.append("air data (airspeed, angle of attack, sideslip): the record has none")
    lines.append(("Not checked", _e("; ".join(why) + ".") if why else "nothing: every output channel was judged."))
    # 3 the caveats (the warnings that are the record's caveats)
    items = report_warnings(result)
    known = {c for s in segs for c in caveats_of(s)}
    cav = [(i, w) for i, w in enumerate(items, 1) if _is_caveat(w, known)]
    lines.append(("Caveats", "; ".join(f"{_e(_first_clause(w))} (warning {i})" for i, w in cav) + "."
                  if cav else "none."))
    # 4 the identified errors that differ from their nominal value
    groups = parameter_groups(result)
    big, small = [], 0
    for r in groups["sensor"]:
        stderr = _finite(getattr(r, "stderr", None))
        if not _identifiable(r) or stderr is None or stderr <= 0:
            continue
        z = (float(r.value) - _NOMINAL.get(_kind(r.name, r.kind), 0.0)) / stderr
        if abs(z) >= SIGNIFICANT:
            value, err, unit, _ = _display(r)
            val, se = format_estimate(value, err if err is not None else math.nan)
            big.append(f"{r.name} {val} \u00b1 {se}" + ("" if unit == "-" else f" {unit}"))
        else:
            small += 1
    if not groups["sensor"]:
        errors = "no sensor errors were estimated."
    elif big:
        errors = (f"{len(big)} differ from nominal by {SIGNIFICANT:g} standard errors or more: {', '.join(big)}"
                  + (f"; the other {small} lie within." if small else "."))
    else:
        errors = f"none of the {small} estimated sensor errors differs from nominal by {SIGNIFICANT:g} standard errors."
    truth = [r for r in groups["sensor"] if _truth_value(result, r) is not None and _identifiable(r)
             and (_finite(getattr(r, "stderr", None)) or 0) > 0]
    if truth:  # a simulated flight: the Table 1 column against the true values
        near = sum(abs(float(r.value) - _truth_value(result, r)) <= 2.0 * float(r.stderr) for r in truth)
        errors += f" Against the true values: {near} of {len(truth)} within 2 standard errors."
    lines.append(("Errors", _e(errors) + ' (<a href="#parameters">Table 1</a>)'))
    # 5 the input faults
    faults = fault_rows(result)
    judged = [f for f in faults if f["judged"]]
    where = ", ".join(dict.fromkeys(f["channel"] for f in (judged or faults)))
    see = f' (<a href="#{faults_anchor[0]}">appendix {faults_anchor[1]}</a>)' if faults_anchor and faults else ""
    if judged:
        text = f"{len(judged)} in {_e(where)}: the identified errors assume healthy inputs{see}."
    elif faults:
        text = f"none judged; {len(faults)} excursions of the smoothed noise of {_e(where)}, not judged{see}."
    else:
        text = "none found."
    lines.append(("Input faults", text))
    return lines


def caveats_of(segment) -> list[str]:
    """The caveats among a segment's record notes."""
    from smoothid.io.record import caveats

    return caveats(segment.record.notes)


def _summary(result, faults_anchor: tuple[str, str] | None) -> str:
    rows = "\n".join(f'<tr><th class="l">{_e(k)}</th><td class="l">{v}</td></tr>'
                     for k, v in _summary_lines(result, faults_anchor))
    return f'<table class="summary keep">\n{rows}\n</table>'


def _parameters(result) -> str:
    groups = parameter_groups(result)
    if not groups["sensor"]:
        return "<p>No sensor errors were estimated.</p>"
    return _sensor_table(result, groups["sensor"])


def report_warnings(result) -> list[str]:
    """Everything the report lists as a warning: the result's warnings, non-convergence, and
    every caveat of the record's notes (also when the result was assembled by hand)."""
    from smoothid.io.record import caveats

    items = list(result.warnings)
    if not result.engine.converged and not any("converge" in w for w in items):
        items.insert(0, f"the identification did not converge: {result.engine.message}")
    for seg in result.segments:
        items += [c for c in caveats(seg.record.notes) if not any(i.endswith(c) for i in items)]
    known = {c for seg in result.segments for c in caveats(seg.record.notes)}
    # the caveats of the data first: what the reader weighs before any finding (issue 22)
    return [w for w in items if _is_caveat(w, known)] + [w for w in items if not _is_caveat(w, known)]


def _is_caveat(warning: str, known) -> bool:
    """A warning that is a record's caveat (itself, or prefixed with its segment)."""
    return any(warning == c or warning.endswith(": " + c) for c in known)


def _warnings(result) -> str:
    """Non-convergence, data caveats, identifiability and inconsistency, prominently."""
    items = report_warnings(result)
    if not items:
        return '<div class="ok">Warnings: none.</div>'
    lis = "\n".join(f"<li>{_e(w)}</li>" for w in items)
    return f'<div class="warn"><strong>Warnings ({len(items)})</strong>\n<ol>\n{lis}\n</ol></div>'


def _digest(source: str) -> str | None:
    p = Path(source)
    try:
        if not p.is_file():
            return None
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def report_id(result) -> str:
    """The report's id: the first 12 hex digits of a SHA-256 over the SHA-256 of each input
    file (the samples of a record that is no file), in segment order. The same inputs give
    the same id, so a printed page names the data it came from."""
    h = hashlib.sha256()
    for source in dict.fromkeys(str(seg.record.source) for seg in result.segments):
        digest = _digest(source)
        if digest is not None:
            h.update(digest.encode("ascii"))
            continue
        for seg in result.segments:  # a DataFrame: its own samples
            if str(seg.record.source) == source:
                h.update(np.ascontiguousarray(seg.record.time, dtype=np.float64).tobytes())
                h.update(np.ascontiguousarray(seg.record.channels.to_numpy(dtype=np.float64)).tobytes())
    return h.hexdigest()[:12]


def _page_css(rid: str, name: str) -> str:
    """The printed page's footer: the report id and the record on the left, the page number
    on the right (CSS page-margin boxes, which Chromium prints from version 131)."""
    safe = "".join(ch if ch.isalnum() or ch in " ._-,()+" else "_" for ch in name)[:80]
    font = 'font-family:"DejaVu Sans",Helvetica,Arial,sans-serif;font-size:8px;color:#5a5a5a'
    return (f'@page{{@bottom-left{{content:"smoothid report {rid} \\00b7  {safe}";{font}}}'
            f'@bottom-right{{content:"page " counter(page) " of " counter(pages);{font}}}}}')


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def _config_text(result) -> str:
    """The effective configuration as TOML (defaults left out), with the parameters estimated."""
    cfg = result.config
    try:
        data = cfg.model_dump(by_alias=True, exclude_defaults=True, mode="json")
    except Exception:  # noqa: BLE001 - a configuration type we do not know: show nothing rather than fail
        data = {}
    data["estimate"] = {"parameters": list(dict.fromkeys(n for seg in result.segments for n in seg.problem.estimate))}
    lines = []
    for section, body in data.items():
        if not isinstance(body, dict) or not body:
            continue
        nested = {k: v for k, v in body.items() if isinstance(v, dict) and section in ("radars",)}
        flat = {k: v for k, v in body.items() if k not in nested}
        if flat:
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in flat.items()]
        for k, v in nested.items():
            lines.append(f"[{section}.{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines)


def _noise_table(seg) -> str:
    rows = []
    levels = seg.problem.levels
    words = {"config": "configuration", "estimated": "estimated from the data (third differences)",
             "residuals": "residual RMS", "likelihood": "maximum likelihood (the smoother's own likelihood)"}
    for c, lv in levels.items():
        try:
            ch = catalogue.channel(c)
            f, unit = ch.display_factor, ch.display_unit
        except ValueError:
            f, unit = 1.0, ""
        rows.append([c, format_sig(lv.sigma * f, 3), unit, words.get(lv.source, lv.source)])
    return _table(["Channel", "1\u03c3 per sample", "Unit", "Source"], rows, left=1, text=(2, 3))


def _run_details(result) -> str:
    import smoothid

    e = result.engine
    status = ('<span class="good">converged</span>' if e.converged else '<span class="bad">NOT converged</span>')
    try:
        import jax

        jax_version = jax.__version__
    except Exception:  # noqa: BLE001
        jax_version = "?"
    software = (f"smoothid {smoothid.__version__} (Python {platform.python_version()}, JAX {jax_version}, "
                f"NumPy {np.__version__})")
    command = getattr(result, "command", None) or "Python API: smoothid.check(...)"
    strategy = getattr(getattr(result, "options", None), "strategy", None)
    method = getattr(result, "method", "smoothing") + (f" ({e.method})" if e.method else "")
    passes = list(result.passes)
    counted = ", ".join(f"{passes.count(k)} {k}" for k in dict.fromkeys(passes[1:]))
    run = [
        ("Software", _e(software)),
        ("Command", f"<code>{_e(command)}</code>"),
        ("Method", _e(method) + (f", strategy {_e(strategy)}" if strategy else "")),
        ("Status", f"{status}: {_e(e.message)}"),
        ("Cost J", _e(format_number(e.cost, 8))),
        ("Iterations", _e(e.iterations)),
        ("Smoothings", _e(e.smoothings)),
        ("Smoother iterations", _e(e.smoother_iterations)),
        ("Passes", _e(f"{len(passes)}" + (f" (the first, then {counted})" if counted else ""))),
        ("Gradient norm (scaled)", _e(format_number(e.gradient_norm, 3))),
        ("Compile / run time", _e(f"{e.compile_time:.2f} s / {e.run_time:.2f} s")),
    ]
    segs = result.segments
    several = len(segs) > 1

    def each(fn, sep="<br>"):
        return sep.join((f"{i}: " if several else "") + fn(s) for i, s in enumerate(segs, 1))

    def span(s):
        t = np.asarray(s.record.time, dtype=float)
        return f"{t[0]:.3f} s to {t[-1]:.3f} s ({t[-1] - t[0]:.3f} s)" if t.size else "no samples"

    def samples(s):
        t = np.asarray(s.record.time, dtype=float)
        return f"{len(t)}" + (f", {1.0 / np.median(np.diff(t)):.4g} Hz" if t.size > 1 else "")

    data = [("Sources" if several else "Source", each(lambda s: _e(s.record.source)))]
    if not several:  # what the log says about the flight: airframe, hardware, firmware, start time
        data += [(k.replace("_", " ").capitalize(), _e(v)) for k, v in getattr(segs[0].record, "meta", {}).items()]
    data += [
        ("SHA-256", each(lambda s: f"<code>{_e(_digest(str(s.record.source)) or 'n/a (not a file)')}</code>")),
        ("Configuration", _e(result.config.source)),
        ("Samples", each(lambda s: _e(samples(s)))),
        ("Time span", each(lambda s: _e(span(s)))),
        ("Outputs", each(lambda s: _e(", ".join(s.problem.outputs)))),
        ("Estimated", _e(", ".join(result.parameters.index))),
    ]
    if getattr(result, "truth", None) is not None:
        data.append(("True values", _e(getattr(result, "truth_source", None) or "given (simulated flight)")))
    cfg = _config_text(result)
    noise = "".join((f"<h4>Segment {i}</h4>" if several else "") + _noise_table(s) for i, s in enumerate(segs, 1))
    return (f'<div class="cols"><div>{_kv_table(run)}</div><div>{_kv_table(data)}</div></div>'
            '<div class="cols"><div><h3>Noise levels used</h3>' + noise + "</div>"
            + '<div><h3>Configuration (effective, SI units, defaults left out)</h3>'
            + f"<pre>{_e(cfg) or 'defaults'}</pre></div></div>")


# ------------------------------------------------------------------------------------------
# Figure sections and appendix


def _figures_section(seg, figs: _Figures) -> str:
    outputs = seg.problem.outputs
    parts = []
    for name in F.PATH_FIGURES:
        parts.append(figs.block(name))
    for k, _, _ in F.channel_groups(F._integrated_channels(seg)):
        parts.append(figs.block(f"initial:{k}", f"initial check {k}"))
    for k, _, _ in F.channel_groups(outputs):
        parts.append(figs.block(f"after:{k}", f"after identification {k}"))
    return "\n".join(p for p in parts if p)


def _segments(result) -> str:
    """Per segment: its record and window, samples, verdict; then the share of each segment in
    the information of each parameter (the diagonal of its Gauss-Newton information over the
    sum), which says which manoeuvre identifies what."""
    rows = []
    for i, seg in enumerate(result.segments, 1):
        label = seg.label
        t = seg.record.time
        v = seg.consistency
        bad = [] if v is None else [str(c) for c, ok in zip(v["channel"], v["consistent"]) if verdict_state(ok) is False]
        word = ('<span class="good">consistent</span>' if not bad
                else '<span class="bad">inconsistent</span>: ' + _e(", ".join(bad)))
        rows.append([str(i), _e(label), _e(f"{t[0]:.2f}"), _e(f"{t[-1]:.2f}"), str(len(t)), word])
    table = _table(["Segment", "Record", "From (s)", "To (s)", "Samples", "Verdict"], rows, left=2, raw=True,
                   text=(5,))
    info = result.information
    head = ["Parameter"] + [f"{i}" for i in range(1, len(result.segments) + 1)]
    share_rows = [[_e(n)] + [("" if not np.isfinite(x) else f"{100 * x:.0f} %") for x in info.loc[n].to_numpy()]
                  for n in info.index]
    note = ('<p class="note">Share of each segment (columns, numbered as above) in the information of each '
            "parameter: the diagonal of the segment's Gauss-Newton information matrix over the sum of all segments. "
            "Sensor errors, delays and noise levels are shared by the segments; each has its own initial state, "
            "process noise, datum offsets and (unless [wind] per_segment = false) wind, listed as name[segment].</p>")
    return table + "\n<h3>Information per segment</h3>\n" + _table(head, share_rows, left=1) + note


def _residual_stats(result) -> str:
    """Residual statistics per output channel, in display units."""
    rs = result.residual_stats
    if rs is None or not len(rs):
        return "<p>No residual statistics.</p>"
    rows = []
    for r in rs.itertuples():
        d = _row_decimals(r.assumed_sigma)
        rows.append([channel_description(r.channel), r.unit, str(r.samples), _fixed(r.mean, d),
                     _fixed(r.std, d), _fixed(r.rms, d), _fixed(r.assumed_sigma, d),
                     r.noise_source, _fixed(r.ratio, 3)])
    return (_table(["Channel", "Unit", "Samples", "Mean", "Std. dev.", "RMS", "Assumed \u03c3",
                    "\u03c3 source", "RMS / \u03c3"], rows, left=2)
            + '<p class="note">Residual = measured \u2212 model after identification, in display units; each row '
            "has the decimals of its assumed \u03c3 to three significant digits.</p>")


def _convergence(result, figs: _Figures) -> str:
    """The convergence figure and one row per pass (what it was, its iterations, its first and
    final cost); every iteration's cost folded below it."""
    cost = list(result.engine.cost_history)
    if not cost:
        return "<p>No cost history.</p>"
    passes = F.pass_summary(result.engine)
    rows = [[str(p["number"]), p["label"], f"{p['first']}\u2013{p['last']}", str(p["iterations"]),
             f"{p['start_cost']:.6g}", f"{p['final_cost']:.6g}"] for p in passes]
    steps = []
    for p in passes:
        for i in range(p["first"], p["last"] + 1):
            steps.append([str(i), str(p["number"]), f"{cost[i]:.6g}", f"{cost[i] - p['final_cost']:.2e}"])
    return (figs.block("convergence", "convergence history")
            + _table(["Pass", "What it was", "Entries", "Iterations", "Cost J at its start", "Final cost J"],
                     rows, left=0, text=(1,))
            + '<p class="note">Each pass starts from where the one before it ended (its first entry is that '
              "start, recomputed with the pass's record shift, datum or noise levels); its iterations are the "
              "parameter updates after it.</p>"
            + f"<details><summary>The cost after each of the {len(cost)} entries</summary>"
            + _table(["Entry", "Pass", "Cost J", "J \u2212 J_final of the pass"], steps, left=0)
            + "</details>")


def _counts(seg) -> str:
    """Samples used and dropped per channel, and what the reader decided."""
    from smoothid.io.record import Caveat

    rec = seg.record
    rows = [[c, str(v.get("used", "")), str(v.get("dropped", "")), v.get("reason", "") or ""]
            for c, v in rec.counts.items()]
    table = _table(["Channel", "Used", "Dropped", "Reason"], rows, left=1, cls="tl") if rows else "<p>No counts.</p>"
    items = []
    for n in rec.notes:
        items.append(f'<li class="caveat">{_e(n)} (listed among the warnings)</li>' if isinstance(n, Caveat)
                     else f"<li>{_e(n)}</li>")
    notes = ("<ul>\n" + "\n".join(items) + "\n</ul>") if items else "<p>none</p>"
    return table + "\n<h3>Record notes</h3>\n" + notes


def _last_finite(v: np.ndarray) -> float:
    f = v[np.isfinite(v)]
    return float(f[-1]) if f.size else math.nan


def _onboard(result, seg, figs: _Figures) -> str:
    """The autopilot estimator's own biases over segment ``seg`` beside the identified ones."""
    ob = seg.record.onboard_biases
    cols = [c for c in ob.columns if c.endswith(".bias")]
    params = {r.name: r for r in result.parameters.itertuples(index=False)} if result.parameters is not None else {}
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
    return table + note + figs.block("onboard_biases", "onboard biases")


def _correlation(result) -> str:
    """Correlation matrix of the estimates; |r| above the threshold is highlighted."""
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
    whole = ' class="whole"' if len(names) <= WHOLE_TABLE_ROWS else ""
    return (f"<table{whole}>\n<thead>{head}</thead>\n" + "\n".join(body) + "\n</table>"
            f'<p class="note">Highlighted: |r| &gt; {CORRELATION_HIGHLIGHT}; such pairs are barely '
            "separated by the data.</p>")


# ------------------------------------------------------------------------------------------


def _section(anchor: str, title: str, body: str, cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    return f'<section id="{anchor}"{c}>\n<h2>{_e(title)}</h2>\n{body}\n</section>'


def _keep_heading(body: str) -> str:
    """Wrap a section's heading with its first figure (print: never a heading alone at the
    bottom of a page)."""
    i = body.find("<h2>")
    j = body.find("</figure>", i)
    if i < 0 or j < 0:
        return body
    j += len("</figure>")
    return body[:i] + '<div class="keep">' + body[i:j] + "</div>" + body[j:]


def render_report(result, *, title: str | None = None, dpi: int | None = None) -> str:
    """The whole report of a :class:`~smoothid.check.CheckResult` as one HTML string.

    ``dpi`` is accepted for compatibility and ignored: the figures are vector graphics.
    """
    r = result
    segments = tuple(result.segments)
    several = len(segments) > 1
    if several:
        source = "; ".join(result.labels)
        name = f"{len(segments)} segments"
    else:
        source = str(segments[0].record.source)
        name = Path(source).name if source and not source.startswith("<") else source
    title = title or f"Kinematic consistency check: {name}"
    figs = _Figures(segments[0])
    groups = parameter_groups(r)
    has_faults = bool(fault_rows(r))
    onboard = any(seg.record.onboard_biases is not None for seg in segments)
    letters = iter("ABCDEFGH")
    letter = {a: next(letters) for a, keep in (("residuals", True), ("convergence", True), ("samples", True),
                                                ("onboard", onboard), ("correlation", True), ("faults", has_faults))
              if keep}
    faults_at = ("faults", letter["faults"]) if has_faults else None
    faults = _input_faults(r, faults_at)
    first = [
        ("verdict", "1 Verdict", _verdict_banner(r) + _summary(r, faults_at)
         + "<h3>Verdict per output channel</h3>" + _verdict(r)
         + (f"<h3>Input faults</h3>{faults}" if faults else "")),
        ("parameters", "2 Identified measurement errors (Table 1)", _parameters(r)),
    ]
    n = 3
    if several:
        first.append(("segments", f"{n} Segments and where the information comes from", _segments(r)))
        n += 1
    if groups["datum"]:
        first.append(("datum", f"{n} Datum offsets", _datum_table(r, groups["datum"])))
        n += 1
    if groups["other"]:
        first.append(("other", f"{n} Other estimated parameters", _other_table(r, groups["other"])))
        n += 1
    first.append(("warnings", f"{n} Warnings", _warnings(r)))
    first.append(("summary", f"{n + 1} Run details", _run_details(r)))
    n += 2

    def each(fn):
        """``fn(segment)`` of every segment, under a heading each when there are several."""
        parts = []
        for i, seg in enumerate(segments, 1):
            figs.result = seg
            body = fn(seg)
            if body:
                parts.append((f"<h3>Segment {i}: {_e(seg.label)}</h3>\n" if several else "") + body)
        figs.result = segments[0]
        return "\n".join(parts)

    later = [("figures", f"{n} Figures", each(lambda seg: _figures_section(seg, figs)), "")]
    appendix = [
        ("residuals", f"{letter['residuals']} Residual statistics", each(_residual_stats)),
        ("convergence", f"{letter['convergence']} Convergence history", _convergence(segments[0], figs)),
        ("samples", f"{letter['samples']} Samples per channel", each(_counts)),
    ]
    if onboard:
        appendix.append(("onboard", f"{letter['onboard']} Onboard estimator biases",
                         each(lambda seg: _onboard(r, seg, figs) if seg.record.onboard_biases is not None else "")))
    appendix.append(("correlation", f"{letter['correlation']} Correlation of the estimates", _correlation(r)))
    if has_faults:
        appendix.append(("faults", f"{letter['faults']} Input faults, the full list", _fault_list(r)))
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    rid = report_id(r)
    import smoothid

    all_sections = [(a, t, b, "") for a, t, b in first] + later + [(a, t, b, "") for a, t, b in appendix]
    nav = " | ".join(f'<a href="#{a}">{_e(t)}</a>' for a, t, _, _ in all_sections)
    body = "\n".join(_section(a, t, b) for a, t, b in first)
    body += '\n<div class="signoff"><div>Prepared by</div><div>Checked by</div><div>Date</div></div>\n'
    body += "\n".join(_keep_heading(_section(a, t, b, c)) for a, t, b, c in later)
    body += "\n" + "\n".join(_keep_heading(_section(a, t, b)) for a, t, b in appendix)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{_e(title)}</title>\n<style>{_CSS}{_page_css(rid, name)}</style>\n</head>\n<body>\n"
        '<header class="title"><div class="kicker">Flight-test data report \u00b7 kinematic consistency check</div>'
        f"<h1>{_e(title)}</h1>"
        f'<div class="meta">{_e(source)} \u00b7 report <span class="rid">{_e(rid)}</span> \u00b7 generated {_e(stamp)} '
        f"by smoothid {_e(smoothid.__version__)} \u00b7 {figs.count} figures</div></header>\n<nav>{nav}</nav>\n"
        f"{body}\n</body>\n</html>\n"
    )


def write_report(result, path, **kwargs) -> Path:
    """Write :func:`render_report` to ``path`` (UTF-8, atomically) and return the path."""
    from smoothid.files import atomic_write_text

    return atomic_write_text(Path(path), render_report(result, **kwargs))

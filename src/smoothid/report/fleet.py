"""``fleet.html``: a fleet batch on one self-contained page.

From the fleet table (:func:`smoothid.batch.fleet.fleet_table`): a summary; the flights to look
at (failed, not converged, a value departing from the fleet, a channel found inconsistent),
with links to their reports; then for every parameter its value with 1-standard-error bars
against flight order (by start time where the log has one, else name), one colour per airframe
where the logs say which, the fleet's robust mean and the departing flights marked and listed;
last, every flight. Figures are inline SVG (the report's plotter, :mod:`smoothid.report.svg`), text from data is escaped, nothing is loaded from
elsewhere. Links to the flights' reports are relative, so the folder can be moved as a whole.
"""

from __future__ import annotations

import base64
from datetime import datetime, timezone
from urllib.parse import quote

import numpy as np
import pandas as pd

from smoothid.report import svg
from smoothid.report.html import _CSS, _e, _table, format_estimate, format_number

__all__ = ["render_fleet_report", "parameter_figure"]

_UNKNOWN = "airframe not in the log"
_MAX_TICK_LABELS = 40


def _link(flight: str, has_report: bool) -> str:
    if not has_report:
        return _e(flight)
    href = "/".join(quote(part) for part in flight.split("/")) + "/report.html"
    return f'<a href="{_e(href)}">{_e(flight)}</a>'


def _when(t) -> str:
    return "" if t is None or pd.isna(t) else pd.Timestamp(t).strftime("%Y-%m-%d %H:%M:%S UTC")


def _flights(table: pd.DataFrame) -> pd.DataFrame:
    """One row per flight, in flight order."""
    return table.drop_duplicates("flight").sort_values("order", kind="stable")


#: One colour per airframe (matplotlib's tab10, as hex), cycled.
_AIRFRAME_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
                    "#17becf", "#d62728"]
_DEPARTS = "#d62728"


def _bars(order: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical error bars as one path: ``(o, lo), (o, hi)``, then a break (NaN), per flight."""
    n = order.size
    x = np.column_stack([order, order, np.full(n, np.nan)]).ravel()
    y = np.column_stack([lo, hi, np.full(n, np.nan)]).ravel()
    return x, y


def parameter_figure(group: pd.DataFrame, parameter: str, departure: float = 3.0) -> svg.Figure:
    """Value with 1-s.e. bars against flight order, per airframe; fleet mean and departures.

    Drawn by the report's SVG plotter (:mod:`smoothid.report.svg`): every flight is a marker
    (faint when the identification did not converge), a departing flight has a red halo, the
    fleet's robust mean is a dashed line and its flight-to-flight spread two dotted ones.
    """
    g = group.sort_values("order")
    unit = next((u for u in g["display_unit"].dropna()), "")
    factor = 1.0
    ref = g[(g["stderr"] > 0) & g["display_stderr"].notna()]
    if len(ref):
        factor = float(ref["display_stderr"].iloc[0] / ref["stderr"].iloc[0])
    items, legend = [], []
    dep = g[g["departs"]]
    if len(dep):  # drawn first: a red disc behind the flight's own marker
        items.append(svg.Series(dep["order"].to_numpy(float), dep["display_value"].to_numpy(float), color=_DEPARTS,
                                markers=True, size=10.0, ready=True))
        legend.append(svg.Series([], [], color=_DEPARTS, markers=True, size=8.0,
                                 label=f"departs > {departure:g} combined s.e."))
    mu = g["fleet_mean"].dropna()
    if len(mu):
        m = float(mu.iloc[0]) * factor
        tau = float(g["fleet_spread"].dropna().iloc[0]) * factor
        items.append(svg.HLine(m, color=svg.COLORS["black"], dash="5 3", width=1.0))
        legend.append(svg.Series([], [], color=svg.COLORS["black"], dash="5 3", label="fleet robust mean"))
        if tau > 0:
            items += [svg.HLine(m - tau, dash="1 2"), svg.HLine(m + tau, dash="1 2")]
            legend.append(svg.Series([], [], color=svg.COLORS["grey"], dash="1 2", label="\u00b1 flight-to-flight spread"))
    airframes = g["airframe"].fillna(_UNKNOWN)
    for i, (af, sub) in enumerate(g.groupby(airframes, sort=True)):
        color = _AIRFRAME_COLORS[i % len(_AIRFRAME_COLORS)]
        for converged, part in ((True, sub[sub["status"] == "ok"]), (False, sub[sub["status"] != "ok"])):
            part = part[part["display_value"].notna()]
            if not len(part):
                continue
            o = part["order"].to_numpy(float)
            v = part["display_value"].to_numpy(float)
            e = part["display_stderr"].to_numpy(float)
            opacity = 1.0 if converged else 0.4
            bx, by = _bars(o, v - e, v + e)
            items.append(svg.Series(bx, by, color=color, width=1.0, opacity=opacity, ready=True))
            items.append(svg.Series(o, v, color=color, markers=True, size=5.0, opacity=opacity, ready=True))
            legend.append(svg.Series([], [], color=color, markers=True, size=5.0, opacity=opacity,
                                     label=str(af) if converged else f"{af}: not converged"))
    n = int(group["order"].max()) if len(group) else 1
    panel = svg.Panel(items=items, ylabel=f"{parameter} [{unit}]" if unit else parameter, xlim=(0.5, n + 0.5),
                      integer_x=True)
    return svg.Figure(f"fleet:{parameter}", [[panel]], title=f"{parameter} across flights",
                      caption="Value \u00b1 1 standard error against flight order (the numbers of the table of "
                              "all flights: by start time where the log has one, else by name).",
                      legend=legend, xlabel="flight (order)", row_height=220.0)


def _svg_img(fig: svg.Figure, alt: str) -> str:
    data = base64.b64encode(svg.render(fig).encode("utf-8")).decode("ascii")
    return (f'<figure><img alt="{_e(alt)}" src="data:image/svg+xml;base64,{data}">'
            f'<figcaption class="note">{_e(fig.caption)}</figcaption></figure>')


def _attention(table: pd.DataFrame, reports: set[str]) -> str:
    rows = []
    for _, f in _flights(table).iterrows():
        mine = table[table["flight"] == f["flight"]]
        why = []
        if f["status"] == "error":
            why.append(f"failed: {f['error']}")
        elif f["status"] == "not-converged":
            why.append("the identification did not converge")
        for _, r in mine[mine["departs"]].iterrows():
            why.append(f"{r['parameter']} departs from the fleet mean by {r['deviation']:+.1f} combined s.e.")
        inc = f["inconsistent_channels"]
        if isinstance(inc, str) and inc:
            why.append(f"inconsistent: {inc}")
        if why:
            rows.append([_link(f["flight"], f["flight"] in reports), _e(f["airframe"] if pd.notna(f["airframe"]) else ""),
                         _e(_when(f["start_time"])), _e(f["status"]), "<br>".join(_e(w) for w in why)])
    if not rows:
        return '<p class="ok">Every flight converged, none failed, no value departs from the fleet.</p>'
    return _table(["flight", "airframe", "start", "status", "why"], rows, left=5, raw=True)


def _parameter_section(parameter: str, group: pd.DataFrame, departure: float) -> str:
    parts = []
    try:
        parts.append(_svg_img(parameter_figure(group, parameter, departure), f"{parameter} across flights"))
    except (ValueError, KeyError, IndexError) as exc:
        parts.append(f'<p class="note">figure not available: {_e(exc)}</p>')
    mu = group["fleet_mean"].dropna()
    ref = group[(group["stderr"] > 0) & group["display_stderr"].notna()]
    factor = float(ref["display_stderr"].iloc[0] / ref["stderr"].iloc[0]) if len(ref) else 1.0
    unit = next((u for u in group["display_unit"].dropna()), "")
    if len(mu):
        m, s = format_estimate(float(mu.iloc[0]) * factor, float(group["fleet_mean_stderr"].dropna().iloc[0]) * factor)
        tau = format_number(float(group["fleet_spread"].dropna().iloc[0]) * factor, 2)
        parts.append(f'<p>Fleet robust mean {m} &plusmn; {s} {_e(unit)}; flight-to-flight spread '
                     f'&tau; = {tau} {_e(unit)}.</p>')
    else:
        parts.append('<p class="note">Too few converged flights for a fleet mean.</p>')
    dep = group[group["departs"]].sort_values("order")
    if len(dep):
        items = ", ".join(f"{_e(r['flight'])} ({r['deviation']:+.1f})" for _, r in dep.iterrows())
        parts.append(f'<p class="bad">Departing by more than {departure:g} combined standard errors: {items}</p>')
    return "\n".join(parts)


def render_fleet_report(table: pd.DataFrame, *, reports: set[str] | None = None, title: str = "smoothid fleet",
                        summary: dict | None = None, departure: float = 3.0) -> str:
    """The page of a fleet table. ``reports``: flights whose ``report.html`` exists (linked);
    ``summary``: extra lines for the summary (name -> text), e.g. what this run did;
    ``departure``: the threshold the table's ``departs`` column was computed with."""
    reports = set(reports or ())
    flights = _flights(table)
    counts = flights["status"].value_counts()
    lines = [f"{len(flights)} flights: {int(counts.get('ok', 0))} converged, "
             f"{int(counts.get('not-converged', 0))} not converged, {int(counts.get('error', 0))} failed."]
    n_dep = int(table.loc[table["departs"], "flight"].nunique())
    lines.append(f"{n_dep} flights with a value departing from the fleet's robust mean by more than "
                 f"{departure:g} combined standard errors (see <a href=\"#method\">how</a>).")
    for k, v in (summary or {}).items():
        lines.append(f"{_e(k)}: {_e(v)}")
    sections = [("summary", "Summary", "<ul>" + "".join(f"<li>{line}</li>" for line in lines) + "</ul>"),
                ("attention", "Failed and inconsistent flights", _attention(table, reports))]
    params = [p for p in table["parameter"].dropna().unique()]
    for p in params:
        sections.append((f"p-{p}", f"{p} across flights", _parameter_section(p, table[table["parameter"] == p],
                                                                                 departure)))
    all_rows = [[str(int(f["order"])), _link(f["flight"], f["flight"] in reports),
                 _e(f["airframe"] if pd.notna(f["airframe"]) else ""), _e(_when(f["start_time"])), _e(f["status"]),
                 _e(f["source"])] for _, f in flights.iterrows()]
    sections.append(("flights", "All flights", _table(["#", "flight", "airframe", "start", "status", "input"],
                                                      all_rows, left=6, raw=True)))
    sections.append(("method", "How departures are found", _method(departure)))
    toc = " | ".join(f'<a href="#{_e(a)}">{_e(t)}</a>' for a, t, _ in sections if not a.startswith("p-"))
    toc += " | parameters: " + ", ".join(f'<a href="#{_e("p-" + p)}">{_e(p)}</a>' for p in params)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join(f'<section id="{_e(a)}">\n<h2>{_e(t)}</h2>\n{b}\n</section>' for a, t, b in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{_e(title)}</h1>\n<p class=\"note\">Generated {_e(stamp)} by smoothid. {toc}</p>\n"
        f"{body}\n</body>\n</html>\n"
    )


def _method(departure: float) -> str:
    return (
        "<p>For each parameter, the reference is a robust random-effects mean of the converged flights: "
        "flight <i>i</i> reports <i>x<sub>i</sub></i> with standard error <i>s<sub>i</sub></i>, and "
        "<i>x<sub>i</sub> = &mu; + b<sub>i</sub> + e<sub>i</sub></i>, where <i>e<sub>i</sub></i> is the flight's "
        "estimation error (<i>s<sub>i</sub></i>) and <i>b<sub>i</sub></i> the flight-to-flight spread "
        "<i>&tau;</i> a healthy sensor still shows (turn-on repeatability, temperature). <i>&tau;</i> is the "
        "smallest spread at which the standardised residuals have a robust scale (1.4826 times their median "
        "absolute value) of 1, so 0 when the flights scatter no more than their standard errors say; "
        "<i>&mu;</i> is a Huber M-estimate weighted by 1/(<i>s<sub>i</sub></i><sup>2</sup> + <i>&tau;</i><sup>2</sup>), "
        "with standard error <i>s<sub>&mu;</sub></i>. A flight departs when |<i>x<sub>i</sub></i> &minus; <i>&mu;</i>| "
        f"&gt; {departure:g}&nbsp;&radic;(<i>s<sub>i</sub></i><sup>2</sup> + <i>&tau;</i><sup>2</sup> + "
        "<i>s<sub>&mu;</sub></i><sup>2</sup>). Error bars are &plusmn;1 standard error. With many flights and "
        "parameters, a few departures at 3 standard errors are expected by chance (0.27 % of values under "
        "the model).</p>"
    )

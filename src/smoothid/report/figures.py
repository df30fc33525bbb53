"""Figures of a consistency check (the paper's Figs. 2 to 6 and the flight path), described once.

Each builder returns a :class:`smoothid.report.svg.Figure` (panels of series, in display
units: deg, deg/s, g, m, m/s from the catalogue, :mod:`smoothid.channels`). The report draws
it as SVG (:func:`figure_svg`, :mod:`smoothid.report.svg`: fast, vector, decimated per pixel
column); :func:`figure_png` draws the same description with matplotlib for use elsewhere.

Angles are shown on their natural range: attitudes (the yaw ``psi`` included, as PX4 and
ArduPilot log it), air-data and elevation angles on (-180, 180] deg, the line broken only
where it crosses +-180; compass directions (GNSS course, radar bearings) on [0, 360) deg, or
on (-180, 180] when the flight crosses north, and wrapped (the line broken at the wrap) only
when they span more than a turn. Differences of angles are wrapped to (-180, 180] deg, as the
identification wraps angle residuals. A channel sampled slower than the grid (GNSS on the IMU
grid of an autopilot log) is drawn as markers.

Figure names understood by :func:`figure_svg` and :func:`figure_png` (see
:func:`available_figures`):

* ``"flight_path"``: ground track coloured by time, and height against time;
* ``"air_data"``: airspeed, angle of attack and sideslip reconstructed from the kinematics;
* ``"inputs"``: measured rates and specific forces against the corrected, smoothed ones;
* ``"wind"``: the estimated wind, when the result has one;
* ``"initial:<group>"``: measured vs integrated with nominal parameters (Figs. 2, 3);
* ``"after:<group>"``: measured vs model outputs after identification, residuals (Figs. 4-6);
* ``"residuals:<group>"``: output residuals after identification;
* ``"convergence"``: cost against iteration, every pass marked and named;
* ``"onboard_biases"``: the onboard estimator's biases against the identified ones;
* ``"overview"``: attitudes and each radar side by side (Figs. 4, 5).

``<group>`` is a key of :data:`smoothid.channels.FIGURE_GROUPS` present in the result
(``attitudes``, ``radar:<site>``, ``position``, ``velocity``, ``track``, ``air_angles``).

**Time axis.** Time histories are drawn in seconds since the take-off when the log's flight
detection gives the record one (:attr:`smoothid.io.record.FlightRecord.takeoff_time`), else
since the segment's first sample; the axis label says which (:func:`time_axis`). The log's
flight modes are shaded behind every time history and its arming and land-detector changes
marked as dashed lines (:func:`timeline`), named in the first row of each figure.

**Air data.** The air-data figure is drawn only when the record measures air data (an
airspeed, an angle of attack or sideslip, pressures): a multirotor without an airspeed
sensor has none, and its ground speed is no airspeed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from smoothid import channels as catalogue
from smoothid.aircraft.kinematic import STATE_NAMES
from smoothid.report import svg
from smoothid.report.svg import COLORS, Band, ColorPath, Figure, HLine, Panel, Points, Series, VLine

__all__ = [
    "DPI",
    "PATH_FIGURES",
    "available_figures",
    "channel_groups",
    "display_factor",
    "figure_svg",
    "figure_png",
    "make_figure",
    "flight_path_figure",
    "air_data_figure",
    "inputs_figure",
    "wind_figure",
    "initial_check_figure",
    "after_identification_figure",
    "residuals_figure",
    "convergence_figure",
    "pass_summary",
    "onboard_bias_figure",
    "overview_figure",
    "save_overview_png",
    "is_heading",
    "natural_angle",
    "time_axis",
    "timeline",
    "unwrap_nan",
    "wrap_deg",
]

DPI = 100
#: Flight-path figures, in report order.
PATH_FIGURES = ("flight_path", "air_data", "inputs", "wind")

_DEG = 180.0 / math.pi


# ------------------------------------------------------------------------------------------
# Helpers


def display_factor(channel: str) -> tuple[str, float]:
    """(display unit, factor from SI) of an output or input channel."""
    ch = catalogue.channel(channel)
    return ch.display_unit, ch.display_factor


def is_heading(channel: str) -> bool:
    """True for channels that wrap around a full turn: ``psi``, radar bearings, course."""
    try:
        return catalogue.channel(channel).heading
    except ValueError:
        return False


def _is_angle(channel: str) -> bool:
    try:
        return catalogue.channel(channel).angle
    except ValueError:
        return False


def wrap_deg(a):
    """Angles in deg wrapped to (-180, 180]."""
    a = np.asarray(a, dtype=float)
    return 180.0 - np.mod(180.0 - a, 360.0)


def unwrap_nan(values_rad: np.ndarray) -> np.ndarray:
    """``np.unwrap`` over the finite samples only; NaN samples stay NaN."""
    v = np.array(values_rad, dtype=float)
    ok = np.isfinite(v)
    if ok.any():
        v[ok] = np.unwrap(v[ok])
    return v


def _align_turns(reference: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Shift an unwrapped heading by whole turns so that it starts next to ``reference``."""
    both = np.isfinite(reference) & np.isfinite(other)
    if not both.any():
        return other
    k = np.round((reference[both][0] - other[both][0]) / (2.0 * math.pi))
    return other + 2.0 * math.pi * k


def _break_wraps(values_deg: np.ndarray) -> np.ndarray:
    """A break (``inf``, see :func:`smoothid.report.svg.envelope`) in place of each sample that
    jumps by more than half a turn from the previous one, so that no line crosses the plot at a
    wrap (that one sample is not drawn)."""
    v = np.array(values_deg, dtype=float)
    idx = np.flatnonzero(np.isfinite(v))
    if idx.size > 1:
        v[idx[1:][np.abs(np.diff(v[idx])) > 180.0]] = np.inf
    return v


def _euler(channel: str) -> bool:
    """An attitude angle (roll, pitch, yaw): shown on (-180, 180] as the autopilots log it."""
    try:
        return catalogue.channel(channel).family == "attitude"
    except ValueError:
        return False


def natural_angle(channel: str, *series_rad) -> list[np.ndarray]:
    """Series of one angle channel in deg, on one common natural branch (module docstring).

    Non-angles are only converted to display units."""
    unit, f = display_factor(channel)
    arrays = [np.asarray(s, dtype=float) for s in series_rad]
    if not _is_angle(channel):
        return [a * f for a in arrays]
    if not is_heading(channel) or _euler(channel):
        return [_break_wraps(wrap_deg(a * f)) for a in arrays]
    ref = unwrap_nan(arrays[0])
    un = [ref] + [_align_turns(ref, unwrap_nan(a)) for a in arrays[1:]]
    un = [a * f for a in un]
    finite = np.concatenate([a[np.isfinite(a)] for a in un]) if un else np.array([])
    if finite.size == 0:
        return un
    lo, hi = float(finite.min()), float(finite.max())
    if hi - lo < 360.0:
        k = -math.floor(lo / 360.0)
        if hi + 360.0 * k < 360.0:  # fits [0, 360)
            return [a + 360.0 * k for a in un]
        k = math.ceil((-180.0 - lo) / 360.0)
        if lo + 360.0 * k > -180.0 and hi + 360.0 * k <= 180.0:  # crosses north: (-180, 180]
            return [a + 360.0 * k for a in un]
    return [_break_wraps(np.mod(a, 360.0)) for a in un]


def comparable(channel: str, measured: np.ndarray, model: np.ndarray):
    """Measured and model series in display units on one natural branch, and their difference
    ``measured - model`` (wrapped for angles)."""
    unit, f = display_factor(channel)
    meas, mod = natural_angle(channel, measured, model)
    diff = (np.asarray(measured, dtype=float) - np.asarray(model, dtype=float)) * f
    if _is_angle(channel):
        diff = wrap_deg(diff)
    return meas, mod, diff, unit


def _label(channel: str, unit: str) -> str:
    """Axis label: the channel's name (a radar channel's suffix: the panel title names the
    site) and its unit."""
    rs = catalogue.radar_site(channel)
    return f"{rs[1] if rs else channel} [{unit}]"


def _measured_series(t, values, label="measured", color=COLORS["measured"], sparse=None) -> Series:
    sparse = svg.is_sparse(values) if sparse is None else sparse
    if sparse:
        return Series(t, values, color=color, markers=True, size=3.2, label=label)
    return Series(t, values, color=color, width=0.9, label=label)


# ------------------------------------------------------------------------------------------
# Time axis and the log's events

#: Shades of the flight-mode bands, one per mode name in the order the log first uses them.
MODE_SHADES = ("#e9f0f9", "#f8f0e0", "#e8f4e6", "#f5e8f1", "#efefef", "#e4f3f5", "#f9f5de", "#f0eaf8")


def time_axis(result) -> tuple[float, str]:
    """``(origin, label)`` of the time axis of a segment's figures: its record's take-off when
    the log's flight detection gives one (seconds since take-off), else its first sample."""
    rec = result.problem.record
    if getattr(rec, "takeoff_time", None) is not None:
        return float(rec.takeoff_time), "time since take-off [s]"
    t = np.asarray(rec.time, dtype=float)
    return (float(t[0]) if t.size else 0.0), "time since the segment start [s]"


def _rel(result, t) -> np.ndarray:
    """Times (log s) on the figures' axis (:func:`time_axis`)."""
    return np.asarray(t, dtype=float) - time_axis(result)[0]


def timeline(result, labelled: bool = True) -> list:
    """The log's flight modes (:class:`~smoothid.report.svg.Band`) and its arming and
    land-detector changes (:class:`~smoothid.report.svg.VLine`) inside the segment, on the
    figures' time axis; the lines named when ``labelled``. A band carries its mode's name for
    the figure's legend (:func:`mode_legend`), not written in the panel, where it would cross
    the data. Empty for a record without events (tables)."""
    rec = result.problem.record
    ev = getattr(rec, "events", None)
    t = np.asarray(rec.time, dtype=float)
    if ev is None or not len(ev) or t.size < 2:
        return []
    t0 = time_axis(result)[0]
    lo, hi = float(t[0]), float(t[-1])
    items: list = []
    modes = ev[ev["kind"] == "mode"]
    shade = {name: MODE_SHADES[i % len(MODE_SHADES)] for i, name in enumerate(dict.fromkeys(modes["value"]))}
    starts = modes["time"].to_numpy(dtype=float)
    ends = np.append(starts[1:], np.inf)
    for a, b, name in zip(starts, ends, modes["value"]):
        a, b = max(a, lo), min(b, hi)
        if b > a:
            items.append(Band(a - t0, b - t0, color=shade[name], mode=str(name)))
    words = {"armed": "armed", "disarmed": "disarmed", "airborne": "take-off", "landed": "landed"}
    marks = ev[ev["kind"].isin(("arming", "landed"))]
    for when, value in zip(marks["time"].to_numpy(dtype=float), marks["value"]):
        if lo < when <= hi:  # the segment's first sample is its start, not an event to mark
            items.append(VLine(when - t0, color="#444", dash="4 3", width=0.9,
                               text=words.get(str(value), str(value)) if labelled else None))
    return items


def mode_legend(fig: Figure) -> list[Series]:
    """A swatch per flight mode shaded in ``fig``, in the order the log first uses them."""
    names = {}
    for p in fig.panels:
        for it in p.items:
            if isinstance(it, Band) and it.mode:
                names.setdefault(it.mode, it.color)
    return [Series([], [], color=c, width=9.0, label=f"mode {n}") for n, c in names.items()]


def _with_timeline(result, rows: list[list]) -> list[list]:
    """Each panel of ``rows`` (time histories) over the log's timeline, named in the first row."""
    out = []
    for r, row in enumerate(rows):
        new = []
        for p in row:
            if p is not None:
                p.items = timeline(result, labelled=r == 0) + list(p.items)
            new.append(p)
        out.append(new)
    return out


# ------------------------------------------------------------------------------------------
# Channel groups


def channel_groups(channels) -> list[tuple[str, str, tuple[str, ...]]]:
    """Output channels present, grouped as in Figs. 2 to 6: ``(key, title, channels)``.

    Groups and their order come from the catalogue (:data:`smoothid.channels.FIGURE_GROUPS`):
    attitudes first (Figs. 2, 4), then one group per radar site (Figs. 3, 5, 6), then
    position, velocity, ground track and air-data angles; within a group the catalogue's
    order; empty groups are left out.
    """
    entries = [catalogue.channel(c) for c in channels]
    order = {name: i for i, name in enumerate(catalogue.CANONICAL)}
    groups = []
    for key, title in catalogue.FIGURE_GROUPS.items():
        if key == "radar":
            sites = list(dict.fromkeys(e.site for e in entries if e.site is not None))
            for site in sites:
                chans = tuple(f"{site}_{s}" for s in catalogue.RADAR_SUFFIXES if f"{site}_{s}" in channels)
                groups.append((f"radar:{site}", f"{title} {site}", chans))
            continue
        members = sorted((e.name for e in entries if e.group == key and e.site is None), key=order.__getitem__)
        if members:
            groups.append((key, title, tuple(members)))
    return groups


def _group(result, key: str, channels) -> tuple[str, tuple[str, ...]]:
    for k, title, chans in channel_groups(channels):
        if k == key:
            return title, chans
    raise KeyError(f"no channel group {key!r} in this result")


def _measured(result, channel: str) -> np.ndarray:
    return result.problem.record.channels[channel].to_numpy(dtype=float)


def _integrated_channels(result) -> list[str]:
    ic = result.initial_check
    if ic is None:
        return []
    return [c for c in result.problem.outputs
            if f"integrated.{c}" in ic.columns and c in result.problem.record.channels.columns]


# ------------------------------------------------------------------------------------------
# Figures of Sec. IV


def _comparison(result, name, time, rows, title, caption, other_label, other_color, other_dash, diff_label,
                sigmas=None, row_height=92.0) -> Figure:
    """Rows of (measured and other overlaid | measured - other) for each channel, on the time
    axis of :func:`time_axis` (``time`` in log s) over the log's timeline."""
    time = _rel(result, time)
    grid = []
    for i, (channel, meas, other) in enumerate(rows):
        m, y, d, unit = comparable(channel, meas, other)
        sparse = svg.is_sparse(meas)
        left = Panel([_measured_series(time, m, sparse=sparse),
                      Series(time, y, color=other_color, width=1.1, dash=other_dash, label=other_label)],
                     ylabel=_label(channel, unit), title=catalogue.channel(channel).label)
        right_items = [HLine(0.0, color="#999", dash=None, width=0.6),
                       Series(time, d, color=COLORS["residual"], width=0.8, markers=sparse, size=2.6)]
        sigma = (sigmas or {}).get(channel)
        if sigma:
            f = display_factor(channel)[1]
            right_items += [HLine(-sigma * f, color="#222", dash="2 2", width=1.0),
                            HLine(sigma * f, color="#222", dash="2 2", width=1.0)]
        right = Panel(right_items, ylabel=_label(channel, unit), title=diff_label if i == 0 else "")
        grid.append([left, right])
    legend = [Series([], [], color=COLORS["measured"], label="measured"),
              Series([], [], color=other_color, dash=other_dash, width=1.1, label=other_label),
              Series([], [], color=COLORS["residual"], label=diff_label)]
    if sigmas:
        legend.append(Series([], [], color="#222", dash="2 2", label="\u00b1 assumed noise \u03c3"))
    return Figure(name, _with_timeline(result, grid), title=title, caption=caption, legend=legend,
                  row_height=row_height, xlabel=time_axis(result)[1])


def initial_check_figure(result, group: str) -> Figure:
    """Figs. 2 and 3: measured outputs against the record integrated with nominal parameters."""
    title, chans = _group(result, group, _integrated_channels(result))
    ic = result.initial_check
    rows = [(c, _measured(result, c), ic[f"integrated.{c}"].to_numpy(dtype=float)) for c in chans]
    return _comparison(
        result, f"initial:{group}", ic["time"].to_numpy(), rows, f"Initial consistency check: {title}",
        "Measured outputs (left) against Eqs. (16) to (18) integrated from the measured rates and specific "
        "forces with nominal parameters (no bias, unit scale factors), from the initial-state guess; right: "
        "measured \u2212 integrated. A drift here is what the identification must explain.",
        "integrated", COLORS["integrated"], "5 3", "measured \u2212 integrated")


def after_identification_figure(result, group: str) -> Figure:
    """Figs. 4 to 6: measured outputs against model outputs ``E h + b`` after identification."""
    outputs = list(result.problem.outputs)
    title, chans = _group(result, group, outputs)
    e = result.engine
    rows = [(c, _measured(result, c), e.outputs[:, outputs.index(c)]) for c in chans]
    return _comparison(
        result, f"after:{group}", e.time, rows, f"After identification: {title}",
        "Measured outputs (left) against the model outputs with the identified output errors (E h + b, "
        "measured space); right: residual, measured \u2212 model (wrapped for angles), with \u00b1 the noise "
        "standard deviation assumed in the last identification.",
        "model", COLORS["model"], "5 3", "residual", sigmas=result.problem.noise)


def residuals_figure(result, group: str) -> Figure:
    """Output residuals ``z - (E h + b)`` after identification, with the assumed noise level."""
    outputs = list(result.problem.outputs)
    title, chans = _group(result, group, outputs)
    e = result.engine
    rows = []
    time = _rel(result, e.time)
    for c in chans:
        unit, f = display_factor(c)
        r = e.residuals[:, outputs.index(c)] * f
        sigma = result.problem.noise.get(c)
        items = [HLine(0.0, color="#999", dash=None, width=0.6),
                 Series(time, r, color=COLORS["residual"], width=0.8, markers=svg.is_sparse(r), size=2.6)]
        if sigma:
            items += [HLine(-sigma * f, color="#222", dash="2 2", width=1.0),
                      HLine(sigma * f, color="#222", dash="2 2", width=1.0)]
        rows.append([Panel(items, ylabel=_label(c, unit), title=catalogue.channel(c).label)])
    return Figure(f"residuals:{group}", _with_timeline(result, rows), title=f"Residuals after identification: {title}",
                  caption="Residual, measured \u2212 model, with \u00b1 the assumed noise standard deviation (dotted).",
                  row_height=70.0, xlabel=time_axis(result)[1])


def pass_spans(engine) -> list[tuple[int, int, str]]:
    """``(first, end, label)`` of each identification pass in ``engine.cost_history`` (the
    first is ``"identification"``; the others are labelled by what they were)."""
    cost = engine.cost_history
    starts = [int(s) for s in engine.history_starts]
    labels = list(engine.history_labels) + ["continued"] * (len(starts) - len(engine.history_labels))
    keep = [(s, lab) for s, lab in zip(starts, labels) if 0 < s < len(cost)]
    bounds = [0] + [s for s, _ in keep] + [len(cost)]
    names = ["identification"] + [lab for _, lab in keep]
    return [(a, b, lab) for a, b, lab in zip(bounds[:-1], bounds[1:], names)]


#: The colour of each kind of pass in the convergence figure (its legend has one entry per
#: kind); a kind not listed takes the grey.
PASS_COLORS = {
    "identification": COLORS["measured"],
    "delay re-centring": COLORS["corrected"],
    "noise estimation": COLORS["integrated"],
    "datum re-centring": COLORS["residual"],
    "noise relaxation": COLORS["integrated"],
    "marginal likelihood": COLORS["residual"],
    "bound": COLORS["model"],
    "bound release": COLORS["model"],
}
#: A pass's number is written at its dashed line only this far (a fraction of the iterations
#: drawn) from the last number written, so that no two numbers overlap; every pass is named
#: in the caption.
PASS_NUMBER_SPACING = 0.06


def pass_kind(label: str) -> str:
    """The kind of a pass labelled ``label`` (``"marginal likelihood (bound)"``: a round of
    the marginal likelihood inside a bound pass is a marginal-likelihood round)."""
    return label.split(" (", 1)[0]


def pass_summary(engine) -> list[dict]:
    """One entry per identification pass of ``engine`` (:func:`pass_spans`): ``number``,
    ``label``, ``first`` and ``last`` entry of the cost history, ``iterations`` (parameter
    updates: the first entry is the pass's start), ``start_cost`` and ``final_cost``."""
    cost = [float(c) for c in engine.cost_history]
    return [dict(number=k + 1, label=lab, first=a, last=b - 1, iterations=b - a - 1, start_cost=cost[a],
                 final_cost=cost[b - 1]) for k, (a, b, lab) in enumerate(pass_spans(engine))]


def convergence_figure(result) -> Figure:
    """Cost J (Eq. 3) against iteration on a log scale, each identification pass coloured by
    its kind (one legend entry per kind) and marked by a dashed line with its number where
    there is room for it (every pass named in the caption)."""
    e = result.engine
    cost = np.asarray(e.cost_history, dtype=float)
    it = np.arange(cost.size, dtype=float)
    spans = pass_spans(e)
    left, right, kinds = [], [], {}
    last_number = -np.inf
    for k, (a, b, lab) in enumerate(spans):
        kind = pass_kind(lab)
        color = kinds.setdefault(kind, PASS_COLORS.get(kind, COLORS["grey"]))
        left.append(Series(it[a:b], cost[a:b], color=color, width=1.2))
        left.append(Series(it[a:b], cost[a:b], color=color, markers=True, size=5.0))
        excess = cost[a:b] - cost[b - 1]
        keep = excess > 0
        if keep.any():
            right.append(Series(it[a:b][keep], excess[keep], color=color, width=1.2))
            right.append(Series(it[a:b][keep], excess[keep], color=color, markers=True, size=5.0))
        if k > 0:
            room = a - last_number >= max(1.0, PASS_NUMBER_SPACING * cost.size)
            left.append(VLine(a - 0.5, color=COLORS["grey"], text=str(k + 1) if room else None))
            right.append(VLine(a - 0.5, color=COLORS["grey"]))
            last_number = a if room else last_number
    caption = ("Cost J of Eq. (3) after each parameter update, the start first (left), and J \u2212 J_final of "
               "its pass (right), both on log scales, coloured by the kind of pass.")
    if len(spans) > 1:
        named = "; ".join(f"{p['number']}: {p['label']} ({p['iterations']} iteration"
                          f"{'' if p['iterations'] == 1 else 's'})" for p in pass_summary(e))
        caption += (f" Dashed lines mark the passes that continue the identification, warm-started, numbered where "
                    f"there is room ({named}); J changes at a noise estimation because its weights changed, and the "
                    "iteration count continues.")
    return Figure(
        "convergence",
        [[Panel(left, ylabel="cost J", yscale="log", integer_x=True, xlabel="iteration"),
          Panel(right, ylabel="J \u2212 J_final", yscale="log", integer_x=True, xlabel="iteration")]],
        title="Convergence of the identification", caption=caption, sharex=False, row_height=170.0,
        legend=[Series([], [], color=color, label=kind) for kind, color in kinds.items()],
    )


def onboard_bias_figure(result) -> Figure | None:
    """Time history of the onboard estimator's biases, identified biases as dashed lines."""
    ob = result.problem.record.onboard_biases
    if ob is None or "time" not in ob.columns:
        return None
    cols = [c for c in ob.columns if c.endswith(".bias") and c != "time"]
    if not cols:
        return None
    names = list(result.engine.names)
    t = _rel(result, ob["time"].to_numpy(dtype=float))
    rows = []
    for c in cols:
        channel = c[: -len(".bias")]
        unit, f = display_factor(channel)
        items = [Series(t, ob[c].to_numpy(dtype=float) * f, color=COLORS["measured"], width=1.0)]
        if c in names:
            items.append(HLine(float(result.engine.estimates[names.index(c)]) * f, color=COLORS["model"], dash="5 3",
                               width=1.2))
        rows.append([Panel(items, ylabel=_label(c, unit), title=catalogue.channel(channel).label)])
    return Figure("onboard_biases", _with_timeline(result, rows), title="Onboard bias estimates", xlabel=time_axis(result)[1],
                  caption="The autopilot estimator's own bias estimates (solid) against the biases identified by this "
                          "check (dashed). The estimator may use another sign convention.",
                  legend=[Series([], [], color=COLORS["measured"], label="onboard"),
                          Series([], [], color=COLORS["model"], dash="5 3", label="identified")],
                  row_height=62.0)


def overview_figure(result) -> Figure:
    """Figs. 4 and 5 side by side: attitudes and each radar, measured vs model after identification.

    Falls back to the other output groups when there are no attitudes or radars."""
    outputs = list(result.problem.outputs)
    groups = [g for g in channel_groups(outputs) if g[0] == "attitudes" or g[0].startswith("radar:")]
    groups = groups or channel_groups(outputs)[:2]
    nrows = max(len(g[2]) for g in groups)
    e = result.engine
    time = _rel(result, e.time)
    grid = [[None] * len(groups) for _ in range(nrows)]
    for col, (_, title, chans) in enumerate(groups):
        for row, c in enumerate(chans):
            m, y, _, unit = comparable(c, _measured(result, c), e.outputs[:, outputs.index(c)])
            grid[row][col] = Panel([_measured_series(time, m),
                                    Series(time, y, color=COLORS["model"], dash="5 3", width=1.1, label="model")],
                                   ylabel=_label(c, unit), title=title if row == 0 else "")
    return Figure("overview", _with_timeline(result, grid), title="After identification: measured and model outputs",
                  xlabel=time_axis(result)[1],
                  legend=[Series([], [], color=COLORS["measured"], label="measured"),
                          Series([], [], color=COLORS["model"], dash="5 3", label="model")], row_height=110.0)


# ------------------------------------------------------------------------------------------
# Flight path (reconstruction)


def _smoothed(result, column: str) -> np.ndarray | None:
    sm = result.smoothed
    if sm is None or column not in sm.columns:
        return None
    return sm[column].to_numpy(dtype=float)


def flight_path_figure(result) -> Figure | None:
    """Ground track (north against east, equal scales) and height against time, the
    reconstructed path coloured by time, with the measured positions."""
    t = _smoothed(result, "time")
    x, y, h = (_smoothed(result, s) for s in STATE_NAMES[3:6])  # the smoothed position states
    if t is None or x is None or y is None or h is None:
        return None
    t = _rel(result, t)
    t0, t1 = float(t[0]), float(t[-1])
    track = [ColorPath(y, x, t, t0, t1)]
    height = [ColorPath(t, h, t, t0, t1)]
    legend = [Series([], [], color=svg.colormap(0.5)[0], width=1.6, label="reconstructed (colour: time)")]
    rec = result.problem.record.channels
    # The channels that measure the position itself, and those that measure the height against
    # a datum (barometric height, height above ground), from the catalogue.
    direct = {c.gives[1]: c for c in reversed(catalogue.giving("position")) if not c.datum}
    north, east, up = (direct.get(i) for i in range(3))
    if north and east and north.name in rec.columns and east.name in rec.columns:
        track.insert(0, Series(rec[east.name].to_numpy(float), rec[north.name].to_numpy(float), color="#bbbbbb",
                               markers=True, size=3.0))
        legend.append(Series([], [], color="#bbbbbb", markers=True,
                             label=f"{catalogue.FAMILIES[north.family]} position"))
    if up and up.name in rec.columns:
        height.insert(0, Series(t, rec[up.name].to_numpy(float), color="#bbbbbb", markers=True, size=3.0))
        if not (north and north.name in rec.columns):
            legend.append(Series([], [], color="#bbbbbb", markers=True,
                                 label=f"{catalogue.FAMILIES[up.family]} height"))
    for c in catalogue.giving("position"):
        if not (c.datum and c.gives[1] == 2):
            continue
        corr = _smoothed(result, f"corrected.{c.name}")
        if corr is not None and np.isfinite(corr).any():
            height.insert(0, _measured_series(t, corr, color=COLORS["light"]))
            legend.append(Series([], [], color=COLORS["light"],
                                 label=f"{c.description[0].lower()}{c.description[1:]}, datum removed"))
    sites = getattr(result.problem.config, "radars", {}) or {}
    if sites:
        track.append(Points([float(s.position[1]) for s in sites.values()],
                            [float(s.position[0]) for s in sites.values()], texts=list(sites), shape="triangle"))
        legend.append(Points([], [], shape="triangle", label="radar site"))
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if ok.size:
        track.append(Points([float(y[ok[0]])], [float(x[ok[0]])], texts=["start"], shape="circle",
                            color=svg.colormap(0.0)[0]))
        track.append(Points([float(y[ok[-1]])], [float(x[ok[-1]])], texts=["end"], shape="square",
                            color=svg.colormap(1.0)[0]))
    return Figure(
        "flight_path",
        [[Panel(track, ylabel="north x [m]", xlabel="east y [m]", equal=True, title="Ground track"),
          Panel(timeline(result) + height, ylabel="height h [m]", xlabel=time_axis(result)[1], title="Height", time_strip=(t0, t1))]],
        title="Reconstructed flight path",
        caption="The smoothed trajectory of the kinematic model (Eqs. 16, 17), coloured by time (the strip along "
                "the time axis is the key): left, the ground track with north up and equal scales; right, the "
                "height above the local datum. Measurements are drawn with their identified errors removed.",
        legend=legend, sharex=False, row_height=300.0)


def has_air_data(result) -> bool:
    """True when the segment's record measures a channel of the catalogue's air-data family."""
    present = result.problem.record.channels.columns
    return any(c in present for c in catalogue.family("airdata"))


def air_data_figure(result) -> Figure | None:
    """The air-data family of the catalogue (airspeed, angle of attack, sideslip, and the
    other channels that see the air velocity where they are outputs) from the smoothed states,
    with the measured air data corrected for their identified errors where the record has
    them; None when the record measures no air data (the kinematics alone give the ground
    velocity, not the air's)."""
    if not has_air_data(result):
        return None
    t = _smoothed(result, "time")
    t = None if t is None else _rel(result, t)
    speed = _smoothed(result, catalogue.measuring("airspeed"))
    slow = (speed < catalogue.AIRDATA_MIN_SPEED) if speed is not None else None
    rows = []
    for c in catalogue.family("airdata"):
        v = _smoothed(result, c)
        v = _smoothed(result, f"model.{c}") if v is None else v
        if t is None or v is None:
            continue
        unit, _ = display_factor(c)
        if catalogue.channel(c).angle and slow is not None:
            v = np.where(slow, np.nan, v)  # the angles of the air velocity are undefined at rest
        (recon,) = natural_angle(c, v)
        items = []
        corr = _smoothed(result, f"corrected.{c}")
        if corr is not None and np.isfinite(corr).any():
            (m,) = natural_angle(c, corr)
            items.append(_measured_series(t, m, label="measured, corrected"))
        items.append(Series(t, recon, color=COLORS["model"], width=1.1, label="reconstructed"))
        rows.append([Panel(items, ylabel=_label(c, unit), title=catalogue.channel(c).label)])
    if not rows:
        return None
    measured = any(isinstance(it, Series) and it.label == "measured, corrected" for r in rows for it in r[0].items)
    legend = ([Series([], [], color=COLORS["measured"], label="measured, errors removed")] if measured else []) \
        + [Series([], [], color=COLORS["model"], width=1.1, label="reconstructed")]
    wind = "wind.north" in (result.smoothed.columns if result.smoothed is not None else ())
    return Figure("air_data", _with_timeline(result, rows), title="Air data reconstructed from the kinematics",
                  xlabel=time_axis(result)[1],
                  caption="Air data (airspeed, angle of attack, sideslip) computed from the smoothed attitude and velocity "
                          + ("with the estimated wind" if wind else "in still air (no wind is estimated)")
                          + f", at the air-data sensor; the angles are left out below {catalogue.AIRDATA_MIN_SPEED:g} m/s, "
                          "where they are undefined. Where the record measures them, the measurements with their "
                          "identified errors removed are drawn too.",
                  legend=legend, row_height=92.0)


def inputs_figure(result) -> Figure | None:
    """Measured rates and specific forces against the smoothed, corrected ones (the inputs the
    model was driven with), and measured - smoothed with the identified error."""
    t = _smoothed(result, "time")
    t = None if t is None else _rel(result, t)
    rec = result.problem.record.channels
    rows = []
    for c in catalogue.INPUTS:
        sm = _smoothed(result, f"model.{c}")
        corr = _smoothed(result, f"corrected.{c}")
        if t is None or sm is None or c not in rec.columns:
            continue
        unit, f = display_factor(c)
        meas = rec[c].to_numpy(dtype=float)
        left = Panel([Series(t, meas * f, color=COLORS["light"], width=0.9, label="measured"),
                      Series(t, sm * f, color=COLORS["model"], width=1.0, label="smoothed, corrected")],
                     ylabel=_label(c, unit), title=catalogue.channel(c).label)
        right = [HLine(0.0, color="#999", dash=None, width=0.6)]
        if corr is not None:
            right.append(Series(t, (meas - corr) * f, color=COLORS["black"], width=1.2, dash="5 3"))
        right.append(Series(t, (meas - sm) * f, color=COLORS["residual"], width=0.8))
        rows.append([left, Panel(right, ylabel=_label(c, unit), title="measured \u2212 smoothed" if not rows else "")])
    if not rows:
        return None
    return Figure("inputs", _with_timeline(result, rows), title="Inputs: measured and corrected rates and specific forces",
                  xlabel=time_axis(result)[1],
                  caption="Left: the measured rates and specific forces and the inputs of the smoothed trajectory "
                          "(identified errors removed, the process noise of Eq. 1 applied). Right: measured \u2212 "
                          "smoothed, the input noise the smoother attributes to the sensors, and (dashed) the "
                          "identified error, measured \u2212 corrected = b + (s \u2212 1) \u00b7 true.",
                  legend=[Series([], [], color=COLORS["light"], label="measured"),
                          Series([], [], color=COLORS["model"], label="smoothed, corrected"),
                          Series([], [], color=COLORS["residual"], label="measured \u2212 smoothed"),
                          Series([], [], color=COLORS["black"], dash="5 3", width=1.2, label="identified error")],
                  row_height=80.0)


def wind_figure(result) -> Figure | None:
    """The estimated wind (``wind.north``, ``wind.east``, ``wind.down`` columns of ``smoothed``)."""
    t = _smoothed(result, "time")
    t = None if t is None else _rel(result, t)
    rows = []
    for c, title in (("wind.north", "Wind from the south (north component)"),
                     ("wind.east", "Wind from the west (east component)"),
                     ("wind.down", "Wind, down component")):
        v = _smoothed(result, c)
        if t is None or v is None or not np.isfinite(v).any():
            continue
        rows.append([Panel([Series(t, v, color=COLORS["corrected"], width=1.1)], ylabel=f"{c} [m/s]", title=title)])
    if not rows:
        return None
    return Figure("wind", _with_timeline(result, rows), title="Estimated wind", xlabel=time_axis(result)[1],
                  caption="Components of the wind velocity estimated with the trajectory (velocity of the air mass "
                          "over ground, m/s).", row_height=80.0)


# ------------------------------------------------------------------------------------------
# Names and files


def _segment(result):
    """The segment a figure is drawn from: a :class:`~smoothid.check.SegmentResult`, or the
    one segment of a check of one record (``result.segments[i]`` for several)."""
    segments = getattr(result, "segments", None)
    if segments is None:
        return result
    if len(segments) != 1:
        raise ValueError(f"a check of {len(segments)} segments: draw a figure of one, result.segments[i]")
    return segments[0]


def available_figures(result) -> list[str]:
    """Names of the figures of this result, in report order (``residuals:`` and ``overview``
    last: the report does not show them)."""
    result = _segment(result)
    names = [n for n in PATH_FIGURES if _builders_path[n](result) is not None]
    names += [f"initial:{k}" for k, _, _ in channel_groups(_integrated_channels(result))]
    names += [f"after:{k}" for k, _, _ in channel_groups(result.problem.outputs)]
    if len(result.engine.cost_history):
        names.append("convergence")
    if onboard_bias_figure_available(result):
        names.append("onboard_biases")
    names += [f"residuals:{k}" for k, _, _ in channel_groups(result.problem.outputs)]
    if result.problem.outputs:
        names.append("overview")
    return names


def onboard_bias_figure_available(result) -> bool:
    """True when the record carries onboard bias estimates with a time column."""
    ob = result.problem.record.onboard_biases
    return ob is not None and "time" in ob.columns and any(c.endswith(".bias") for c in ob.columns)


_builders_path = {"flight_path": flight_path_figure, "air_data": air_data_figure, "inputs": inputs_figure,
                  "wind": wind_figure}


def make_figure(result, which: str) -> Figure | None:
    """The description of the figure called ``which`` (see the module docstring); None when
    the result has no data for it."""
    result = _segment(result)
    fig = _built(result, which)
    if fig is not None and (modes := mode_legend(fig)):
        fig.legend = list(fig.legend) + modes
    return fig


def _built(result, which: str) -> Figure | None:
    kind, _, group = which.partition(":")
    builders = {"initial": initial_check_figure, "after": after_identification_figure,
                "residuals": residuals_figure}
    if kind in builders and group:
        return builders[kind](result, group)
    if which in _builders_path:
        return _builders_path[which](result)
    if which == "overview":
        return overview_figure(result)
    if which == "convergence":
        return convergence_figure(result)
    if which == "onboard_biases":
        return onboard_bias_figure(result)
    raise KeyError(f"unknown figure {which!r}; known: {', '.join(available_figures(result))}")


def _made(result, which: str) -> Figure:
    fig = make_figure(result, which)
    if fig is None:
        raise ValueError(f"figure {which!r}: no data in this result")
    return fig


def figure_svg(result, which: str) -> str:
    """The SVG document of one figure of the report."""
    return svg.render(_made(result, which))


def figure_png(result, which: str, dpi: int = DPI) -> bytes:
    """PNG bytes of one figure, drawn with matplotlib, e.g. ``figure_png(res, "initial:attitudes")``.

    Raises KeyError for an unknown name or a group without channels, ValueError when the
    figure has no data (e.g. ``"onboard_biases"`` without onboard estimates).
    """
    from smoothid.report.mplrender import png

    return png(_made(result, which), dpi=dpi)


def save_overview_png(result, path, dpi: int = DPI) -> Path:
    """Write the after-identification attitude and radar comparison (Figs. 4, 5) as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(figure_png(result, "overview", dpi=dpi))
    return path

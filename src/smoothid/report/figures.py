"""Figures of a consistency check (the paper's Figs. 2 to 6) as PNG images.

Every figure is drawn with matplotlib's Agg backend on a private ``Figure`` (no pyplot state,
so report generation is thread-safe and never opens a window). Values are shown in display
units (deg, deg/s, g, m, m/s; the catalogue, :mod:`smoothid.channels`). Heading-like channels
(``psi`` and radar bearings) are unwrapped for plotting; differences of angles are always
wrapped to (-180, 180] deg, as the identification wraps angle residuals.

Figure names understood by :func:`figure_png` (see :func:`available_figures`):

* ``"overview"``: after identification, attitudes and each radar side by side (Figs. 4, 5).
* ``"initial:<group>"``: measured vs integrated with nominal parameters (Figs. 2, 3).
* ``"after:<group>"``: measured vs model outputs after identification (Figs. 4 to 6).
* ``"residuals:<group>"``: output residuals after identification.
* ``"convergence"``: cost against iteration.
* ``"onboard_biases"``: the onboard estimator's biases against the identified ones.

``<group>`` is ``attitudes``, ``radar:<site>``, ``position``, ``velocity`` or ``air_angles``.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from smoothid import channels as catalogue  # noqa: E402

__all__ = [
    "DPI",
    "MAX_PLOT_POINTS",
    "available_figures",
    "channel_groups",
    "display_factor",
    "figure_png",
    "fig_to_png",
    "initial_check_figure",
    "after_identification_figure",
    "residuals_figure",
    "convergence_figure",
    "onboard_bias_figure",
    "overview_figure",
    "save_overview_png",
    "is_heading",
    "unwrap_nan",
    "wrap_deg",
]

DPI = 100
#: Longer series are thinned by a constant stride before plotting (render time, not file size).
MAX_PLOT_POINTS = 6000

_MEASURED_STYLE = dict(color="tab:blue", lw=0.9, label="measured")
_MODEL_STYLE = dict(color="tab:red", lw=1.1, ls="--")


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


def _first_finite(v: np.ndarray) -> float:
    f = v[np.isfinite(v)]
    return float(f[0]) if f.size else float("nan")


def _align_turns(reference: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Shift an unwrapped heading by whole turns so that it starts next to ``reference``."""
    both = np.isfinite(reference) & np.isfinite(other)
    if not both.any():
        return other
    k = np.round((reference[both][0] - other[both][0]) / (2.0 * math.pi))
    return other + 2.0 * math.pi * k


def comparable(channel: str, measured: np.ndarray, model: np.ndarray):
    """Measured and model series in display units, ready to overlay, and their difference.

    Headings are unwrapped separately and the model is shifted by whole turns to start near
    the measurement; the difference ``measured - model`` is wrapped for every angle channel.
    """
    unit, f = display_factor(channel)
    meas = np.asarray(measured, dtype=float)
    mod = np.asarray(model, dtype=float)
    if is_heading(channel):
        meas = unwrap_nan(meas)
        mod = _align_turns(meas, unwrap_nan(mod))
    diff = (meas - mod) * f
    if _is_angle(channel):
        diff = wrap_deg(diff)
    return meas * f, mod * f, diff, unit


def _stride(n: int) -> int:
    return max(1, int(math.ceil(n / MAX_PLOT_POINTS)))


def fig_to_png(fig: Figure, dpi: int = DPI) -> bytes:
    """PNG bytes of a figure (Agg canvas)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _new_figure(rows: int, cols: int, width: float = 10.0, row_height: float = 2.2, sharex=True):
    fig = Figure(figsize=(width, 0.8 + row_height * rows), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, axes


def _label(channel: str, unit: str) -> str:
    return f"{channel} [{unit}]"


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
# Figures


def _comparison_figure(time, series, title: str, model_label: str, diff_title: str | None = None,
                       sigmas=None, diff_name: str = "difference") -> Figure:
    """Rows of (measured and model overlaid | measured - model) for each channel.

    ``sigmas`` (channel -> SI noise level) adds dotted +- sigma lines to the difference.
    """
    fig, axes = _new_figure(len(series), 2)
    step = _stride(len(time))
    t = np.asarray(time)[::step]
    for row, (channel, meas, mod) in enumerate(series):
        m, y, d, unit = comparable(channel, meas, mod)
        ax, axd = axes[row]
        ax.plot(t, m[::step], **_MEASURED_STYLE)
        ax.plot(t, y[::step], label=model_label, **_MODEL_STYLE)
        ax.set_ylabel(_label(channel, unit))
        axd.plot(t, d[::step], color="tab:green", lw=0.8)
        axd.axhline(0.0, color="0.5", lw=0.6)
        sigma = (sigmas or {}).get(channel)
        if sigma:
            f = display_factor(channel)[1]
            for s in (-sigma * f, sigma * f):
                axd.axhline(s, color="0.3", lw=0.7, ls=":")
        axd.set_ylabel(f"{diff_name} [{unit}]")
        ax.grid(alpha=0.3)
        axd.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 0].set_title("measured and " + model_label, fontsize=9)
    axes[0, 1].set_title(diff_title or "measured \u2212 " + model_label, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    return fig


def initial_check_figure(result, group: str) -> Figure:
    """Figs. 2 and 3: measured outputs against the record integrated with nominal parameters."""
    title, chans = _group(result, group, _integrated_channels(result))
    ic = result.initial_check
    series = [(c, _measured(result, c), ic[f"integrated.{c}"].to_numpy(dtype=float)) for c in chans]
    return _comparison_figure(ic["time"].to_numpy(), series,
                              f"Initial consistency check: {title}", "integrated")


def after_identification_figure(result, group: str) -> Figure:
    """Figs. 4 to 6: measured outputs against model outputs ``E h + b`` after identification.

    The right-hand column is the residual (wrapped for angles), with the assumed noise level.
    """
    outputs = list(result.problem.outputs)
    title, chans = _group(result, group, outputs)
    e = result.engine
    series = [(c, _measured(result, c), e.outputs[:, outputs.index(c)]) for c in chans]
    return _comparison_figure(e.time, series, f"Consistency check after identification: {title}", "model",
                              diff_title="residual, measured \u2212 model (dotted: \u00b1 assumed noise \u03c3)",
                              sigmas=result.problem.noise, diff_name="residual")


def residuals_figure(result, group: str) -> Figure:
    """Output residuals ``z - (E h + b)`` after identification, with the assumed noise level."""
    outputs = list(result.problem.outputs)
    title, chans = _group(result, group, outputs)
    e = result.engine
    fig, axes = _new_figure(len(chans), 1, row_height=1.6)
    step = _stride(len(e.time))
    for ax, c in zip(axes[:, 0], chans):
        unit, f = display_factor(c)
        ax.plot(e.time[::step], e.residuals[::step, outputs.index(c)] * f, color="tab:purple", lw=0.6)
        sigma = result.problem.noise.get(c)
        if sigma:
            for s in (-sigma * f, sigma * f):
                ax.axhline(s, color="0.4", lw=0.6, ls=":")
        ax.set_ylabel(_label(c, unit))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"Residuals after identification: {title} (dotted: \u00b1 assumed noise \u03c3)")
    return fig


def convergence_figure(result) -> Figure:
    """Cost J (Eq. 3) against quasi-Newton iteration, and J - J_final on a log scale."""
    cost = np.asarray(result.engine.cost_history, dtype=float)
    fig, axes = _new_figure(1, 2, width=9.0, row_height=2.8, sharex=False)
    it = np.arange(cost.size)
    axes[0, 0].plot(it, cost, "o-", ms=3)
    axes[0, 0].set_ylabel("cost J")
    excess = cost - cost[-1] if cost.size else cost
    keep = excess > 0
    if keep.any():
        axes[0, 1].semilogy(it[keep], excess[keep], "o-", ms=3, color="tab:orange")
    axes[0, 1].set_ylabel("J \u2212 J_final")
    for ax in axes[0]:
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Convergence of the smoothing identification")
    return fig


def onboard_bias_figure(result) -> Figure | None:
    """Time history of the onboard estimator's biases, identified biases as dashed lines."""
    ob = result.problem.record.onboard_biases
    if ob is None or "time" not in ob.columns:
        return None
    cols = [c for c in ob.columns if c.endswith(".bias") and c != "time"]
    if not cols:
        return None
    fig, axes = _new_figure(len(cols), 1, width=8.0, row_height=1.4)
    names = list(result.engine.names)
    t = ob["time"].to_numpy(dtype=float)
    for ax, c in zip(axes[:, 0], cols):
        channel = c[: -len(".bias")]
        unit, f = display_factor(channel)
        ax.plot(t, ob[c].to_numpy(dtype=float) * f, lw=0.9, label="onboard")
        if c in names:
            ax.axhline(result.engine.estimates[names.index(c)] * f, **_MODEL_STYLE, label="identified")
        ax.set_ylabel(_label(c, unit), fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("Onboard bias estimates")
    return fig


def overview_figure(result) -> Figure:
    """Figs. 4 and 5 side by side: attitudes and each radar, measured vs model after identification.

    Falls back to the other output groups when there are no attitudes or radars.
    """
    outputs = list(result.problem.outputs)
    groups = [g for g in channel_groups(outputs) if g[0] == "attitudes" or g[0].startswith("radar:")]
    groups = groups or channel_groups(outputs)[:2]
    rows = max(len(g[2]) for g in groups)
    fig, axes = _new_figure(rows, len(groups), width=4.2 * len(groups) + 1.0, row_height=2.0)
    e = result.engine
    step = _stride(len(e.time))
    t = e.time[::step]
    for col, (_, title, chans) in enumerate(groups):
        axes[0, col].set_title(title)
        for row in range(rows):
            ax = axes[row, col]
            if row >= len(chans):
                ax.set_visible(False)
                continue
            c = chans[row]
            m, y, _, unit = comparable(c, _measured(result, c), e.outputs[:, outputs.index(c)])
            ax.plot(t, m[::step], **_MEASURED_STYLE)
            ax.plot(t, y[::step], label="model", **_MODEL_STYLE)
            ax.set_ylabel(_label(c, unit))
            ax.grid(alpha=0.3)
        axes[len(chans) - 1, col].set_xlabel("time [s]")
        axes[len(chans) - 1, col].xaxis.set_tick_params(labelbottom=True)
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle("Consistency check after identification: measured and model outputs")
    return fig


# ------------------------------------------------------------------------------------------
# Names and files


def available_figures(result) -> list[str]:
    """Names of the figures :func:`figure_png` can draw for this result, in report order."""
    names = ["overview"] if result.problem.outputs else []
    names += [f"initial:{k}" for k, _, _ in channel_groups(_integrated_channels(result))]
    for k, _, _ in channel_groups(result.problem.outputs):
        names += [f"after:{k}", f"residuals:{k}"]
    if result.engine.cost_history:
        names.append("convergence")
    if onboard_bias_figure_available(result):
        names.append("onboard_biases")
    return names


def onboard_bias_figure_available(result) -> bool:
    """True when the record carries onboard bias estimates with a time column."""
    ob = result.problem.record.onboard_biases
    return ob is not None and "time" in ob.columns and any(c.endswith(".bias") for c in ob.columns)


def make_figure(result, which: str) -> Figure | None:
    """The figure called ``which`` (see the module docstring)."""
    kind, _, group = which.partition(":")
    builders = {"initial": initial_check_figure, "after": after_identification_figure,
                "residuals": residuals_figure}
    if kind in builders and group:
        return builders[kind](result, group)
    if which == "overview":
        return overview_figure(result)
    if which == "convergence":
        return convergence_figure(result)
    if which == "onboard_biases":
        return onboard_bias_figure(result)
    raise KeyError(f"unknown figure {which!r}; known: {', '.join(available_figures(result))}")


def figure_png(result, which: str, dpi: int = DPI) -> bytes:
    """PNG bytes of one figure of the report, e.g. ``figure_png(res, "initial:attitudes")``.

    Raises KeyError for an unknown name or a group without channels, ValueError when the
    figure has no data (e.g. ``"onboard_biases"`` without onboard estimates).
    """
    fig = make_figure(result, which)
    if fig is None:
        raise ValueError(f"figure {which!r}: no data in this result")
    return fig_to_png(fig, dpi=dpi)


def save_overview_png(result, path, dpi: int = DPI) -> Path:
    """Write the after-identification attitude and radar comparison (Figs. 4, 5) as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(figure_png(result, "overview", dpi=dpi))
    return path

"""PNG export of a figure description (:mod:`smoothid.report.svg`) with matplotlib.

The report itself is drawn by :mod:`smoothid.report.svg`; this renderer exists for users who
want a figure as a raster image (``smoothid.report.figure_png``). matplotlib is imported
here only, on first use: a check never imports it. Series are decimated with the same
min/max envelope per pixel column as the SVG renderer, at the PNG's own resolution.
"""

from __future__ import annotations

import io
import math

import numpy as np

from smoothid.report import svg

__all__ = ["png"]


def _dash(d: str | None):
    return None if not d else (0, tuple(float(v) for v in d.split()))


def png(fig: svg.Figure, dpi: int = 100) -> bytes:
    """PNG bytes of ``fig`` (Agg canvas, no pyplot state)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    nrows = len(fig.rows)
    ncols = max(len(r) for r in fig.rows)
    width_in = fig.width / 96.0
    height_in = (nrows * (fig.row_height + 30.0) + 60.0) / 96.0
    mf = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(mf)
    axes = mf.subplots(nrows, ncols, squeeze=False, sharex=fig.sharex)
    columns = max(50, int(width_in * dpi / ncols))
    for r, row in enumerate(fig.rows):
        for c in range(ncols):
            ax = axes[r, c]
            p = row[c] if c < len(row) else None
            if p is None:
                ax.set_visible(False)
                continue
            for it in p.items:
                if isinstance(it, svg.Series):
                    if it.markers:
                        x, y = svg.thin_markers(it.x, it.y, columns)
                        ax.plot(x, y, ls="none", marker="o", ms=it.size * 0.6, color=it.color, label=it.label)
                    else:
                        x, y = svg.envelope(it.x, it.y, columns)
                        ax.plot(x, y, color=it.color, lw=it.width, ls=_dash(it.dash) or "-", label=it.label)
                elif isinstance(it, svg.HLine):
                    ax.axhline(it.y, color=it.color, lw=it.width, ls=_dash(it.dash) or "-")
                elif isinstance(it, svg.VLine):
                    ax.axvline(it.x, color=it.color, lw=it.width, ls=_dash(it.dash) or "-")
                    if it.text:
                        ax.annotate(it.text, (it.x, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -9),
                                    textcoords="offset points", fontsize=6.5, color=it.color)
                elif isinstance(it, svg.Band):
                    ax.axvspan(it.x0, it.x1, color=it.color, lw=0, zorder=0)
                    if it.text:
                        ax.annotate(it.text, (it.x0, 0.0), xycoords=("data", "axes fraction"), xytext=(3, 3),
                                    textcoords="offset points", fontsize=6.5, color="#555")
                elif isinstance(it, svg.ColorPath):
                    x, y, t = (np.asarray(a, dtype=float) for a in (it.x, it.y, it.c))
                    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(t)
                    x, y, t = x[ok], y[ok], t[ok]
                    if x.size > 1:
                        step = max(1, int(math.ceil(x.size / 4000)))
                        pts = np.stack([x[::step], y[::step]], axis=1)
                        segs = np.stack([pts[:-1], pts[1:]], axis=1)
                        lc = LineCollection(segs, cmap="viridis", linewidths=it.width)
                        lc.set_array(t[::step][:-1])
                        lc.set_clim(it.cmin, it.cmax)
                        ax.add_collection(lc)
                        ax.autoscale_view()
                elif isinstance(it, svg.Points):
                    marker = {"triangle": "^", "square": "s"}.get(it.shape, "o")
                    ax.plot(it.x, it.y, ls="none", marker=marker, color=it.color, ms=it.size)
                    for x, y, s in zip(it.x, it.y, it.texts):
                        ax.annotate(s, (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7)
            if p.yscale == "log":
                ax.set_yscale("log")
            if p.equal:
                ax.set_aspect("equal", adjustable="datalim")
            if p.integer_x:
                from matplotlib.ticker import MaxNLocator

                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_ylabel(p.ylabel, fontsize=8)
            if p.title:
                ax.set_title(p.title, fontsize=8, loc="left")
            if p.xlabel or (r == nrows - 1 and fig.xlabel):
                ax.set_xlabel(p.xlabel or fig.xlabel, fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    if fig.legend:
        handles = []
        from matplotlib.lines import Line2D

        for s in fig.legend:
            if isinstance(s, svg.Points):
                style = dict(ls="none", marker={"triangle": "^", "square": "s"}.get(s.shape, "o"))
            elif s.markers:
                style = dict(ls="none", marker="o")
            else:
                style = dict(ls=_dash(s.dash) or "-", lw=s.width)
            handles.append(Line2D([], [], color=s.color, label=s.label, **style))
        mf.legend(handles=handles, loc="outside upper right", ncols=len(handles), fontsize=7, frameon=False)
    if fig.title:
        mf.suptitle(fig.title, fontsize=10, x=0.01, ha="left")
    buf = io.BytesIO()
    mf.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()

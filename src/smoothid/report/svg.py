"""A small SVG plotter for the report: figures described as data, drawn as vector graphics.

Why not matplotlib for the report (docs/decisions.md, issue 12): its fixed cost per axes
(tick layout, text, the PNG encoder) was 5.5 s of an 8.3 s check for seven figures. The
report's figures are simple (time histories, one x-y track), so this module draws them
directly: numpy decimates, a string is written. A figure of the VSRA case costs a few
milliseconds and prints as sharp as it shows.

**Decimation.** A time history is drawn with at most two points per pixel column: the
minimum and the maximum of the samples that fall in it, in the order they occur (a min/max
envelope). The drawn line therefore covers exactly the pixels the full-resolution line would;
no spike disappears. Series with few enough samples are drawn as they are. The same envelope
thins markers. ``smoothed.csv`` keeps every sample; only the picture is thinned.

**Lines and markers.** A series is drawn as a line between consecutive finite samples and is
broken where the time between two of them exceeds ``GAP_FACTOR`` times its median interval
(a logging gap, or samples left out). A series whose samples are mostly isolated on the time
grid (GNSS at 5 Hz on an 83 Hz IMU grid) is drawn as markers (:func:`is_sparse`).

The description (:class:`Figure`, :class:`Panel`, :class:`Series`, ...) is also drawn by
:mod:`smoothid.report.mplrender` for PNG export, so the report and ``figure_png`` show the
same figure.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "U",
    "GAP_FACTOR",
    "Series",
    "HLine",
    "VLine",
    "Band",
    "ColorPath",
    "Points",
    "Panel",
    "Figure",
    "render",
    "envelope",
    "is_sparse",
    "linear_ticks",
    "log_ticks",
    "tick_labels",
    "COLORS",
    "colormap",
]

#: SVG user units per CSS pixel: coordinates are integers, half a pixel apart.
U = 2
#: A line breaks where two consecutive finite samples are this many median intervals apart.
GAP_FACTOR = 5.0

COLORS = {
    "measured": "#1f77b4",
    "model": "#d62728",
    "residual": "#2ca02c",
    "integrated": "#ff7f0e",
    "corrected": "#9467bd",
    "grey": "#7f7f7f",
    "light": "#9ecae1",
    "black": "#222222",
}
FONT = "DejaVu Sans,Helvetica,Arial,sans-serif"

# viridis at 9 stops (matplotlib's, public domain)
_VIRIDIS = np.array([
    [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
], dtype=float)


def colormap(u) -> list[str]:
    """Hex colours of viridis at ``u`` in [0, 1]."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(np.floor(u).astype(int), len(_VIRIDIS) - 2)
    f = (u - i)[..., None]
    rgb = np.rint(_VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f).astype(int)
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in np.atleast_2d(rgb)]


# ------------------------------------------------------------------------------------------
# Description


@dataclass
class Series:
    """A line (or markers) through ``(x, y)``; NaN means no sample."""

    x: np.ndarray
    y: np.ndarray
    color: str = COLORS["measured"]
    width: float = 1.0
    dash: str | None = None  # e.g. "5 3" (px)
    label: str | None = None
    markers: bool = False
    size: float = 3.0  # marker diameter, px
    opacity: float = 1.0
    ready: bool = False  # already decimated for the panel it is drawn in


@dataclass
class HLine:
    y: float
    color: str = COLORS["grey"]
    dash: str | None = "2 2"
    width: float = 0.8
    label: str | None = None


@dataclass
class VLine:
    x: float
    color: str = COLORS["grey"]
    dash: str | None = "4 3"
    width: float = 1.0
    text: str | None = None  # written beside the line at the top of the panel


@dataclass
class Band:
    """A span ``[x0, x1]`` of the x axis shaded behind the data (a flight mode, named by
    ``mode`` for a legend); ``text``, if given, is written inside at the foot of the panel
    where the span is wide enough to hold it."""

    x0: float
    x1: float
    color: str = "#eeeeee"
    text: str | None = None
    mode: str | None = None


@dataclass
class ColorPath:
    """A path coloured by a third variable ``c`` (time), viridis from ``cmin`` to ``cmax``."""

    x: np.ndarray
    y: np.ndarray
    c: np.ndarray
    cmin: float
    cmax: float
    width: float = 1.6
    pieces: int = 48


@dataclass
class Points:
    """A few labelled symbols (radar sites, start and end of a track)."""

    x: list[float]
    y: list[float]
    texts: list[str] = field(default_factory=list)
    shape: str = "triangle"  # triangle, circle, square
    color: str = COLORS["black"]
    size: float = 7.0
    label: str | None = None


@dataclass
class Panel:
    """One axes: items drawn in order, axis labels and scales."""

    items: list = field(default_factory=list)
    title: str = ""
    ylabel: str = ""
    xlabel: str = ""
    yscale: str = "linear"  # or "log"
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None
    integer_x: bool = False
    equal: bool = False  # same metres per pixel in x and y (ground track)
    time_strip: tuple[float, float] | None = None  # viridis strip along the x axis (colour key)


@dataclass
class Figure:
    """A grid of panels (``rows``: list of rows, each a list of panels or None)."""

    name: str
    rows: list[list[Panel | None]]
    title: str = ""  # the caption's first sentence (the report numbers it)
    caption: str = ""
    legend: list = field(default_factory=list)  # Series or Points entries shown above the panels
    sharex: bool = True
    xlabel: str = "time [s]"
    row_height: float = 100.0
    width: float = 960.0

    @property
    def panels(self) -> list[Panel]:
        return [p for row in self.rows for p in row if p is not None]


# ------------------------------------------------------------------------------------------
# Ticks and numbers


def _nice_step(span: float, target: int) -> float:
    raw = span / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= m * mag * (1 + 1e-9):
            return m * mag
    return 10.0 * mag


def linear_ticks(lo: float, hi: float, target: int = 5, integer: bool = False) -> np.ndarray:
    """Round tick values covering [lo, hi] (about ``target`` of them); integers if asked."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.array([0.0])
    step = _nice_step(hi - lo, target)
    if integer:
        step = max(1.0, math.ceil(step))
    first = math.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + step * 1e-9, step)
    return np.round(ticks / step) * step if step >= 1 else ticks


def log_ticks(lo: float, hi: float) -> np.ndarray:
    """Powers of ten within [lo, hi] (lo, hi > 0), thinned to at most 7."""
    a, b = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
    exps = np.arange(a, b + 1)
    if exps.size > 7:
        exps = exps[:: int(math.ceil(exps.size / 7))]
    return 10.0 ** exps


def tick_labels(ticks: np.ndarray) -> list[str]:
    """One format for all ticks of an axis: the fewest decimals that tell them apart; never
    ``-0``; a unicode minus for negatives; powers of ten beyond 1e6 or below 1e-4."""
    ticks = np.asarray(ticks, dtype=float)
    if ticks.size == 0:
        return []
    step = float(np.min(np.diff(ticks))) if ticks.size > 1 else (abs(float(ticks[0])) or 1.0)
    big = float(np.max(np.abs(ticks)))
    if big >= 1e6 or (0 < big < 1e-4):
        labels = [f"{t:.3g}" for t in ticks]
    else:
        decimals = 0
        while decimals < 8 and np.max(np.abs(np.round(ticks, decimals) - ticks)) > 1e-6 * step:
            decimals += 1
        labels = [f"{0.0 if abs(t) < 1e-9 * max(step, 1e-300) else t:.{decimals}f}" for t in ticks]
    return [s.replace("-", "\u2212") for s in labels]


# ------------------------------------------------------------------------------------------
# Decimation


def _runs(x: np.ndarray, finite: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [a, b) of finite samples drawn as one connected line: consecutive finite
    samples are joined unless a non-finite sample lies between them or they are more than
    ``GAP_FACTOR`` median intervals apart."""
    idx = np.flatnonzero(finite)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    if idx.size > 2:
        dt = np.diff(x[idx])
        med = float(np.median(dt[:: max(1, dt.size // 4096)]))
        if med > 0:
            breaks = np.union1d(breaks, np.flatnonzero(dt > GAP_FACTOR * med))
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [idx.size]])
    return [(int(idx[a]), int(idx[b - 1]) + 1) for a, b in zip(starts, ends)]


def _minmax(y: np.ndarray, per: int) -> np.ndarray:
    """Indices of the min and max of each block of ``per`` samples, in time order."""
    n = y.size
    m = -(-n // per)
    pad = m * per - n
    lo = np.concatenate([y, np.full(pad, np.inf)]).reshape(m, per)
    hi = np.concatenate([y, np.full(pad, -np.inf)]).reshape(m, per)
    base = np.arange(m) * per
    i_min = base + np.argmin(lo, axis=1)
    i_max = base + np.argmax(hi, axis=1)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    out = np.empty(2 * m, dtype=np.int64)
    out[0::2], out[1::2] = first, second
    return out


def envelope(x, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` to draw for ``columns`` pixel columns: ``inf`` separates broken runs (a NaN input
    sample is a missing sample and does not break the line; an infinite one does); each run of
    more than ``2 * columns_of_the_run`` samples is reduced to the min and max of each block of
    samples that spans at most one pixel column."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    finite = np.isfinite(x) & np.isfinite(y)
    if not finite.all():  # NaN: no sample (joined across); inf: a deliberate break (kept)
        keep = np.isfinite(x) & ~np.isnan(y)
        x, y = x[keep], y[keep]
    runs = _runs(x, np.isfinite(y))
    if not runs:
        return np.array([]), np.array([])
    span = float(x[runs[-1][1] - 1] - x[runs[0][0]]) or 1.0
    xs, ys = [], []
    for a, b in runs:
        n = b - a
        cols = max(1, int(math.ceil(columns * (x[b - 1] - x[a]) / span)))
        if n > 2 * cols:
            sel = a + _minmax(y[a:b], int(math.ceil(n / cols)))
            xs.append(x[sel])
            ys.append(y[sel])
        else:
            xs.append(x[a:b])
            ys.append(y[a:b])
        xs.append(np.array([np.inf]))
        ys.append(np.array([np.inf]))
    return np.concatenate(xs[:-1]), np.concatenate(ys[:-1])


def thin_markers(x, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """The finite samples, or their min and max per pixel column when there are more than
    two per column."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size > 2 * columns:
        sel = _minmax(y, int(math.ceil(x.size / columns)))
        return x[sel], y[sel]
    return x, y


def is_sparse(values) -> bool:
    """True when most finite samples have no finite neighbour on the grid: such a channel is
    sampled slower than the grid and is drawn as markers (a line would join nothing)."""
    ok = np.isfinite(np.asarray(values, dtype=float))
    n = int(ok.sum())
    if n == 0:
        return False
    neighbour = np.zeros_like(ok)
    neighbour[1:] |= ok[:-1]
    neighbour[:-1] |= ok[1:]
    return int((ok & neighbour).sum()) < 0.5 * n


# ------------------------------------------------------------------------------------------
# Drawing


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _q(v) -> np.ndarray:
    return np.rint(np.asarray(v, dtype=float) * U).astype(np.int64)


def _path_data(px: np.ndarray, py: np.ndarray) -> str:
    """Relative path data through pixel coordinates; NaN starts a new subpath."""
    ok = np.isfinite(px) & np.isfinite(py)
    if not ok.any():
        return ""
    out = []
    idx = np.flatnonzero(ok)
    cuts = np.flatnonzero(np.diff(idx) > 1) + 1
    for seg in np.split(idx, cuts):
        qx, qy = _q(px[seg]), _q(py[seg])
        d = np.stack([np.diff(qx), np.diff(qy)], axis=1)
        d = d[(d[:, 0] != 0) | (d[:, 1] != 0)]
        head = f"M{qx[0]} {qy[0]}"
        out.append(head + ("l" + " ".join(map(str, d.ravel().tolist())) if d.size else "h0"))
    return "".join(out)


def _marker_data(px: np.ndarray, py: np.ndarray) -> str:
    ok = np.isfinite(px) & np.isfinite(py)
    qx, qy = _q(px[ok]), _q(py[ok])
    if qx.size == 0:
        return ""
    dx, dy = np.diff(qx).tolist(), np.diff(qy).tolist()
    return f"M{qx[0]} {qy[0]}h0" + "".join(f"m{a} {b}h0" for a, b in zip(dx, dy))


def _stroke(color: str, width: float, dash: str | None, opacity: float = 1.0) -> str:
    s = f'fill="none" stroke="{color}" stroke-width="{width * U:g}"'
    if dash:
        s += ' stroke-dasharray="' + " ".join(f"{float(v) * U:g}" for v in dash.split()) + '"'
    if opacity < 1.0:
        s += f' stroke-opacity="{opacity:g}"'
    return s


class _Axis:
    """Linear or log mapping of data to pixels."""

    def __init__(self, lo: float, hi: float, a: float, b: float, log: bool = False):
        self.log = log
        if log:
            lo, hi = math.log10(lo), math.log10(hi)
        self.lo, self.hi, self.a, self.b = lo, hi, a, b

    def __call__(self, v):
        v = np.asarray(v, dtype=float)
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)
        return self.a + (v - self.lo) / (self.hi - self.lo) * (self.b - self.a)


def _finite_range(arrays) -> tuple[float, float]:
    lo, hi = math.inf, -math.inf
    for a in arrays:
        a = np.asarray(a, dtype=float)
        f = a[np.isfinite(a)]
        if f.size:
            lo, hi = min(lo, float(f.min())), max(hi, float(f.max()))
    return lo, hi


def _padded(lo: float, hi: float, log: bool = False) -> tuple[float, float]:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return (1.0, 10.0) if log else (-1.0, 1.0)
    if log:
        lo, hi = max(lo, 1e-300), max(hi, 1e-300)
        if hi <= lo * 1.0001:
            return lo / 3.0, hi * 3.0
        f = (hi / lo) ** 0.05
        return lo / f, hi * f
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        d = abs(lo) * 0.01 or 1.0
        return lo - d, hi + d
    pad = 0.04 * (hi - lo)
    return lo - pad, hi + pad


def _data_arrays(panel: Panel, axis: str):
    for it in panel.items:
        if isinstance(it, (Series, ColorPath)):
            yield it.x if axis == "x" else it.y
        elif isinstance(it, Points):
            yield np.asarray(it.x if axis == "x" else it.y, dtype=float)
        elif isinstance(it, HLine) and axis == "y":
            yield np.array([it.y])
        elif isinstance(it, VLine) and axis == "x":
            yield np.array([it.x])


def panel_limits(panel: Panel, xlim=None) -> tuple[tuple[float, float], tuple[float, float]]:
    """Data limits of a panel (x, y), padded, unless the panel fixes them."""
    log = panel.yscale == "log"
    if panel.xlim is not None:
        xl = panel.xlim
    elif xlim is not None:
        xl = xlim
    else:
        xl = _finite_range(_data_arrays(panel, "x"))
        if not all(math.isfinite(v) for v in xl) or xl[1] <= xl[0]:
            xl = _padded(*xl)
    if panel.ylim is not None:
        yl = panel.ylim
    else:
        arrays = list(_data_arrays(panel, "y"))
        if log:
            arrays = [np.where(np.asarray(a, dtype=float) > 0, a, np.nan) for a in arrays]
        yl = _padded(*_finite_range(arrays), log=log)
    return tuple(map(float, xl)), tuple(map(float, yl))


def _equalise(xl, yl, w: float, h: float):
    """Widen one range so that both axes have the same data units per pixel."""
    sx, sy = (xl[1] - xl[0]) / w, (yl[1] - yl[0]) / h
    if sx > sy:
        c, half = 0.5 * (yl[0] + yl[1]), 0.5 * sx * h
        yl = (c - half, c + half)
    else:
        c, half = 0.5 * (xl[0] + xl[1]), 0.5 * sy * w
        xl = (c - half, c + half)
    return xl, yl


def _symbol(cv, shape: str, xv: float, yv: float, s: float, color: str) -> None:
    if shape == "triangle":
        pts = f"{_q(xv)},{_q(yv - s * 0.6)} {_q(xv - s * 0.55)},{_q(yv + s * 0.45)} {_q(xv + s * 0.55)},{_q(yv + s * 0.45)}"
        cv.add(f'<polygon points="{pts}" fill="{color}"/>')
    elif shape == "square":
        cv.add(f'<rect x="{_q(xv - s / 2)}" y="{_q(yv - s / 2)}" width="{_q(s)}" height="{_q(s)}" '
               f'fill="{color}" stroke="#fff" stroke-width="{U}"/>')
    else:
        cv.add(f'<circle cx="{_q(xv)}" cy="{_q(yv)}" r="{_q(s / 2)}" fill="{color}" stroke="#fff" stroke-width="{U}"/>')


def _text_width(text: str, size: float) -> float:
    """Estimated width (px) of ``text`` at font ``size`` (DejaVu Sans: about 0.6 em a character)."""
    return 0.6 * size * len(text)


class _Canvas:
    def __init__(self):
        self.parts: list[str] = []
        self.clips = 0

    def add(self, s: str):
        self.parts.append(s)

    def text(self, x, y, s, size=11, anchor="start", color="#222", rotate=False, weight=None):
        tr = f' transform="rotate(-90 {x * U:g} {y * U:g})"' if rotate else ""
        w = f' font-weight="{weight}"' if weight else ""
        self.add(f'<text x="{x * U:g}" y="{y * U:g}" font-size="{size * U:g}" text-anchor="{anchor}" '
                 f'fill="{color}"{tr}{w}>{_e(s)}</text>')


def _draw_panel(cv: _Canvas, p: Panel, left: float, top: float, w: float, h: float, xl, yl,
                xticks_labels: bool, xlabel: str) -> None:
    if p.title:  # first, so that a panel's drawing follows its title in the document
        cv.text(left + 2, top - 5, p.title, size=10.5, weight="bold")
    log = p.yscale == "log"
    X = _Axis(xl[0], xl[1], left, left + w)
    Y = _Axis(yl[0], yl[1], top + h, top, log=log)
    # grid and ticks
    xt = linear_ticks(xl[0], xl[1], target=max(3, int(w // 55)), integer=p.integer_x)
    xt = xt[(xt >= xl[0] - 1e-9 * abs(xl[1] - xl[0])) & (xt <= xl[1] + 1e-9 * abs(xl[1] - xl[0]))]
    yt = log_ticks(*yl) if log else linear_ticks(yl[0], yl[1], target=max(3, int(h // 20)))
    if not log:
        yt = yt[(yt >= yl[0]) & (yt <= yl[1])]
    grid = []
    for v in X(xt):
        grid.append(f"M{_q(v)} {_q(top)}V{_q(top + h)}")
    for v in Y(yt):
        grid.append(f"M{_q(left)} {_q(v)}H{_q(left + w)}")
    cv.add(f'<path d="{"".join(grid)}" {_stroke("#e3e3e3", 0.8, None)}/>')
    # clip
    cv.clips += 1
    cid = f"c{cv.clips}"
    cv.add(f'<clipPath id="{cid}"><rect x="{_q(left)}" y="{_q(top)}" width="{_q(w)}" height="{_q(h)}"/></clipPath>')
    cv.add(f'<g clip-path="url(#{cid})">')
    columns = max(1, int(w))
    for it in p.items:
        if isinstance(it, Series):
            if it.markers:
                mx, my = (it.x, it.y) if it.ready else thin_markers(it.x, it.y, columns)
                d = _marker_data(X(mx), Y(my))
                if d:
                    op = f' stroke-opacity="{it.opacity:g}"' if it.opacity < 1 else ""
                    cv.add(f'<path d="{d}" fill="none" stroke="{it.color}" stroke-width="{it.size * U:g}" '
                           f'stroke-linecap="round"{op}/>')
            else:
                ex, ey = (it.x, it.y) if it.ready else envelope(it.x, it.y, columns)
                d = _path_data(X(ex), Y(ey))
                if d:
                    cv.add(f'<path d="{d}" {_stroke(it.color, it.width, it.dash, it.opacity)} '
                           'stroke-linejoin="round"/>')
        elif isinstance(it, ColorPath):
            x, y, c = (np.asarray(a, dtype=float) for a in (it.x, it.y, it.c))
            ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(c)
            idx = np.flatnonzero(ok)
            if idx.size < 2:
                continue
            bounds = np.linspace(0, idx.size - 1, min(it.pieces, idx.size - 1) + 1).astype(int)
            span = (it.cmax - it.cmin) or 1.0
            mids = [0.5 * (c[idx[a]] + c[idx[b]]) for a, b in zip(bounds[:-1], bounds[1:])]
            colors = colormap((np.asarray(mids) - it.cmin) / span)
            for (a, b), col in zip(zip(bounds[:-1], bounds[1:]), colors):
                seg = idx[a:b + 1]
                ex, ey = envelope(x[seg], y[seg], max(2, int(columns * (b - a + 1) / idx.size) + 2))
                d = _path_data(X(ex), Y(ey))
                if d:
                    cv.add(f'<path d="{d}" {_stroke(col, it.width, None)} stroke-linecap="round" '
                           'stroke-linejoin="round"/>')
        elif isinstance(it, HLine):
            v = float(Y(it.y))
            if math.isfinite(v):
                cv.add(f'<path d="M{_q(left)} {_q(v)}H{_q(left + w)}" {_stroke(it.color, it.width, it.dash)}/>')
        elif isinstance(it, VLine):
            v = float(X(it.x))
            cv.add(f'<path d="M{_q(v)} {_q(top)}V{_q(top + h)}" {_stroke(it.color, it.width, it.dash)}/>')
        elif isinstance(it, Band):
            a, b = (min(max(float(X(v)), left), left + w) for v in (it.x0, it.x1))
            if b > a:
                cv.add(f'<rect x="{_q(a)}" y="{_q(top)}" width="{max(1, _q(b) - _q(a))}" height="{_q(h)}" '
                       f'fill="{it.color}"/>')
    cv.add("</g>")
    texts_end = [-math.inf, -math.inf]  # right end of the last text on each of two lines
    for it in p.items:  # symbols and texts unclipped
        if isinstance(it, VLine) and it.text:
            x0 = float(X(it.x)) + 4
            free = [k for k in (0, 1) if x0 > texts_end[k] + 3]
            if free and left <= x0 - 4 <= left + w:  # a text that would overlap another moves down, else is left out
                cv.text(x0, top + 11 + 11 * free[0], it.text, size=9.5, color=it.color)
                texts_end[free[0]] = x0 + _text_width(it.text, 9.5)
        if isinstance(it, Band) and it.text:
            a, b = (min(max(float(X(v)), left), left + w) for v in (it.x0, it.x1))
            if b - a > _text_width(it.text, 9.0) + 6:
                cv.text(a + 3, top + h - 4, it.text, size=9.0, color="#555")
        if isinstance(it, Points):
            for i, (xv, yv) in enumerate(zip(X(it.x), Y(it.y))):
                if not (math.isfinite(xv) and math.isfinite(yv)):
                    continue
                s = it.size
                _symbol(cv, it.shape, float(xv), float(yv), s, it.color)
                if i < len(it.texts) and it.texts[i]:
                    cv.text(float(xv) + s * 0.7, float(yv) - s * 0.5, it.texts[i], size=9.5, color=COLORS["black"])
    # colour strip under the time axis (the key of the ColorPaths)
    strip = 0.0
    if p.time_strip is not None:
        t0, t1 = p.time_strip
        n = 32
        edges = np.linspace(t0, t1, n + 1)
        cols = colormap((0.5 * (edges[:-1] + edges[1:]) - t0) / ((t1 - t0) or 1.0))
        xs = X(edges)
        for a, b, col in zip(xs[:-1], xs[1:], cols):
            cv.add(f'<rect x="{_q(a)}" y="{_q(top + h + 1)}" width="{max(1, _q(b) - _q(a) + 1)}" height="{_q(5)}" '
                   f'fill="{col}"/>')
        strip = 6.0
    # frame, tick labels, labels
    cv.add(f'<rect x="{_q(left)}" y="{_q(top)}" width="{_q(w)}" height="{_q(h)}" {_stroke("#555", 0.8, None)}/>')
    if log:
        for v, t in zip(Y(yt), yt):
            e = int(round(math.log10(t)))
            cv.add(f'<text x="{(left - 5) * U:g}" y="{(float(v) + 4) * U:g}" font-size="{11 * U}" text-anchor="end" '
                   f'fill="#222">10<tspan dy="{-5 * U}" font-size="{8 * U}">{_e(str(e).replace("-", chr(8722)))}'
                   "</tspan></text>")
    else:
        for v, s in zip(Y(yt), tick_labels(yt)):
            cv.text(left - 5, float(v) + 4, s, size=10, anchor="end")
    if xticks_labels:
        for v, s in zip(X(xt), tick_labels(xt)):
            cv.text(float(v), top + h + 13 + strip, s, size=10, anchor="middle")
        if xlabel:
            cv.text(left + w / 2, top + h + 27 + strip, xlabel, size=10.5, anchor="middle")
    if p.ylabel:
        size = min(10.5, max(7.5, h / (0.62 * len(p.ylabel))))
        cv.text(left - 48, top + h / 2, p.ylabel, size=size, anchor="middle", rotate=True)


# Layout (CSS px)
_ML, _MR, _GAP, _ROW_TOP, _MB, _LEGEND = 64.0, 12.0, 74.0, 17.0, 34.0, 20.0


def _legend(cv: _Canvas, entries: list[Series], right: float, y: float) -> None:
    x = right
    items = []
    for s in reversed(entries):
        tw = 6.2 * len(s.label or "") + 34 + (10 if isinstance(s, Points) else 0)
        x -= tw
        items.append((x, s))
    for x0, s in items:
        if isinstance(s, Points):
            _symbol(cv, s.shape, x0 + 11, y - 4, s.size, s.color)
        elif s.markers:
            cv.add(f'<path d="M{_q(x0 + 11)} {_q(y - 4)}h0" stroke="{s.color}" stroke-width="{max(s.size, 4) * U:g}" '
                   'stroke-linecap="round"/>')
        else:
            cv.add(f'<path d="M{_q(x0)} {_q(y - 4)}h{_q(22)}" {_stroke(s.color, max(s.width, 1.2), s.dash)}/>')
        cv.text(x0 + 27, y, s.label or "", size=10)


def decimated(panel: Panel, columns: int) -> Panel:
    """The panel with each :class:`Series` reduced to what ``columns`` pixel columns show
    (envelope or thinned markers); limits computed from it equal those of the full data."""
    items = []
    for it in panel.items:
        if isinstance(it, Series) and not it.ready:
            x, y = thin_markers(it.x, it.y, columns) if it.markers else envelope(it.x, it.y, columns)
            it = replace(it, x=x, y=y, ready=True)
        items.append(it)
    return replace(panel, items=items)


def render(fig: Figure) -> str:
    """The SVG document of a figure (a string; no external references)."""
    nrows = len(fig.rows)
    ncols = max((len(r) for r in fig.rows), default=1)
    W = fig.width
    pw = (W - _ML - _MR - _GAP * (ncols - 1)) / ncols
    fig = replace(fig, rows=[[None if p is None else decimated(p, max(1, int(pw))) for p in row]
                             for row in fig.rows])
    top0 = _LEGEND if fig.legend else 4.0
    xgap = 0.0 if fig.sharex else _MB + 4
    cv = _Canvas()
    # shared x limits
    shared = None
    if fig.sharex:
        lo, hi = math.inf, -math.inf
        for p in fig.panels:
            (a, b), _ = panel_limits(p)
            lo, hi = min(lo, a), max(hi, b)
        shared = (lo, hi) if math.isfinite(lo) else None
    y = top0
    for r, row in enumerate(fig.rows):
        rh = fig.row_height
        y += _ROW_TOP
        for c, p in enumerate(row):
            if p is None:
                continue
            left = _ML + c * (pw + _GAP)
            xl, yl = panel_limits(p, shared)
            if p.equal:
                xl, yl = _equalise(xl, yl, pw, rh)
            last = r == nrows - 1 or not fig.sharex
            _draw_panel(cv, p, left, y, pw, rh, xl, yl, last, p.xlabel or (fig.xlabel if last else ""))
        y += rh + xgap
    height = y + (_MB if fig.sharex else 6.0)
    if fig.legend:
        _legend(cv, fig.legend, W - _MR, 14.0)
    body = "".join(cv.parts)
    return (f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W * U:g} {height * U:g}" '
            f'width="{W:g}" height="{height:g}" font-family="{FONT}">'
            f'<rect width="100%" height="100%" fill="#fff"/>{body}</svg>')

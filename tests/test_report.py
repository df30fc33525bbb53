"""HTML report and figures of a consistency check (Table 1, Figs. 2 to 6 of Sec. IV)."""

import base64
import copy
import dataclasses
import math
import re

import numpy as np
import pandas as pd
import pytest

from smoothid.aircraft.kinematic import model_for
from smoothid.engine.status import Status
from smoothid.check import check
from smoothid.report import (
    available_figures,
    channel_description,
    figure_png,
    format_estimate,
    render_report,
    save_overview_png,
)
from smoothid.report import figures as F
from smoothid.report.figures import channel_groups, unwrap_nan, wrap_deg

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
G = 9.80665


@pytest.fixture(scope="module")
def result(vsra_short):
    sim, cfg = vsra_short
    return check(sim.data, cfg)


@pytest.fixture(scope="module")
def page(result):
    return render_report(result)


def _variant(result, *, outputs=None, record=None, engine=None, warnings=None):
    """A copy of a one-record result with some outputs kept, or a replaced record, shared
    engine solution or warnings."""
    seg = result.segments[0]
    problem, seg_changes, changes = seg.problem, {}, {}
    if record is not None:
        problem = dataclasses.replace(problem, record=record)
    if engine is not None:
        changes["engine"] = engine
    if warnings is not None:
        changes["warnings"] = warnings
    if outputs is not None:
        idx = [seg.problem.outputs.index(c) for c in outputs]
        spec = dataclasses.replace(problem.spec, outputs=tuple(outputs))
        eng = seg.engine
        seg_changes["engine"] = dataclasses.replace(eng, outputs=eng.outputs[:, idx], residuals=eng.residuals[:, idx])
        seg_changes["residual_stats"] = seg.residual_stats[seg.residual_stats.channel.isin(outputs)]
        seg_changes["consistency"] = seg.consistency[seg.consistency.channel.isin(outputs)]
        drop = [f"integrated.{c}" for c in seg.problem.outputs if c not in outputs]
        seg_changes["initial_check"] = seg.initial_check.drop(columns=drop)
        rec = problem.record
        keep = [c for c in rec.channels.columns if c in ("p", "q", "r", "ax", "ay", "az") or c in outputs]
        problem = dataclasses.replace(problem, model=model_for(spec),
                                      record=dataclasses.replace(rec, channels=rec.channels[keep]))
    seg = dataclasses.replace(seg, problem=problem, **seg_changes)
    return dataclasses.replace(result, segments=(seg,), **changes)


def _images(html):
    """The embedded figures (SVG since issue 12; PNG before)."""
    return re.findall(r'src="data:image/(?:png|svg\+xml);base64,([A-Za-z0-9+/=]+)"', html)


def _svgs(html):
    return [base64.b64decode(b).decode("utf-8") for b in _images(html)]


# ------------------------------------------------------------------------------------------


def test_self_contained(page):
    assert page.startswith("<!DOCTYPE html>")
    assert "http://" not in page and "https://" not in page
    assert 'src="http' not in page and "<link" not in page and "<script" not in page
    assert len(page) < 3e6


def test_embedded_images_are_svg(page):
    images = _images(page)
    # flight path, inputs; initial check: attitudes + 2 radars; after: attitudes + 2 radars;
    # convergence (figures are SVG since issue 12; no air data in this record, so no air-data
    # figure since issue 22)
    assert len(images) == 9
    for svg in _svgs(page):
        assert svg.startswith("<svg") and svg.endswith("</svg>")


def test_header(page, result):
    e = result.engine
    assert "&lt;DataFrame&gt;" in page  # the source, escaped
    assert "smoothing" in page and "converged" in page and e.message in page
    assert f"{len(result.record.time)}, 20 Hz" in page
    assert "0.000 s to 60.000 s" in page
    assert f"<td class=\"l\">{e.iterations}</td>" in page
    assert "Airframe" not in page  # a DataFrame says nothing about the flight


def test_header_shows_what_the_log_says_about_the_flight(result):
    rec = dataclasses.replace(result.record, meta={"airframe": "CubeOrange <0026>", "start_time": "2024-05-02T10:00:00Z"})
    from smoothid.report.html import _run_details

    page = _run_details(_variant(result, record=rec))  # the run details alone: no figures to draw
    assert "<th class=\"l\">Airframe</th><td class=\"l\">CubeOrange &lt;0026&gt;</td>" in page
    assert "<th class=\"l\">Start time</th><td class=\"l\">2024-05-02T10:00:00Z</td>" in page


def test_table1_rows_in_display_units(page, result):
    p = result.parameters.set_index("name")
    # independent conversion rad/s -> deg/s; stderr ~6e-4 deg/s -> 4 decimals (1 digit)
    v, s = p.loc["p.bias", "value"] * 180 / math.pi, p.loc["p.bias", "stderr"] * 180 / math.pi
    assert 3.55e-4 < s < 1e-3
    assert f"<td>{v:.4f} \u00b1 {s:.4f}</td><td>deg/s</td>" in page
    ax = p.loc["ax.bias", "value"] / G
    assert f"{ax:.5f} \u00b1" in page
    phi = p.loc["phi.bias", "value"] * 180 / math.pi
    assert f"{phi:.3f} \u00b1" in page
    for desc in ("Roll rate p", "Pitch rate q", "Yaw rate r", "Roll attitude phi", "Yaw attitude psi",
                 "Longitudinal accelerometer ax", "Lateral accelerometer ay", "Vertical accelerometer az"):
        assert f"<td class=\"l\">{desc}</td><td class=\"l\">bias</td>" in page
    assert '<td class="l">Roll attitude phi</td><td class="l">scale factor</td>' in page
    scale, err = format_estimate(p.loc["phi.scale", "value"], p.loc["phi.scale", "stderr"])
    assert scale.startswith("1.01") and f"{scale} \u00b1 {err}</td><td>-</td>" in page


def test_ratio_column(page, result):
    p = result.parameters.set_index("name")
    ratio = (p.loc["phi.scale", "value"] - 1.0) / p.loc["phi.scale", "stderr"]
    assert f"<td>{ratio:.1f}</td>" in page


def test_format_estimate():
    assert format_estimate(1.017584, 0.000224) == ("1.01758", "0.00022")
    assert format_estimate(0.017930, 0.000647) == ("0.0179", "0.0006")
    assert format_estimate(-1.478919, 0.020378) == ("-1.479", "0.020")
    assert format_estimate(12345.6, 40.0) == ("12346", "40")
    assert format_estimate(0.5, float("nan")) == ("0.5", "n/a")


def test_channel_description():
    assert channel_description("p") == "Roll rate p"
    assert channel_description("phi") == "Roll attitude phi"
    assert channel_description("ax") == "Longitudinal accelerometer ax"
    assert channel_description("radar1_range") == "Radar radar1 range"
    assert channel_description("my_site_bearing") == "Radar my_site bearing"


def test_warnings_shown(page, result):
    assert result.warnings  # ay.bias / phi.bias correlation in this case
    assert 'class="warn"' in page
    for w in result.warnings:
        assert w.replace("'", "&#x27;") in page


def test_no_warnings_says_none(result):
    html = render_report(_variant(result, outputs=("phi", "theta", "psi"), warnings=[]))
    assert "Warnings: none." in html and 'class="warn"' not in html


def test_not_converged_is_prominent(result):
    engine = dataclasses.replace(result.engine, status=Status.MAX_ITERATIONS, message="iteration limit <50> reached")
    html = render_report(_variant(result, outputs=("phi",), engine=engine, warnings=[]), dpi=40)
    assert "NOT converged" in html
    warn = html[html.index('class="warn"'):]
    assert "did not converge: iteration limit &lt;50&gt; reached" in warn


def test_residual_statistics_with_units(page, result):
    rs = result.residual_stats.set_index("channel")
    assert '<td class="l">Radar radar2 range</td><td class="l">m</td><td>1201</td>' in page
    assert '<td class="l">Pitch attitude theta</td><td class="l">deg</td>' in page
    assert f"<td>{rs.loc['psi', 'ratio']:.3f}</td>" in page


def test_sample_counts_and_notes(result):
    rec = result.record
    counts = dict(rec.counts)
    counts["psi"] = {"used": 1150, "dropped": 51, "reason": "51 out of range <sic>"}
    record = dataclasses.replace(rec, counts=counts, notes=["segment 0 s to 60 s & more"])
    html = render_report(_variant(result, outputs=("phi", "theta", "psi"), record=record), dpi=40)
    assert '<td class="l">psi</td><td>1150</td><td>51</td><td>51 out of range &lt;sic&gt;</td>' in html
    assert '<td class="l">p</td><td>1201</td><td>0</td>' in html
    assert "<li>segment 0 s to 60 s &amp; more</li>" in html


def test_convergence_table(page, result):
    assert len(result.engine.cost_history) > 1
    assert f"<td>{len(result.engine.cost_history) - 1}</td>" in page
    assert "Convergence history" in page


def test_correlation_highlight(page, result):
    c = result.correlation
    r = c.loc["ay.bias", "phi.bias"]
    assert abs(r) > 0.95
    assert f'<td class="hi">{r:.3f}</td>' in page
    assert page.count('class="hi"') == int((np.abs(c.to_numpy()) > 0.95).sum() - len(c))


def test_onboard_biases_table(result):
    t = result.record.time
    ob = pd.DataFrame({"time": t[::100], "p.bias": np.full(t[::100].size, 0.02 * math.pi / 180),
                       "az.bias": np.linspace(0.0, 0.1 * G, t[::100].size)})
    record = copy.copy(result.record)
    record.onboard_biases = ob
    res = _variant(result, record=record)
    html = render_report(res, dpi=40)
    sec = html[html.index('<section id="onboard">'):]
    sec = sec[: sec.index("</section>")]
    p = result.parameters.set_index("name")
    val, err = format_estimate(p.loc["p.bias", "display_value"], p.loc["p.bias", "display_stderr"])
    row = '<td class="l">Roll rate p</td><td class="l">deg/s</td><td>0.02</td><td>0.02</td>'
    assert f"{row}<td>{val} \u00b1 {err}</td>" in sec
    assert '<td>0.05</td><td>0.1</td>' in sec  # az: mean and last value in g
    assert len(_images(sec)) == 1
    assert "onboard_biases" in available_figures(res)
    assert '<section id="onboard">' not in render_report(_variant(result, outputs=("phi",)), dpi=40)


def test_missing_radar_and_attitudes(result):
    att = _variant(result, outputs=("phi", "theta", "psi"))
    assert not any("radar" in n for n in available_figures(att))
    no_radar = render_report(att, dpi=40)
    assert len(_images(no_radar)) == 5  # flight path, inputs, initial and after attitudes, convergence
    assert "Radar radar1" not in no_radar.split('<section id="samples">')[0]
    assert figure_png(att, "overview", dpi=30)[:8] == PNG_MAGIC
    radar_only = ("radar1_range", "radar1_bearing", "radar1_elevation")
    res = _variant(result, outputs=radar_only)
    html = render_report(res, dpi=40)
    assert len(_images(html)) == 5  # flight path, inputs, initial and after radar1, convergence
    assert "attitudes" not in available_figures(res)
    assert figure_png(res, "overview")[:8] == PNG_MAGIC


def test_channel_groups():
    groups = channel_groups(["phi", "psi", "r1_range", "r1_bearing", "h", "h_baro", "vn", "alpha", "r2_elevation"])
    assert [g[0] for g in groups] == ["attitudes", "radar:r1", "radar:r2", "position", "velocity", "air_angles"]
    assert groups[3][2] == ("h", "h_baro")
    assert channel_groups([]) == []


def test_heading_helpers():
    assert np.allclose(wrap_deg([190.0, -190.0, 180.0, 0.5]), [-170.0, 170.0, 180.0, 0.5])
    v = np.array([6.2, np.nan, 0.05, 0.1])
    u = unwrap_nan(v)
    assert np.isnan(u[1]) and np.isclose(u[2], 0.05 + 2 * math.pi)


def test_figure_png_names(result):
    assert figure_png(result, "initial:radar:radar2", dpi=30)[:8] == PNG_MAGIC
    assert figure_png(result, "residuals:attitudes", dpi=30)[:8] == PNG_MAGIC
    with pytest.raises(KeyError):
        figure_png(result, "initial:velocity")
    with pytest.raises(KeyError):
        figure_png(result, "nonsense")
    with pytest.raises(ValueError):
        figure_png(result, "onboard_biases")


def test_save_overview_png(result, tmp_path):
    path = save_overview_png(result, tmp_path / "images" / "report.png")
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > height > 300


# ------------------------------------------------------------------------------------------
# Issue 13: the flight-test data report; issue 12: drawing decimated


from smoothid.report import figure_svg, svg as svgplot  # noqa: E402
from smoothid.report.figures import natural_angle  # noqa: E402


def _section(html, anchor):
    sec = html[html.index(f'<section id="{anchor}"'):]
    return sec[: sec.index("</section>")]


def test_first_page_order_and_verdict(page, result):
    # verdict, errors, warnings and run details come before the first figure
    first_figure = page.index("<figure")
    for anchor in ("verdict", "parameters", "warnings", "summary"):
        assert page.index(f'<section id="{anchor}"') < first_figure
    assert "CONSISTENT." in _section(page, "verdict") and result.consistency["consistent"].all()
    run = _section(page, "summary")
    import smoothid

    assert f"smoothid {smoothid.__version__}" in run and "Noise levels used" in run
    assert "Python API: smoothid.check(...)" in run  # no command line: said so


def test_figures_numbered_and_captioned(page):
    numbers = [int(n) for n in re.findall(r"<figcaption><b>Figure (\d+)\.</b>", page)]
    assert numbers == list(range(1, len(_images(page)) + 1))
    for alt in ("flight path", "inputs"):
        assert f'alt="{alt}"' in page


def test_print_css_keeps_headings_with_figures(page):
    assert "@media print" in page and "break-after:avoid" in page and "break-inside:avoid" in page
    figures = _section(page, "figures")
    # the heading and the first figure are one unbreakable block
    assert figures.index('<div class="keep">') < figures.index("<h2>") < figures.index("</figure>") \
        < figures.index("</div>")


def test_print_keeps_table_rows_together_and_numbers_pages(page, result):
    """Issue 22: a short table is never split, a long one never leaves its first or last row
    alone on a page; every printed page carries the report id and its number."""
    from smoothid.report.html import WHOLE_TABLE_ROWS, report_id

    style = page[page.index("<style>"): page.index("</style>")]
    assert "table.whole{break-inside:avoid}" in style
    assert "tbody tr:first-child,tbody tr:nth-last-child(2){break-after:avoid}" in style
    for table in re.findall(r"<table[^>]*>.*?</table>", page, flags=re.S):
        rows = table.count("<tr>") - table.count("<thead><tr>")
        if "<thead>" in table:
            assert ('class="whole' in table or ' whole"' in table) == (rows <= WHOLE_TABLE_ROWS), table[:200]
    rid = report_id(result)
    assert re.fullmatch(r"[0-9a-f]{12}", rid) and f'content:"smoothid report {rid}' in style
    assert 'counter(page) " of " counter(pages)' in style
    # a DataFrame has no file: its samples name it, so another record gives another id
    rec = result.segments[0].record
    shifted = dataclasses.replace(rec, channels=rec.channels + 1e-9)
    assert report_id(_variant(result, record=shifted)) != rid


def test_no_negative_zero_anywhere(page):
    text = re.sub(r'src="data:[^"]+"', "", page)
    assert not re.search(r"(?<![\w.])[-\u2212]0(\.0+)?(?![\w.])", text)


def test_true_values_beside_the_estimates(result):
    sim_truth = {"p.bias": 0.018 * math.pi / 180, "phi.scale": 1.018}  # Table 1 (the simulator's errors)
    html = render_report(result.with_truth(sim_truth, source="truth.json"), dpi=30)
    sec = _section(html, "parameters")
    assert "True value" in sec and "(value \u2212 true) / std. error" in sec and "truth.json" in sec
    p = result.parameters.set_index("name")
    z = (p.loc["p.bias", "value"] - sim_truth["p.bias"]) / p.loc["p.bias", "stderr"]
    assert f"<td>0.0180</td><td>{z:.1f}</td>" in sec  # 0.018 deg/s with the estimate's 4 decimals
    # a parameter the truth leaves out is nominal: q.bias true 0
    zq = p.loc["q.bias", "value"] / p.loc["q.bias", "stderr"]
    assert f"<td>0.0000</td><td>{zq:.1f}</td>" in sec


def test_other_parameter_kinds_and_unidentifiable(result):
    # rows the wind and hostile-input work will add: a wind component, a delay, an
    # unidentifiable parameter (stderr None); the report must not fail on any of them
    extra = pd.DataFrame([
        dict(name="wind.north", channel="wind", kind="north", value=3.2, stderr=0.1, unit="m/s", display_value=3.2,
             display_stderr=0.1, display_unit="m/s", initial=0.0),
        dict(name="V.delay", channel="V", kind="delay", value=0.12, stderr=0.01, unit="s", display_value=0.12,
             display_stderr=0.01, display_unit="s", initial=0.0),
    ], index=["wind.north", "V.delay"])
    params = pd.concat([result.parameters.assign(identifiable=True), extra.assign(identifiable=True)])
    params.loc["theta.bias"] = dict(name="theta.bias", channel="theta", kind="bias", value=0.0, stderr=None,
                                    unit="rad", display_value=0.0, display_stderr=None, display_unit="deg",
                                    initial=0.0, identifiable=False)
    html = render_report(dataclasses.replace(result, parameters=params), dpi=30)
    other = _section(html, "other")
    assert '<td class="l">wind.north</td><td class="l">wind</td><td>3.20 \u00b1 0.10</td><td>m/s</td>' in other
    assert '<td class="l">V.delay</td><td class="l">time delay</td>' in other
    assert "not identifiable" in _section(html, "parameters")


def _with_passes(result, kinds, lengths):
    """``result`` with its cost history continued by passes of ``kinds`` (each ``lengths``
    entries, its start first), as :meth:`JointSolution.after` records them."""
    e, seg = result.engine, result.segments[0]
    hist, starts = list(e.cost_history), []
    for n in lengths:
        starts.append(len(hist))
        hist += [hist[-1] * 0.9 ** (i + 1) for i in range(n)]
    more = dict(cost_history=tuple(hist), history_starts=tuple(starts), history_labels=tuple(kinds))
    return dataclasses.replace(result, engine=dataclasses.replace(e, **more),
                               segments=(dataclasses.replace(seg, engine=dataclasses.replace(seg.engine, **more)),))


def test_convergence_marks_the_relaxation_and_has_integer_ticks(result):
    res = _with_passes(result, ["noise estimation"], [2])
    text = figure_svg(res, "convergence")
    assert ">noise estimation<" in text and ">identification<" in text  # the legend: one entry per kind
    ticks = re.findall(r'text-anchor="middle" fill="#222">([^<]+)</text>', text)
    assert ticks and all(t.lstrip("\u2212").isdigit() for t in ticks if t != "iteration")
    sec = _section(render_report(res, dpi=30), "convergence")
    assert '<td>2</td><td class="l">noise estimation</td>' in sec


def test_convergence_names_each_pass_once_by_what_it_was(result):
    """Issue 22: seven passes, some one iteration long (the octorotor's re-centrings): the table
    has one row per pass with its label, iterations and costs (every entry folded below), the
    legend one entry per kind, the numbers at the dashed lines never closer than their spacing,
    and the caption names every pass."""
    kinds = ["delay re-centring", "delay re-centring", "noise estimation", "delay re-centring",
             "delay re-centring", "datum re-centring"]
    lengths = [2, 2, 5, 2, 1, 3]
    res = _with_passes(result, kinds, lengths)
    e = res.engine
    first = len(e.cost_history) - sum(lengths)  # entries of the first pass
    sec = _section(render_report(res, dpi=30), "convergence")
    table, folded = sec.split("<details>")
    rows = re.findall(r"<tr><td>(\d+)</td><td class=\"l\">([^<]+)</td><td[^>]*>([^<]+)</td><td>(\d+)</td>", table)
    assert [r[1] for r in rows] == ["identification"] + kinds
    assert [int(r[0]) for r in rows] == list(range(1, 8))
    assert [int(r[3]) for r in rows] == [first - 1] + [n - 1 for n in lengths]  # updates: the start is not one
    assert folded.count("<tr><td>") == len(e.cost_history)
    assert f"{e.cost_history[-1]:.6g}" in table
    fig = F.convergence_figure(res)
    assert [s.label for s in fig.legend] == ["identification", "delay re-centring", "noise estimation",
                                             "datum re-centring"]
    text = figure_svg(res, "convergence")
    assert text.count(">delay re-centring<") == 1
    lines = [it for it in fig.rows[0][0].items if isinstance(it, svgplot.VLine)]
    assert [ln.x + 0.5 for ln in lines] == list(e.history_starts)  # a dashed line at each pass's start
    drawn = [(int(ln.text), ln.x) for ln in lines if ln.text]
    assert drawn[0][0] == 2 and len(drawn) < len(lines)  # the one-entry passes leave no room
    assert all(b - a >= F.PASS_NUMBER_SPACING * len(e.cost_history) for (_, a), (_, b) in zip(drawn, drawn[1:]))
    caption = fig.caption
    for k, lab in enumerate(["identification"] + kinds, start=1):
        assert f"{k}: {lab} (" in caption


def test_envelope_keeps_every_spike():
    n = 200_000
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(0)
    y = rng.normal(size=n)
    spikes = [1234, 77_777, 150_001]
    y[spikes] = [40.0, -55.0, 33.0]
    x, e = svgplot.envelope(t, y, 400)
    assert x.size <= 2 * 400 + 2 and e.size == x.size
    for i in spikes:
        assert y[i] in e  # the extreme samples are kept exactly
    assert np.nanmax(e[np.isfinite(e)]) == y.max() and np.nanmin(e[np.isfinite(e)]) == y.min()
    # short series are drawn as they are
    x2, y2 = svgplot.envelope(t[:500], y[:500], 400)
    assert np.array_equal(y2, y[:500])


def test_envelope_breaks_at_gaps_and_joins_missing_samples():
    t = np.concatenate([np.arange(100) * 0.1, 50.0 + np.arange(100) * 0.1])
    y = np.ones(200)
    y[10] = np.nan  # a missing sample: joined across
    x, _ = svgplot.envelope(t, y, 1000)
    assert int(np.sum(~np.isfinite(x))) == 1  # one break, at the 40 s gap


def test_sparse_channels_are_markers():
    grid = np.full(830, np.nan)
    grid[::17] = 1.0  # 5 Hz samples on an 83 Hz grid
    assert svgplot.is_sparse(grid)
    assert not svgplot.is_sparse(np.ones(830))
    dense_with_holes = np.ones(830)
    dense_with_holes[::4] = np.nan
    assert not svgplot.is_sparse(dense_with_holes)


def test_headings_on_their_natural_range():
    deg = math.pi / 180
    # a compass direction (GNSS course) from 10 to 80 deg, stored a turn up: shown 10 to 80
    (a,) = natural_angle("course", (np.linspace(10, 80, 50) + 360) * deg)
    assert np.allclose([a.min(), a.max()], [10, 80])
    # crossing north, 350 -> 20 deg: shown -10 .. 20, one branch, no wrap
    raw = np.mod(np.linspace(350, 380, 50), 360) * deg
    (b,) = natural_angle("course", raw)
    assert b.min() > -11 and b.max() < 21 and np.all(np.abs(np.diff(b)) < 5)
    # more than a turn: [0, 360) with a break at each wrap
    (c,) = natural_angle("course", np.linspace(0, 3 * 360 - 10, 300) * deg)
    finite = c[np.isfinite(c)]
    assert finite.min() >= 0 and finite.max() < 360 and np.isinf(c).sum() == 2
    # attitudes on (-180, 180]
    (d,) = natural_angle("phi", np.array([350.0, 10.0]) * deg)
    assert np.allclose(d, [-10.0, 10.0])


def test_yaw_is_drawn_on_plus_minus_180():
    """Issue 22: yaw as PX4 and ArduPilot log it, on (-180, 180], broken only where it crosses
    +-180 (a compass direction would be drawn 150 to 250 deg here, without a break)."""
    deg = math.pi / 180
    (south,) = natural_angle("psi", np.linspace(150, 250, 101) * deg)  # through south
    finite = south[np.isfinite(south)]
    assert finite.min() > -180 and finite.max() <= 180
    assert np.isinf(south).sum() == 1  # the one crossing of +-180, drawn as a break
    k = int(np.flatnonzero(np.isinf(south))[0])
    assert south[k - 1] > 175 and south[k + 1] < -175
    # north: from 10 deg left to 10 deg right of north, stored 0..360 as some logs do: one
    # continuous line inside the range, no break at 0 deg
    (north,) = natural_angle("psi", np.mod(np.linspace(-170, 170, 69), 360) * deg)
    assert np.isfinite(north).all() and np.allclose(north, np.linspace(-170, 170, 69))
    # several turns: always inside the range
    (spin,) = natural_angle("psi", np.linspace(0, 1000, 400) * deg)
    assert np.nanmax(np.abs(spin[np.isfinite(spin)])) <= 180


def test_tick_labels_one_format_no_negative_zero():
    assert svgplot.tick_labels(svgplot.linear_ticks(-0.5, 0.5, target=4)) == ["\u22120.50", "\u22120.25", "0.00", "0.25",
                                                                    "0.50"]
    assert list(svgplot.linear_ticks(0, 3.4, target=8, integer=True)) == [0, 1, 2, 3]
    assert svgplot.tick_labels([0.0, 100.0, 200.0]) == ["0", "100", "200"]


def test_python_api(result, tmp_path):
    import smoothid
    from smoothid.errors import InputError

    names = dir(smoothid)
    assert "jax" not in names and {"check", "inspect", "CheckResult", "InputError", "__version__"} <= set(names)
    assert set(smoothid.__all__) <= set(names)
    assert issubclass(InputError, ValueError)
    p = result.parameters
    assert p.loc["phi.scale", "value"] == pytest.approx(float(p[p["name"] == "phi.scale"]["value"].iloc[0]))
    text = result.summary()
    assert "deg/s" in text and "phi.scale" in text and "CONSISTENT" in text
    path = result.write_report(tmp_path / "r")
    assert path.name == "report.html" and path.read_text().startswith("<!DOCTYPE html>")



def test_time_axis_modes_and_arming_from_the_log(result):
    """Issue 22: a record whose log gives a take-off is drawn in seconds since it, its flight
    modes shaded (a band per mode change inside the segment, named in the legend) and its
    arming and landing marked; a table without events keeps the segment's own start."""
    from smoothid.io.flights import events_frame
    from smoothid.report.figures import make_figure, time_axis
    from smoothid.report.svg import Band, VLine

    rec = result.segments[0].record
    t0, t1 = float(rec.time[0]), float(rec.time[-1])
    assert time_axis(result.segments[0]) == (t0, "time since the segment start [s]")
    d = t1 - t0
    takeoff = t0 + 0.1 * d
    events = events_frame([(t0 - 30.0, "arming", "armed", "STAT.ArmS"), (t0 - 30.0, "mode", "MANUAL", "m"),
                           (t0 + 0.3 * d, "mode", "AUTO_MISSION", "m"), (t0 + 0.6 * d, "mode", "MANUAL", "m"),
                           (t0 + 0.9 * d, "landed", "landed", "l"), (t1 + 5.0, "arming", "disarmed", "STAT.ArmS")])
    logged = _variant(result, record=dataclasses.replace(rec, events=events, takeoff_time=takeoff))
    fig = make_figure(logged, "inputs")
    assert fig.xlabel == "time since take-off [s]"
    first = fig.rows[0][0]
    assert np.nanmin(first.items[-1].x) == pytest.approx(t0 - takeoff)  # the series, shifted
    bands = [(b.x0, b.x1, b.mode) for b in first.items if isinstance(b, Band)]
    assert bands == [(pytest.approx(-0.1 * d), pytest.approx(0.2 * d), "MANUAL"),
                     (pytest.approx(0.2 * d), pytest.approx(0.5 * d), "AUTO_MISSION"),
                     (pytest.approx(0.5 * d), pytest.approx(0.9 * d), "MANUAL")]
    lines = [(v.x, v.text) for v in first.items if isinstance(v, VLine)]
    assert lines == [(pytest.approx(0.8 * d), "landed")]  # arming and disarming lie outside
    assert [v.text for v in fig.rows[1][0].items if isinstance(v, VLine)] == [None]  # named once
    assert [s.label for s in fig.legend[-2:]] == ["mode MANUAL", "mode AUTO_MISSION"]
    assert figure_png(logged, "inputs", dpi=30)[:8] == PNG_MAGIC
    html = render_report(logged)
    assert "time since take-off [s]" in _svgs(html)[1] and ">mode AUTO_MISSION</text>" in _svgs(html)[1]


def test_air_data_figure_only_when_the_record_measures_air_data(result):
    """Issue 22: the VSRA record has no air-data channel, so no air-data figure (its kinematic
    V, alpha, beta stay in smoothed.csv); the same record with an airspeed column has one."""
    assert "air_data" not in available_figures(result) and "V" in result.smoothed.columns
    rec = result.segments[0].record
    airspeed = dataclasses.replace(rec, channels=rec.channels.assign(V=np.full(len(rec), 30.0)))
    with_air = _variant(result, record=airspeed)
    assert "air_data" in available_figures(with_air)
    assert 'alt="air data"' in render_report(with_air)


def test_faults_the_log_flags_have_no_size_on_page_one(monkeypatch):
    """A clipping or vibration flag of the log has no size in noise levels: page one names it
    after the sized faults, never as "n/a sigma" (the PX4 crash log's report did)."""
    from types import SimpleNamespace

    from smoothid.report import html as H

    rows = [dict(channel="ax", kind="clipping", sigmas=float("nan"), since=25.56, until=26.06, judged=True, segment=1),
            dict(channel="q", kind="spike", sigmas=12.0, since=3.0, until=3.1, judged=True, segment=1)]
    monkeypatch.setattr(H, "fault_rows", lambda result: rows)
    monkeypatch.setattr(H, "_time_word", lambda result: "since take-off")
    text = H._input_faults(SimpleNamespace(segments=[None]), ("faults", "F"))
    assert "n/a" not in text and "q spike of 12" in text and "ax clipping (flagged in the log) at 25.56" in text
    assert text.index("q spike") < text.index("ax clipping")

"""HTML report and figures of a consistency check (Table 1, Figs. 2 to 6 of Sec. IV)."""

import base64
import copy
import dataclasses
import math
import re
import tomllib

import numpy as np
import pandas as pd
import pytest

from smoothid.aircraft.simulate import vsra_case
from smoothid.aircraft.kinematic import model_for
from smoothid.engine.status import Status
from smoothid.check import check
from smoothid.io import config_from_dict
from smoothid.report import (
    available_figures,
    channel_description,
    figure_png,
    format_estimate,
    render_report,
    save_overview_png,
)
from smoothid.report.figures import channel_groups, unwrap_nan, wrap_deg

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
G = 9.80665


@pytest.fixture(scope="module")
def result():
    sim = vsra_case(seed=0, duration=60.0)
    return check(sim.data, config_from_dict(tomllib.loads(sim.config_toml())))


@pytest.fixture(scope="module")
def page(result):
    return render_report(result)


def _variant(result, *, outputs=None, record=None, engine=None, warnings=None):
    """A copy of a result with some outputs kept, or a replaced record/engine."""
    problem, changes = result.problem, {}
    if record is not None:
        problem = dataclasses.replace(problem, record=record)
    if engine is not None:
        changes["engine"] = engine
    if warnings is not None:
        changes["warnings"] = warnings
    if outputs is not None:
        idx = [result.problem.outputs.index(c) for c in outputs]
        spec = dataclasses.replace(problem.spec, outputs=tuple(outputs))
        eng = changes.get("engine", result.engine)
        changes["engine"] = dataclasses.replace(eng, outputs=eng.outputs[:, idx], residuals=eng.residuals[:, idx])
        changes["residual_stats"] = result.residual_stats[result.residual_stats.channel.isin(outputs)]
        changes["consistency"] = result.consistency[result.consistency.channel.isin(outputs)]
        drop = [f"integrated.{c}" for c in result.problem.outputs if c not in outputs]
        changes["initial_check"] = result.initial_check.drop(columns=drop)
        rec = problem.record
        keep = [c for c in rec.channels.columns if c in ("p", "q", "r", "ax", "ay", "az") or c in outputs]
        problem = dataclasses.replace(problem, model=model_for(spec),
                                      record=dataclasses.replace(rec, channels=rec.channels[keep]))
    return dataclasses.replace(result, problem=problem, **changes)


def _images(html):
    return re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)


# ------------------------------------------------------------------------------------------


def test_self_contained(page):
    assert page.startswith("<!DOCTYPE html>")
    assert "http://" not in page and "https://" not in page
    assert 'src="http' not in page and "<link" not in page and "<script" not in page
    assert len(page) < 3e6


def test_embedded_images_are_png(page):
    images = _images(page)
    # initial check: attitudes + 2 radars; after: attitudes + 2 radars; convergence
    assert len(images) == 7
    for b64 in images:
        assert base64.b64decode(b64)[:8] == PNG_MAGIC


def test_header(page, result):
    e = result.engine
    assert "&lt;DataFrame&gt;" in page  # the source, escaped
    assert "smoothing" in page and "converged" in page and e.message in page
    assert f"{len(result.record.time)}, 20 Hz" in page
    assert "0.000 s to 60.000 s" in page
    assert f"<td class=\"l\">{e.iterations}</td>" in page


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
    assert len(_images(no_radar)) == 3  # initial attitudes, after attitudes, convergence
    assert "Radar radar1" not in no_radar.split('<section id="samples">')[0]
    assert figure_png(att, "overview", dpi=30)[:8] == PNG_MAGIC
    radar_only = ("radar1_range", "radar1_bearing", "radar1_elevation")
    res = _variant(result, outputs=radar_only)
    html = render_report(res, dpi=40)
    assert len(_images(html)) == 3  # initial radar1, after radar1, convergence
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

"""End to end on the real autopilot logs of ../shared/data (issue 5 acceptance; issue 13: the
report of a real log shows what matters)."""

import base64
import json
from html import escape as html_escape
import math
import os
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from smoothid.cli import app

DATA = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
OCTO = DATA / "px4_octo_flight_01_07_59.px4log"
runner = CliRunner()
need_octo = pytest.mark.skipif(not OCTO.exists(), reason="shared flight logs not present")


@pytest.fixture(scope="module")
def octo(tmp_path_factory):
    """The octorotor log checked once from the command line, with the preset alone (not quiet:
    CliRunner's stderr is not a terminal, so its progress is the piped one)."""
    out = tmp_path_factory.mktemp("octo")
    res = runner.invoke(app, ["check", str(OCTO), "--out", str(out)])
    return res, out


@need_octo
def test_piped_progress_of_a_real_log_is_one_line_per_pass(octo):
    """Issues 20 and 22: about 80 "iteration" lines before; now one line per pass, labelled as
    the solution records its passes, and the report's convergence table one row per pass."""
    res, out = octo
    labels = json.loads((out / "parameters.json").read_text())["pass_labels"]
    lines = res.stderr.splitlines()
    counted = [ln for ln in lines if "iteration" in ln]
    assert len(counted) == len(labels), counted
    assert [ln.split(", ", 1)[1].split(":", 1)[0] for ln in counted] == labels
    assert all(ln.startswith(f"smoothid: pass {k}, ") for k, ln in enumerate(counted, 1))
    html = (out / "report.html").read_text()
    section = html[html.index('<section id="convergence"'):]
    table = section[:section.index("<details>")]
    assert table.count("<tr><td>") == len(labels)


@need_octo
def test_octorotor_flight_checks_with_the_preset_alone(octo):
    res, tmp_path = octo
    assert res.exit_code == 0, res.stderr
    out = json.loads((tmp_path / "parameters.json").read_text())
    assert out["converged"]
    params = out["parameters"]
    for c in ("p", "q", "r"):
        bias_deg = math.degrees(params[f"{c}.bias"]["value"])
        err_deg = math.degrees(params[f"{c}.bias"]["stderr"])
        assert abs(bias_deg) < 1.0 and 0 < err_deg < 0.1, (c, bias_deg, err_deg)
    # Barometric datum is a nuisance parameter, here about 234 m (log above sea level).
    assert 200 < params["h_baro.bias"]["value"] < 260
    # Residuals are at the level of the sensors: the record is consistent once corrected.
    assert out["noise"]["h"]["sigma"] < 2.0 and out["noise"]["x"]["sigma"] < 2.0
    html = (tmp_path / "report.html").read_text()
    # IMU samples of the flight: from the take-off by the land detector (STAT.Landed, 581.33 s;
    # the independent reference: 581.36 s) to the log's end in the air (649.95 s)
    assert "Samples per channel" in html and "5589" in html
    assert "not independent sensors" in html  # the attitude is the autopilot's own estimate


def _figures(html) -> dict[str, str]:
    """alt text -> SVG document of each figure of the report."""
    found = re.findall(r'<img alt="([^"]+)" src="data:image/svg\+xml;base64,([A-Za-z0-9+/=]+)"', html)
    return {alt: base64.b64decode(b).decode("utf-8") for alt, b in found}


def _panels(svg: str) -> dict[str, str]:
    """panel title -> the SVG of that panel (from its title to the next one)."""
    parts = re.split(r'(<text [^>]*font-weight="bold">[^<]*</text>)', svg)
    out = {}
    for head, body in zip(parts[1::2], parts[2::2]):
        out[re.sub(r"<[^>]+>", "", head)] = body
    return out


GNSS = {"North position x": "x", "East position y": "y", "Height h": "h", "North velocity vn": "vn",
        "East velocity ve": "ve", "Down velocity vd": "vd"}


@need_octo
def test_every_gnss_panel_of_the_octorotor_report_has_points(octo):
    res, out = octo
    html = (out / "report.html").read_text()
    used = json.loads((out / "parameters.json").read_text())["samples"]
    figs = _figures(html)
    # Each GNSS channel appears in the initial check and after identification (two figures,
    # position and velocity groups, each with a measured and a residual column).
    checked = 0
    for alt in ("initial check position", "initial check velocity", "after identification position",
                "after identification velocity"):
        for title, body in _panels(figs[alt]).items():
            if title not in GNSS:
                continue
            # the left panel's measured markers: one round-capped "h0" per GNSS fix in the
            # segment (338 at 5 Hz; fewer than two per pixel column, so none is thinned)
            markers = re.findall(r'<path d="([^"]+)" fill="none" stroke="#1f77b4"[^>]*stroke-linecap="round"', body)
            assert markers, (alt, title)
            assert markers[0].count("h0") == used[GNSS[title]]["used"], (alt, title)
            checked += 1
    assert checked == 4 * 3
    # the right-hand residual / difference panels are markers too, and not empty
    residual_markers = re.findall(r'stroke="#2ca02c" stroke-width="[0-9.]+" stroke-linecap="round"',
                                  figs["after identification velocity"])
    assert len(residual_markers) == 3


@need_octo
def test_every_caveat_of_the_octorotor_log_is_a_warning(octo):
    from smoothid.io import read_record
    from smoothid.io.record import Caveat

    res, out = octo
    notes = read_record(OCTO).notes
    caveats = [n for n in notes if isinstance(n, Caveat)]
    # what a flight-test engineer must know about this log, independently of the code's
    # classification: the segment was chosen automatically, the attitudes are the estimator's
    assert any(n.startswith("segment ") and "automatic" in n for n in caveats)
    assert any("not independent sensors" in n for n in caveats)
    html = (out / "report.html").read_text()
    box = html[html.index('class="warn"'):]
    box = box[: box.index("</div>")]
    assert "Warnings: none" not in html
    for c in caveats:
        assert f"<li>{html_escape(c)}</li>" in box, c
    assert set(caveats) <= set(json.loads((out / "parameters.json").read_text())["warnings"])


@need_octo
def test_octorotor_report_has_the_flight_path_and_the_datum_apart(octo):
    res, out = octo
    html = (out / "report.html").read_text()
    figs = _figures(html)
    for alt in ("flight path", "inputs"):
        assert alt in figs, sorted(figs)
    assert {"Ground track", "Height"} <= set(_panels(figs["flight path"]))
    # the barometric reference is a datum offset, not a sensor error compared with zero
    datum = html[html.index('<section id="datum">'):]
    datum = datum[: datum.index("</section>")]
    errors = html[html.index('<section id="parameters">'):]
    errors = errors[: errors.index("</section>")]
    assert "h_baro.bias" in datum and "h_baro.bias" not in errors


@need_octo
def test_estimator_corrections_are_not_gyro_faults_on_page_one(octo):
    """Issues 19 and 22: the octorotor's attitudes are the estimator's, so the excursions of the
    smoothed gyro noise are its corrections: the gyros are "not checked", not faulty, and their
    table is folded away instead of filling page one."""
    res, out = octo
    params = json.loads((out / "parameters.json").read_text())
    for c in ("p", "q", "r"):
        entry = params["consistency"][c]
        assert entry["role"] == "input" and entry["consistent"] is None, (c, entry)
    html = (out / "report.html").read_text()
    verdict = html[html.index('<section id="verdict">'):]
    verdict = verdict[: verdict.index("</section>")]
    faults = verdict[verdict.index("<h3>Input faults</h3>"):]
    assert "<table" not in faults and "not judged as faults" in faults  # a sentence, not a 30-row table
    assert re.search(r"\b30 excursions\b", faults) and "appendix" in faults


def _section(html: str, anchor: str) -> str:
    sec = html[html.index(f'<section id="{anchor}"'):]
    return sec[: sec.index("</section>")]


@need_octo
def test_no_air_data_figure_for_a_multirotor_without_air_data(octo):
    """Issue 22: the octorotor has no airspeed sensor; its ground speed is no airspeed, and
    alpha and beta of a hovering multirotor are noise: no air-data figure, panel or caption."""
    res, out = octo
    html = (out / "report.html").read_text()
    assert not any(c in json.loads((out / "parameters.json").read_text())["samples"] for c in ("V", "alpha", "beta"))
    figs = _figures(html)
    assert "air data" not in figs, sorted(figs)
    titles = {t for svg in figs.values() for t in _panels(svg)}
    assert not titles & {"Airspeed V", "Angle of attack alpha", "Sideslip angle beta"}, titles
    assert "air-data boom" not in html and "Air data reconstructed" not in html
    assert "air data (airspeed, angle of attack, sideslip): the record has none" in _section(html, "verdict")


@need_octo
def test_page_one_holds_summary_and_verdict_before_the_input_faults(octo):
    res, out = octo
    html = (out / "report.html").read_text()
    first = html.index("<section")
    assert html.index('<section id="verdict">') == first
    verdict = _section(html, "verdict")
    order = [verdict.index(k) for k in ('class="banner', '<table class="summary', "<h3>Verdict per output channel",
                                        "<h3>Input faults</h3>")]
    assert order == sorted(order), order
    summary = verdict[verdict.index('<table class="summary'):]
    summary = summary[: summary.index("</table>")]
    labels = re.findall(r'<th class="l">([^<]+)</th>', summary)
    assert labels == ["Checked", "Not checked", "Caveats", "Errors", "Input faults"]
    # the caveats named there are the warnings that are caveats, and they come first
    warnings = re.findall(r"<li>(.*?)</li>", _section(html, "warnings"))
    assert "not independent sensors" in warnings[0] and "chosen automatically" in warnings[1]
    assert "warning 1" in summary and "warning 2" in summary
    # the full list of the input faults is the last section, after the figures
    assert html.rindex("<section") == html.index('<section id="faults">') > html.index('<section id="figures">')
    assert _section(html, "faults").count("<tr>") == 1 + 30  # its header and the 30 excursions


@need_octo
def test_report_id_and_page_numbers_in_the_print_footer(octo):
    import hashlib

    res, out = octo
    html = (out / "report.html").read_text()
    # the id: SHA-256 over the input file's SHA-256, computed here from the file itself
    expected = hashlib.sha256(hashlib.sha256(OCTO.read_bytes()).hexdigest().encode()).hexdigest()[:12]
    style = html[html.index("<style>"): html.index("</style>")]
    footer = re.search(r"@page\{@bottom-left\{content:\"([^\"]*)\"", style)
    assert footer and expected in footer.group(1) and OCTO.name in footer.group(1)
    assert re.search(r'@bottom-right\{content:"page " counter\(page\) " of " counter\(pages\)', style)
    assert f'<span class="rid">{expected}</span>' in html


@need_octo
def test_figures_on_time_since_takeoff_with_the_modes_and_yaw_on_180(octo):
    res, out = octo
    html = (out / "report.html").read_text()
    figs = _figures(html)
    assert "time since take-off [s]" in figs["inputs"] and "time [s]" not in figs["inputs"]
    # the log's modes (sdlog2 STAT.MainState: MANUAL, AUTO_MISSION from 584.44 s, MANUAL from
    # 648.23 s) shaded behind the height and named in the legend
    from smoothid.report.figures import MODE_SHADES

    for alt in ("flight path", "inputs"):
        assert ">mode MANUAL</text>" in figs[alt] and ">mode AUTO_MISSION</text>" in figs[alt], alt
    height = _panels(figs["flight path"])["Height"]
    shades = re.findall(r'<rect x="[^"]+" y="[^"]+" width="[^"]+" height="[^"]+" fill="(#[0-9a-f]{6})"/>', height)
    assert [c for c in shades if c in MODE_SHADES] == [MODE_SHADES[0], MODE_SHADES[1], MODE_SHADES[0]], shades
    # yaw on (-180, 180]: every tick of the yaw panels inside it (0 to 360 before issue 22)
    for alt in ("initial check attitudes", "after identification attitudes"):
        body = _panels(figs[alt])["Yaw attitude psi"]
        body = body[: body.index("</text>", body.index("psi [deg]"))]
        ticks = [float(t.replace("\u2212", "-")) for t in re.findall(r'text-anchor="end" fill="#222">([^<]+)</text>',
                                                                      body)]
        assert ticks and max(abs(t) for t in ticks) <= 180, (alt, ticks)

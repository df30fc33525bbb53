"""End to end on the real autopilot logs of ../shared/data (issue 5 acceptance)."""

import json
import math
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from smoothid.cli import app

DATA = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
OCTO = DATA / "px4_octo_flight_01_07_59.px4log"
ULOG = DATA / "px4_vtol_ground_sample_log_small.ulg"
runner = CliRunner()


@pytest.mark.skipif(not OCTO.exists(), reason="shared flight logs not present")
def test_octorotor_flight_checks_with_the_preset_alone(tmp_path):
    res = runner.invoke(app, ["check", str(OCTO), "--out", str(tmp_path), "--quiet"])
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
    assert "Samples per channel" in html and "5496" in html  # IMU samples in the airborne segment
    assert "not independent sensors" in html  # the attitude is the autopilot's own estimate


@pytest.mark.skipif(not ULOG.exists(), reason="shared flight logs not present")
def test_ulog_onboard_biases_appear_beside_the_identified_ones(tmp_path):
    # --from: the log's first IMU sample lies 160 ms (33 intervals) before the next, a gap the
    # check refuses (tests/test_hostile.py); the rest is one stretch
    res = runner.invoke(app, ["check", str(ULOG), "--from", "20.4", "--out", str(tmp_path), "--quiet"])
    assert res.exit_code in (0, 3), res.stderr
    html = (tmp_path / "report.html").read_text()
    assert "Onboard estimator biases" in html
    out = json.loads((tmp_path / "parameters.json").read_text())
    # The airspeed sensor reads below 3 m/s on the ground: those samples are not used.
    assert "V" not in out["noise"]
    assert "below 3 m/s" in out["samples"]["V"]["reason"]

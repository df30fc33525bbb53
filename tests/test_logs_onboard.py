"""End to end on the shared PX4 VTOL ground log (issue 5 acceptance): its onboard estimator's
biases beside the identified ones. Apart from tests/test_logs_check.py so that the two real-log
checks of the suite, its longest tests, run on different workers."""

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from smoothid.cli import app

DATA = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
ULOG = DATA / "px4_vtol_ground_sample_log_small.ulg"
runner = CliRunner()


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
    # Six seconds on the ground cannot time the GNSS (issue 20): its delay is no estimate.
    delay = out["parameters"]["gnss.delay"]
    assert delay["identifiable"] is False and delay["stderr"] is None
    assert "gnss.delay is not identifiable" in html
